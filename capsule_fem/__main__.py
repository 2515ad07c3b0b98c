"""``python -m capsule_fem`` is ``capsule-fem``."""
import sys

from capsule_fem.cli.main import main

sys.exit(main())
