"""Time stepping: integrators behind one small interface (AB2, RK2), the guards that
stop a run that goes wrong, the time-step rule, and its error control (``time.tolerance``).
"""
from capsule_fem._lazy import exports

__getattr__, __dir__, __all__ = exports(__name__, {
    'integrators': ['Integrator', 'AB2', 'RK2', 'make_integrator', 'ab2_coefficients'],
    'guards': ['Guards', 'InstabilityError'],
    'timestep': ['time_step', 'TimeStep', 'adaptive_dt', 'land_on_event', 'BENDING_DT_FACTOR'],
    'control': ['error_estimate', 'error_step', 'propose_step', 'land_in_equal_steps'],
})
