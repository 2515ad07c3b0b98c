"""A run that crashes at a record and is resumed from its checkpoint, and the bitwise
comparison of two runs' diagnostics."""
from __future__ import annotations

import numpy as np
import pytest

from capsule_fem.rundir.checkpoint import load_checkpoint
from capsule_fem.rundir.diagnostics import read_diagnostics
from capsule_fem.run.runner import run


class Crash(RuntimeError):
    """Stands for SIGKILL: raised from inside the loop, no clean-up beyond `finally`."""


def crash_then_resume(scene, out, t_crash: float):
    """Run ``scene`` into ``out``, crash at the first record at or after ``t_crash``, then
    resume; returns (the checkpoint the resume started from, the resumed run's summary)."""
    def hook(run_, rec):
        if rec["t"] >= t_crash - 1e-12:
            raise Crash(f"simulated crash at t = {rec['t']}")

    with pytest.raises(Crash):
        run(scene, out, quiet=True, on_record=hook)
    ck = load_checkpoint(out / "checkpoint.npz")
    return ck, run(scene, out, resume=True, quiet=True)


def assert_same_diagnostics(a, b):
    """The diagnostics of run directories a and b are bitwise equal (same operations on the
    same numbers)."""
    da, db = read_diagnostics(a / "diagnostics.h5"), read_diagnostics(b / "diagnostics.h5")
    assert len(db["t"]) == len(da["t"])
    for key in da:
        assert np.array_equal(da[key], db[key], equal_nan=True), key
