"""Runs forced onto one time loop, and the bitwise comparisons of two run directories that the
compiled-loop tests make (the same operations on the same numbers: equal bit for bit)."""
from __future__ import annotations

import numpy as np

from capsule_fem.rundir.checkpoint import load_checkpoint
from capsule_fem.rundir.diagnostics import read_diagnostics
from capsule_fem.run.loop import Segment
from capsule_fem.run.runner import run


def run_in_loop(sc, out, loop, monkeypatch, **kw):
    """``run`` of scene ``sc`` into ``out`` with ``Segment.loop`` set to ``loop`` ("compiled" or
    "python"); quiet, and forced unless ``resume=True``."""
    monkeypatch.setattr(Segment, "loop", loop)
    return run(sc, out, quiet=True, force=not kw.get("resume", False), **kw)


def same_diagnostics(a, b) -> dict:
    """Assert that the run directories a and b hold bitwise equal diagnostics; returns a's."""
    da, db = read_diagnostics(a / "diagnostics.h5"), read_diagnostics(b / "diagnostics.h5")
    assert set(da) == set(db)
    for key in da:
        assert np.array_equal(da[key], db[key], equal_nan=True), key
    return da


def same_checkpoint(a, b) -> tuple[dict, dict]:
    """Assert that a's and b's last checkpoints hold the same state, t, step and dt; returns both."""
    ca, cb = load_checkpoint(a / "checkpoint.npz"), load_checkpoint(b / "checkpoint.npz")
    assert np.array_equal(ca["state"], cb["state"])
    assert (ca["t"], ca["step"], ca["dt"]) == (cb["t"], cb["step"], cb["dt"])
    return ca, cb


def same_instability(sc, tmp_path, monkeypatch) -> str:
    """Run ``sc`` in both loops (into tmp_path / "compiled" and / "python"), each of which must
    stop with an InstabilityError; assert the two errors read the same and their
    last_good.npz hold the same state, t and step; returns the error's text."""
    import pytest

    from capsule_fem.stepping.guards import InstabilityError
    errors = {}
    for loop in ("compiled", "python"):
        with pytest.raises(InstabilityError) as ei:
            run_in_loop(sc, tmp_path / loop, loop, monkeypatch)
        errors[loop] = str(ei.value)
    assert errors["compiled"] == errors["python"]
    a = load_checkpoint(tmp_path / "compiled" / "last_good.npz")
    b = load_checkpoint(tmp_path / "python" / "last_good.npz")
    assert np.array_equal(a["state"], b["state"]) and (a["t"], a["step"]) == (b["t"], b["step"])
    return errors["python"]
