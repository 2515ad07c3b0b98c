"""A third-order linearly implicit step: ROS34PW2, the four-stage Rosenbrock-W method of
Rang & Angermann (BIT Numer. Math. 45, 2005, 761-787), with an embedded second-order
solution for error control.

The method, for x' = f(x, t) with a matrix W standing in for the Jacobian (docs/theory.md,
"Numerics", "The linearly implicit step")::

    (I - gamma h W) k_i = f(x_n + h sum_j alpha_ij k_j, t_n + c_i h) + h W sum_j gamma_ij k_j
    x_{n+1} = x_n + h sum_i b_i k_i,        x^_{n+1} = x_n + h sum_i b^_i k_i

(j < i in the sums; c_i = sum_j alpha_ij).  It is of third order for *any* W (a W-method:
the order conditions hold without W = df/dx), L-stable and stiffly accurate when W is the
Jacobian, and its embedded solution is of second order.  The stages are solved in the
variables u_i = sum_{j <= i} gamma_ij k_j (Hairer & Wanner, Solving ODEs II, section IV.7),
which needs no product of W with earlier stages::

    (I - gamma h W) u_i = gamma [f(x_n + h sum_j a_ij u_j, t_n + c_i h) - sum_j g_ij u_j]

with a = alpha Gamma^-1, g the strictly lower part of Gamma^-1, and the step
x_{n+1} = x_n + h sum_i m_i u_i, m = b Gamma^-1.  A non-autonomous f needs no time
derivative: t is a state whose row of W is zero, and the W-method's order holds for that W.

Cost: three velocity evaluations at the stages, one at the step's end (the next step's
first stage and the dense output's slope), and four GMRES solves.  Against ROS2 this is
twice the work per step, bought back by the estimate: x_{n+1} - x^_{n+1} is of second order,
so est / h grows like h^2 and at a given tolerance the step grows like sqrt(tolerance),
not like the tolerance.  Error control, rejection, dense output, checkpoints and the GMRES
solves are those of :class:`capsule_fem.stepping.rosenbrock.ROS2`.
"""
from __future__ import annotations

import numpy as np

from .guards import InstabilityError
from .rosenbrock import ROS2, _checkpoint_names, _row_max

__all__ = ["ALPHA", "B_EMBEDDED", "GAMMA", "GAMMA_MATRIX", "ROS34PW2", "B"]

# Rang & Angermann (2005), Table 4.1 (ROS34PW2)
GAMMA = 4.3586652150845900e-01
ALPHA = np.array([[0.0, 0.0, 0.0, 0.0],
                  [8.7173304301691801e-01, 0.0, 0.0, 0.0],
                  [8.4457060015369423e-01, -1.1299064236484185e-01, 0.0, 0.0],
                  [0.0, 0.0, 1.0, 0.0]])
GAMMA_MATRIX = np.array([[GAMMA, 0.0, 0.0, 0.0],
                         [-8.7173304301691801e-01, GAMMA, 0.0, 0.0],
                         [-9.0338057013044082e-01, 5.4180672388095326e-02, GAMMA, 0.0],
                         [2.4212380706095346e-01, -1.2232505839045147e+00,
                          5.4526025533510214e-01, GAMMA]])
B = np.array([2.4212380706095346e-01, -1.2232505839045147e+00, 1.5452602553351020e+00,
              4.3586652150845900e-01])
B_EMBEDDED = np.array([3.7810903145819369e-01, -9.6042292212423178e-02, 0.5,
                       2.1793326075422950e-01])

# the tableau in the variables u (module docstring)
_GINV = np.linalg.inv(GAMMA_MATRIX)
_A = ALPHA @ _GINV
_G = np.tril(_GINV, -1)
_M = B @ _GINV
_E = (B - B_EMBEDDED) @ _GINV
_C = ALPHA.sum(axis=1)
STAGES = 4


class ROS34PW2(ROS2):
    """The Rosenbrock-W method ROS34PW2 of the module docstring; ``stiff`` must be set (the
    function x -> (v -> W v)) before the first step."""

    name = "ros34pw2"
    order = 3
    evaluations_per_step = 4
    checkpoint_names = _checkpoint_names("ros34pw2")
    gamma = GAMMA
    estimate_power = 2

    def step(self, f, x, t, h):
        x, f0, W = self._begin(f, x, t)
        u = []
        try:
            for i in range(STAGES):
                if i == 0:
                    rhs = f0
                else:
                    xi = x.copy()
                    for j in range(i):
                        if _A[i, j] != 0.0:
                            xi += (h * _A[i, j]) * u[j]
                    rhs = f(xi, t + _C[i] * h)
                    self.evaluations += 1
                    for j in range(i):
                        rhs = rhs - _G[i, j] * u[j]
                u.append(self._solve(W, GAMMA * rhs, h))
        except InstabilityError as exc:
            raise InstabilityError(exc.cause, t + h) from None
        x_new = x + h * sum(_M[i] * u[i] for i in range(STAGES))
        self._control(lambda: _row_max(sum(_E[i] * u[i] for i in range(STAGES)),
                                       self.error_rows), h)      # est / h
        return self._finish(f, x, f0, x_new, t, h)
