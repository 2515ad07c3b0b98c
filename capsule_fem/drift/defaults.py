"""The defaults of a drift map, in a module that imports nothing (the command line builds
its parser from them on every call)."""

DEFAULT_THETA0 = (5.0, 30.0, 60.0, 85.0)   # initial angles to the vorticity axis, deg
DEFAULT_T_PROBE = 60.0                     # length of a probe, 1/gammadot
DEFAULT_T_DISCARD = 10.0                   # transient left out of the rate, 1/gammadot
QUANTITIES = ("theta", "orbit-constant")   # what the drift is measured on

__all__ = ["DEFAULT_THETA0", "DEFAULT_T_PROBE", "DEFAULT_T_DISCARD", "QUANTITIES"]
