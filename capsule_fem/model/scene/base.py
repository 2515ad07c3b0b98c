"""What every scene section shares: the error type, the strict base model and the checks of
single values (finite, positive, bounded) whose messages name the rule that failed."""
from __future__ import annotations

import math
from typing import ClassVar

from pydantic import BaseModel, ConfigDict, model_serializer

__all__ = ["SceneError", "SHAPES", "LAWS", "FLOWS", "SCHEMES", "IMPLICIT_SCHEMES", "ERROR_CONTROLLED_SCHEMES", "MAX_RECORDS", "TOO_DEEP",
           "os_error_reason"]

SHAPES = ("sphere", "prolate", "oblate")
LAWS = ("skalak", "neo-hookean", "tension")
FLOWS = ("simple-shear", "planar-extension")
SCHEMES = ("ab2", "ab3", "abm4", "ros2", "ros34pw2", "rk2")
# the linearly implicit schemes (elastic capsules only; no explicit stability limit)
IMPLICIT_SCHEMES = ("ros2", "ros34pw2")
# the schemes with an error estimate (time.tolerance > 0)
ERROR_CONTROLLED_SCHEMES = ("ab2", "ab3", "abm4", "ros2", "ros34pw2")


def _either(names) -> str:
    """'"a", "b" or "c"': the names quoted, for a message."""
    quoted = [f'"{n}"' for n in names]
    return quoted[0] if len(quoted) == 1 else ", ".join(quoted[:-1]) + " or " + quoted[-1]

# the message for a TOML text nested deeper than the reader (tomllib recurses) can go
TOO_DEEP = "arrays or inline tables nested too deeply"

# records per run above which a scene is refused (output intervals far too small)
MAX_RECORDS = {"diagnostics_every": 1e7, "vtk_every": 1e5, "checkpoint_every": 1e6}


class SceneError(ValueError):
    """A scene file or override is invalid; the message names the key and what is allowed."""


class _Section(BaseModel):
    # strict: TOML already carries types, so "0.2" (a string) or 1 (for a bool) is an
    # error rather than silently coerced; integers are still accepted for floats.
    model_config = ConfigDict(extra="forbid", validate_assignment=True, strict=True)
    # keys added after 0.1 that are left out of the dump while they hold their defaults, so
    # the resolved TOML of a scene that does not use them -- in scene.toml, the checkpoint,
    # diagnostics.h5 and a sweep's run identity -- is the text it was before they existed
    LEFT_OUT_AT_DEFAULT: ClassVar[tuple[str, ...]] = ()

    @model_serializer(mode="wrap")
    def _dump(self, handler):
        d = handler(self)
        if isinstance(d, dict):
            for key in self.LEFT_OUT_AT_DEFAULT:
                if getattr(self, key) == type(self).model_fields[key].default:
                    d.pop(key, None)
        return d


def _finite(v: float, what: str) -> float:
    if not math.isfinite(v):
        raise ValueError(f"must be a finite number ({what})")
    return v


def _e(x: float) -> str:
    """1000.0 -> "1e3" (the spelling of the bounds in the docs and messages)."""
    m, e = f"{x:.0e}".split("e")
    return f"{m}e{int(e)}"


def _at_most(v: float, hi: float, what: str) -> float:
    if v > hi:
        raise ValueError(f"must be {what}, got {v:g} (larger than {_e(hi)})")
    return v


def _positive(v: float, hi: float | None = None, note: str = "") -> float:
    """A finite number > 0 (and <= hi when given), or ValueError saying which rule failed."""
    _finite(v, "> 0")
    if v <= 0:
        raise ValueError(f"must be > 0{note}, got {v}")
    return v if hi is None else _at_most(v, hi, f"in (0, {_e(hi)}]")


def _non_negative(v: float, hi: float | None = None, note: str = "") -> float:
    """A finite number >= 0 (and <= hi when given), or ValueError saying which rule failed."""
    _finite(v, ">= 0")
    if v < 0:
        raise ValueError(f"must be >= 0{note}, got {v}")
    return v if hi is None else _at_most(v, hi, f"in [0, {_e(hi)}]")


def os_error_reason(exc: BaseException) -> str:
    """The reason of an OSError without the (possibly very long) file name; else the message."""
    return exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)


def _short(v, n: int = 60) -> str:
    """repr of an offending value, cut to ``n`` characters (a 400-digit integer...)."""
    r = repr(v).replace("\n", " ")
    return r if len(r) <= n else r[: n - 3] + "..."


