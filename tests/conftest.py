"""Shared test set-up: how the test helpers are imported.

The helpers live in ``tests/helpers/``, a package of plain modules (no fixtures):

* ``helpers.finite_differences``: central-difference derivatives (minus the gradient of a
  membrane energy, directional derivatives), the oracle of the variational-force tests;
* ``helpers.rigid``: least-squares fit of a rigid-body motion to nodal vectors;
* ``helpers.convergence``: the observed order of convergence (log-log slope of error
  against step or mesh size) and ``assert_order`` / ``assert_order_above``, whose failure
  message prints the h / error / order table;
* ``helpers.orbit_series``: closed-form Jeffery orbits and synthetic marker series;
* ``helpers.synthetic_run``: a small run directory written with the project's writers;
* ``helpers.examples``: loading an example script (``examples/...py``) as a module.

Import scheme (one for the whole suite): a test module writes ::

    from helpers.rigid import rigid_fit

This works because this file puts ``tests/`` on ``sys.path`` when pytest loads it, which
pytest does before it imports any test module under ``tests/``, for ``pytest tests`` or
``pytest tests/test_x.py`` from the repository root, and under any ``--import-mode``.
``tests/`` itself is not a package (no ``__init__.py``), so nothing is imported as
``tests.helpers``; do not add ``tests/__init__.py``.

Naming of oracles: a test-side reference implementation or closed-form answer that a
result is compared against is called ``reference_*`` (``reference_single_layer`` in
test_kernels.py, ``reference_rigid_sphere_velocity`` in test_analysis.py); the package's own
numpy references keep their names (``capsule_fem.membrane.bending.reference_bending``).
"""
import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parent
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))
