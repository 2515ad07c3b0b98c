"""``python -m capsule_fem.cli`` is ``capsule-fem``."""
import sys

from .main import main

sys.exit(main())
