"""The sparse preconditioner of the implicit step's stage solves (capsule_fem.model.
preconditioner; docs/theory.md, "The preconditioner"): it must leave the solution of
(I - gamma h W) k = r alone, make GMRES converge in fewer iterations where the system is stiff,
keep resumed runs bit for bit, and give way quietly when it cannot be factorised."""
from __future__ import annotations

import numpy as np
import pytest
from helpers.loops import same_checkpoint, same_diagnostics
from scipy.sparse.linalg import LinearOperator, gmres
from test_ros34pw2 import _scene

import capsule_fem.model.preconditioner as pcm
import capsule_fem.stepping.rosenbrock as ros
from capsule_fem.model.model import build_model
from capsule_fem.model.scene import parse_scene
from capsule_fem.rundir.diagnostics import read_diagnostics
from capsule_fem.run.runner import run
from capsule_fem.stepping.ros34pw2 import GAMMA


def _stage_system(level, h=0.1):
    # the heavy case's parameters (lambda 5, Ca 0.65, kB 0.2) at the rest shape; gamma h with
    # the step the converged runs take (~0.1 over t = 300 at 642 and 2562 nodes)
    model = build_model(parse_scene(_scene(level)))
    x = model.initial_state()
    n = model.n_nodes
    W = model.stiff_jacobian(x)
    a = GAMMA * h

    def matvec(v):
        v = np.asarray(v).reshape(n, 3)
        return (v - a * W(v)).ravel()

    return model, x, a, matvec, 3 * n


def _gmres(matvec, n, r, M=None, rtol=1e-10):
    its = [0]
    op = LinearOperator((n, n), matvec=(lambda y: matvec(M(y))) if M else matvec)
    y, info = gmres(op, r, x0=r.copy(), rtol=rtol, atol=0.0, restart=40, maxiter=20,
                    callback=lambda _: its.__setitem__(0, its[0] + 1), callback_type="pr_norm")
    assert info == 0
    return (M(y) if M else y), its[0]


def test_it_changes_the_iterations_not_the_solution():
    # level 3, where the stiff modes set the iteration count: a random right-hand side (all
    # wavelengths) took 17 iterations unaided and 6 preconditioned to a relative residual of
    # 1e-4 (performance report, section 21); to 1e-10 the two solutions of the same system must
    # agree to within the residual times the conditioning (1e-7 relative leaves a factor 1000),
    # and the preconditioned solve must take at most half the iterations
    model, x, a, matvec, n = _stage_system(3)
    M = model.stiff_preconditioner(x, a)
    assert M is not None
    r = np.random.default_rng(1).standard_normal(n)
    k0, its0 = _gmres(matvec, n, r)
    k1, its1 = _gmres(matvec, n, r, M)
    assert np.linalg.norm(k1 - k0) <= 1e-7 * np.linalg.norm(k0)
    assert its1 <= its0 / 2, (its0, its1)


def test_a_failed_factorisation_leaves_gmres_unpreconditioned(monkeypatch):
    model, x, a, _, _ = _stage_system(1)

    def singular(*args, **kwargs):
        raise RuntimeError("Factor is exactly singular")

    monkeypatch.setattr(pcm, "spilu", singular)
    assert model.stiff_preconditioner(x, a) is None
    integ = ros.ROS2()
    integ.precondition = model.stiff_preconditioner
    integ._pc_its = ros.PC_START_ITERATIONS + 1      # as after a long unaided solve
    integ._x_step = x
    assert integ._preconditioner(a) is None and integ._pc is False   # not tried again each solve


def _always(monkeypatch):
    # build the preconditioner from the first solve (a level-1 run never needs it); returns the
    # list of the gamma h it was built for
    from capsule_fem.model.model import Model

    built, build = [], Model.stiff_preconditioner
    monkeypatch.setattr(ros, "PC_START_ITERATIONS", -1)
    monkeypatch.setattr(Model, "stiff_preconditioner",
                        lambda self, state, a: built.append(a) or build(self, state, a))
    return built


def test_a_preconditioned_run_keeps_its_results(tmp_path, monkeypatch):
    # the level-1 lambda = 5 run of tests/test_ros34pw2.py to t = 1, with and without: the
    # solves stop at a relative residual of 1e-4 either way, which bounds the difference (at a
    # fixed step of 1/64 the unpreconditioned run's own noise from it was ~1e-7 in D and 4e-6
    # deg in theta; here 1e-5 and 1e-3 deg, the agreement test_ros34pw2 asks of abm4 / 100)
    run(parse_scene(_scene()), tmp_path / "plain", quiet=True)
    built = _always(monkeypatch)
    run(parse_scene(_scene()), tmp_path / "pc", quiet=True)
    assert built      # from a start step of 1e-3 the step grows ~100x: rebuilt for gamma h
    a, b = (read_diagnostics(tmp_path / d / "diagnostics.h5") for d in ("plain", "pc"))
    assert a["t"][-1] == pytest.approx(1.0) and b["t"][-1] == pytest.approx(1.0)
    assert abs(a["taylor_deformation"][-1] - b["taylor_deformation"][-1]) < 1e-5
    assert abs(a["theta_deg"][-1] - b["theta_deg"][-1]) < 1e-3


def test_resume_with_a_preconditioner_is_bitwise_the_uninterrupted_run(tmp_path, monkeypatch):
    _always(monkeypatch)
    run(parse_scene(_scene()), tmp_path / "whole", quiet=True)
    run(parse_scene(_scene(time__t_end=0.5)), tmp_path / "parts", quiet=True)
    run(parse_scene(_scene()), tmp_path / "parts", quiet=True, resume=True)
    same_diagnostics(tmp_path / "whole", tmp_path / "parts")
    same_checkpoint(tmp_path / "whole", tmp_path / "parts")
