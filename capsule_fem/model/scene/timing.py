"""The ``[time]`` section: the time-stepping scheme, its step rule and the stability guards."""
from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, ValidationInfo, field_validator, model_validator

from .base import ERROR_CONTROLLED_SCHEMES, _either, _non_negative, _positive, _Section

__all__ = ["TimeSection", "positive_tolerance"]


def positive_tolerance(data: Any) -> bool:
    """A time table whose tolerance is a number > 0 (error-controlled stepping)."""
    return (isinstance(data, dict) and isinstance(data.get("tolerance"), (int, float))
            and not isinstance(data.get("tolerance"), bool) and data["tolerance"] > 0)


class TimeSection(_Section):
    LEFT_OUT_AT_DEFAULT = ("tolerance",)

    t_end: float = Field(
        200.0,
        description="Simulated time at which the run ends, in units of 1/gammadot (strain units).",
        json_schema_extra={"allowed": "a finite number in (0, 1e6]"})
    dt_factor: float = Field(
        0.02,
        description="Time step factor: dt = dt_factor Ca l_min, with l_min the shortest edge "
                    "of the current mesh (in units of a); 0.02 is the paper's value.",
        json_schema_extra={"allowed": "a finite number in (0, 1e3]"})
    scheme: Literal["ab2", "ab3", "abm4", "ros2", "ros34pw2", "rk2"] = Field(
        "ab2",
        description="Time integrator: \"ab2\", variable-step second-order Adams-Bashforth (one "
                    "velocity evaluation per step); \"ab3\", third order (one evaluation, "
                    "longer steps at a given accuracy, smaller stability caps); \"abm4\", the "
                    "fourth-order Adams-Bashforth-Moulton predictor-corrector (two evaluations, "
                    "a stability interval 1.93x AB2's); \"ros2\", the linearly implicit "
                    "second-order Rosenbrock-W method (two evaluations and two linear solves, "
                    "no explicit stability limit: steps set by accuracy; elastic capsules "
                    "only); \"ros34pw2\", the linearly implicit third-order Rosenbrock-W "
                    "method (four evaluations and four linear solves, longer steps at a given "
                    "accuracy than ros2; elastic capsules only); \"rk2\", Heun's method (two).")
    bending_dt_factor: float = Field(
        0.2,
        description="Cap from the bending stiffness: dt <= bending_dt_factor Ca l_min^3 / kB "
                    "(no cap when kB = 0).",
        json_schema_extra={"allowed": "a finite number in (0, 1e3]"})
    max_dt: float = Field(
        0.0,
        description="Largest time step, in units of 1/gammadot; 0 sets no cap.",
        json_schema_extra={"allowed": "a finite number >= 0 (0 = no cap)"})
    volume_correction: bool = Field(
        True,
        description="Remove the spurious volume flux from the node velocity at every "
                    "evaluation (an incompressible inner fluid keeps the volume; the P1 "
                    "boundary-integral discretisation leaks it at a steady rate that falls with "
                    "mesh refinement, docs/theory.md, \"Motion of the nodes\"); the volume drift "
                    "rate is recorded either way. false leaves the leak in.")
    max_volume_change: float = Field(
        0.1,
        description="Guard: the run stops with an instability error when |V / V0 - 1| exceeds "
                    "this fraction.",
        json_schema_extra={"allowed": "a finite number > 0"})
    max_area_change: float = Field(
        2.0,
        description="Guard: the run stops with an instability error when |A / A0 - 1| exceeds "
                    "this fraction.",
        json_schema_extra={"allowed": "a finite number > 0"})
    max_energy: float = Field(
        100.0,
        description="Guard: the run stops with an instability error when the membrane energy "
                    "per unit rest area exceeds this, in units of G.",
        json_schema_extra={"allowed": "a finite number > 0"})
    tolerance: float = Field(
        0.0,
        description="Error-controlled stepping when > 0: the bound on the estimated local error "
                    "of the node positions per unit time (AB3 - AB2 difference under scheme ab2, "
                    "AB4 - AB3 under ab3, there the median of its last 7 steps, the PECE error "
                    "from the fourth difference under abm4, the median of its last 9, the "
                    "embedded first-order solution's difference under ros2, the embedded "
                    "second-order one's under ros34pw2; largest "
                    "over the nodes), in units of a per 1/gammadot; dt_factor and "
                    "bending_dt_factor then cap the step (stability) and default to 0.08 and 0.4 "
                    "at viscosity_ratio 1 (x 6/11 under ab3, x 1.67 under abm4, x 1000 under "
                    "ros2 and ros34pw2, a safeguard only), "
                    "scaled with the viscosity ratio (x (1 + lambda) / 2 below 1, x (1 + 0.4 "
                    "(lambda - 1)) above, held from lambda 20 on). 0 = the fixed rule "
                    "dt = dt_factor Ca l_min.",
        json_schema_extra={"allowed": "a finite number >= 0 (0 = fixed rule); needs scheme = \"ab2\", \"ab3\", \"abm4\", \"ros2\" or \"ros34pw2\""})

    @model_validator(mode="before")
    @classmethod
    def _tolerance_caps(cls, data: Any) -> Any:
        """Under a tolerance, the stability caps not given default to the error-controlled
        ones at lambda = 1 (the scene fills them in first at its own lambda, see
        Scene._tolerance_caps); the resolved scene lists them, so a resume reproduces the run."""
        if positive_tolerance(data):
            from capsule_fem.stepping.control import tolerance_caps
            dt_factor, bending_dt_factor = tolerance_caps(1.0, data.get("scheme", "ab2"))
            data = {"dt_factor": dt_factor, "bending_dt_factor": bending_dt_factor, **data}
        return data

    @field_validator("tolerance")
    @classmethod
    def _tol(cls, v: float, info: ValidationInfo) -> float:
        v = _non_negative(v, note=" (0 = fixed rule)")
        if v > 0 and info.data.get("scheme", "ab2") not in ERROR_CONTROLLED_SCHEMES:
            raise ValueError(f'> 0 needs scheme = {_either(ERROR_CONTROLLED_SCHEMES)} (the schemes '
                             f'with an error estimate), got scheme = "{info.data["scheme"]}"')
        return v

    @field_validator("t_end", "dt_factor", "bending_dt_factor", "max_volume_change",
                     "max_area_change", "max_energy")
    @classmethod
    def _pos(cls, v: float, info: ValidationInfo) -> float:
        return _positive(v, {"t_end": 1e6, "dt_factor": 1e3, "bending_dt_factor": 1e3}.get(info.field_name))

    @field_validator("max_dt")
    @classmethod
    def _nonneg(cls, v: float) -> float:
        return _non_negative(v, note=" (0 = no cap)")


