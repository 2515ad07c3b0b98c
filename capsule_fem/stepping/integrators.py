"""Time integration of node positions: the integrators and :func:`make_integrator`.

This layer sees only a velocity function ``f(x, t) -> dx/dt`` on an (n, 3) state array; it
knows nothing of membranes, solvers, scenes or files.  One small interface,
:class:`Integrator` (``step``, ``history`` / ``restore``, and for the error controller of
:mod:`capsule_fem.stepping.control` ``velocity_at`` / ``propose``), and the schemes of
``time.scheme``:

* ``"ab2"`` -- :class:`AB2`, variable-step second-order Adams-Bashforth (the default);
* ``"ab3"`` -- :class:`AB3`, third order, one evaluation a step;
* ``"abm4"`` -- :class:`ABM4`, the fourth-order Adams-Bashforth-Moulton predictor-corrector
  in PECE mode, two evaluations a step;
* ``"ros2"`` -- :class:`ROS2`, the linearly implicit Rosenbrock-W method of second order
  (:mod:`capsule_fem.stepping.rosenbrock`): steps set by accuracy, not by the membrane's
  stiffness; two evaluations and two linear solves a step;
* ``"ros34pw2"`` -- :class:`ROS34PW2`, the third-order Rosenbrock-W method of Rang &
  Angermann (:mod:`capsule_fem.stepping.ros34pw2`): four evaluations and four linear
  solves a step, and an error estimate of second order, so longer steps at a given tolerance;
* ``"rk2"`` -- :class:`RK2`, Heun's method, for comparison.

AB2, AB3 and RK2 are defined in :mod:`capsule_fem.stepping.adams`, ABM4 with its Adams weights
in :mod:`capsule_fem.stepping.pece`; every name is importable from here.
"""
from __future__ import annotations

from .adams import AB2, AB3, RK2, Integrator, ab2_coefficients, ab3_coefficients
from .guards import InstabilityError  # noqa: F401  (capsule_fem.dynamics.InstabilityError, before 0.2)
from .pece import ABM4, ABM4_WINDOW, adams_weights  # noqa: F401
from .ros34pw2 import ROS34PW2
from .rosenbrock import ROS2, StepRejected

__all__ = ["Integrator", "AB2", "AB3", "ABM4", "ROS2", "ROS34PW2", "RK2", "StepRejected", "make_integrator", "ab2_coefficients",
           "ab3_coefficients", "adams_weights"]


def make_integrator(scheme: str, error_control: bool = False) -> Integrator:
    """``"ab2"``, ``"ab3"``, ``"abm4"``, ``"ros2"``, ``"ros34pw2"`` or ``"rk2"``;
    ``error_control`` (all but RK2) keeps the history the error estimate needs
    (:mod:`capsule_fem.stepping.control`; the Rosenbrock-W methods' own,
    :mod:`capsule_fem.stepping.rosenbrock`)."""
    if scheme == "ab2":
        return AB2(error_control)
    if scheme == "ab3":
        return AB3(error_control)
    if scheme == "abm4":
        return ABM4(error_control)
    if scheme == "ros2":
        return ROS2(error_control)
    if scheme == "ros34pw2":
        return ROS34PW2(error_control)
    if error_control:
        raise ValueError('time.tolerance needs time.scheme = "ab2", "ab3", "abm4", "ros2" or "ros34pw2"')
    if scheme == "rk2":
        return RK2()
    raise ValueError(f'time.scheme must be "ab2", "ab3", "abm4", "ros2", "ros34pw2" or "rk2", got {scheme!r}')
