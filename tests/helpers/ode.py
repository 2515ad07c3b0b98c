"""The test ODE of the Adams schemes' tests (tests/test_ab3.py, tests/test_abm4.py):

    x' = -x + cos t   (three components),   x(t) = (cos t + sin t) / 2 + (x0 - 1/2) e^-t,

and a sequence of variable steps."""
import math

import numpy as np

X0 = np.array([[1.0, -0.5, 2.0]])


def exact(t):
    return 0.5 * (math.cos(t) + math.sin(t)) + (X0 - 0.5) * math.exp(-t)


def f(x, t):
    return -x + math.cos(t)


def variable_steps(h, t_end):
    """Steps cycling through h, 1.5 h, 0.7 h (ratios 1.5, 0.47, 1.43) to t_end exactly."""
    out, t, k = [], 0.0, 0
    while t < t_end - 1e-12:
        dt = min(h * (1.0, 1.5, 0.7)[k % 3], t_end - t)
        out.append(dt)
        t += dt
        k += 1
    return out
