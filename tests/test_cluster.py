"""Sweeps on a real Dask cluster (docs/guide/sweeps.md, "Running on a cluster"): a
``dask scheduler`` and ``dask worker`` processes on loopback, driven by
``capsule-fem sweep SWEEP.toml --scheduler tcp://127.0.0.1:PORT --out DIR`` exactly as the
guide writes it, and a worker host that dies mid-run (its whole process group, nanny and
worker, SIGKILLed after the run's first checkpoint).

Everything listens on 127.0.0.1 only, on a port the test picks; every process is started
in its own session and killed in the fixture's teardown; every wait is bounded.  Runs are
tiny (icosphere level 1 or 2, t_end <= 1, no bending).  Tolerances: the runner lands
exactly on t_end, on every diagnostics time and on every checkpoint time (run/runner.py
docstring), so those times are compared to float64 round-off (rel 1e-12).
"""
import contextlib
import csv
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from capsule_fem.rundir.checkpoint import load_checkpoint
from capsule_fem.rundir.diagnostics import read_diagnostics
from capsule_fem.sweep.task import STATUS_FILE

BIN = Path(sys.executable).parent
DASK, CAPSULE_FEM = BIN / "dask", BIN / "capsule-fem"
# float64 round-off on times that the runner lands on exactly (run/runner.py docstring)
T_RTOL = 1e-12
# bounded waits (s): process start-up on 2 shared cores is a few seconds; a tiny run a few more
START_S, RUN_S = 60.0, 240.0

pytestmark = pytest.mark.skipif(not (DASK.is_file() and CAPSULE_FEM.is_file()),
                                reason=f"CLUSTER NOT TESTED: no dask / capsule-fem executables in {BIN} "
                                       "(install the package with its dependencies into this environment)")

from helpers.sweeps import TINY  # noqa: E402
# a small dt_factor: ~1800 steps, long enough (seconds) to be caught between checkpoints
SLOW = TINY.replace("t_end = 0.5", "t_end = 1.0\ndt_factor = 0.005")

# --no-dashboard alone still starts an HTTP server (health, metrics) on 0.0.0.0: bind it to loopback
LOOPBACK_HTTP = ("--no-dashboard", "--dashboard-address", "127.0.0.1:0")
PINNED = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(cond, timeout, what):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


class Cluster:
    """The processes of one loopback cluster; :meth:`close` kills every one of them."""

    def __init__(self, logs: Path):
        self.logs = logs
        self.procs: list[subprocess.Popen] = []
        self.port = _free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"

    def _spawn(self, name, argv, env=None):
        log = open(self.logs / f"{name}-{len(self.procs)}.log", "w")
        p = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                             env={**os.environ, **(env or {})}, start_new_session=True)
        log.close()
        p.log_path = log.name
        self.procs.append(p)
        return p

    def start_scheduler(self, wait=True):
        self.scheduler = self._spawn("scheduler", [str(DASK), "scheduler", "--host", "127.0.0.1",
                                                   "--port", str(self.port), *LOOPBACK_HTTP])
        if wait:
            self.wait_scheduler()

    def wait_scheduler(self):
        def up():
            assert self.scheduler.poll() is None, Path(self.scheduler.log_path).read_text()
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", self.port), 0.5):
                return True
        _wait(up, START_S, f"the scheduler on {self.address}")

    def start_worker(self, nworkers=1):
        """``dask worker ADDRESS --nworkers N --nthreads 1`` as the guide writes it (with its
        nanny), thread libraries pinned; its own process group: one 'host'."""
        return self._spawn("worker", [str(DASK), "worker", self.address, "--host", "127.0.0.1",
                                      "--nworkers", str(nworkers), "--nthreads", "1", *LOOPBACK_HTTP,
                                      "--death-timeout", "60"], env=PINNED)

    def sweep(self, sweep_file, out):
        """``capsule-fem sweep SWEEP.toml --scheduler ADDRESS --out DIR`` (not waited for)."""
        return self._spawn("sweep", [str(CAPSULE_FEM), "sweep", str(sweep_file), "--scheduler", self.address,
                                     "--out", str(out)])

    def scheduler_state(self):
        """(number of workers, number of tasks) the scheduler holds, from a fresh client."""
        from distributed import Client
        with Client(self.address, timeout="20s") as c:
            info = c.scheduler_info()
            n_tasks = c.run_on_scheduler(lambda dask_scheduler: len(dask_scheduler.tasks))
        return len(info["workers"]), n_tasks

    @staticmethod
    def kill_host(p):
        """SIGKILL the whole process group of ``p`` (a worker host dying: nanny and worker)."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=30)

    def listening(self):
        """The addresses (ip, port) the cluster's processes and their children listen on."""
        import psutil
        found = set()
        for p in self.procs:
            try:
                root = psutil.Process(p.pid)
                for q in [root, *root.children(recursive=True)]:
                    found |= {(c.laddr.ip, c.laddr.port) for c in q.net_connections(kind="inet")
                              if c.status == psutil.CONN_LISTEN}
            except psutil.Error:   # ended meanwhile
                continue
        return found

    def close(self):
        for p in reversed(self.procs):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
        for p in reversed(self.procs):
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=10)


@pytest.fixture
def cluster(tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    c = Cluster(logs)
    try:
        # workers and clients retry their connection: they start up while the scheduler does
        c.start_scheduler(wait=False)
        yield c
    finally:
        c.close()


def _sweep_file(tmp_path, body, axes):
    p = tmp_path / "s.toml"
    p.write_text(f'[sweep]\nname = "c"\nretries = 1\n{body}[axes]\n{axes}\n')
    return p


def _rows(out):
    with open(Path(out) / "results.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _status(run_dir):
    return json.loads((Path(run_dir) / STATUS_FILE).read_text())


def _finish(proc, timeout=RUN_S):
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        raise AssertionError(f"capsule-fem sweep still running after {timeout:g} s:\n"
                             + Path(proc.log_path).read_text()[-3000:]) from None


def _run_dirs(out):
    plan = json.loads((Path(out) / "plan.json").read_text())
    return [Path(r["run_dir"]) for r in plan["runs"]]


def _in_progress(out):
    """(run_dir, attempt pid, checkpoint time) of a run past its first checkpoint that is
    still running, or None."""
    if not (Path(out) / "plan.json").is_file():
        return None
    for d in _run_dirs(out):
        try:
            st = _status(d)
            ck = load_checkpoint(d / "checkpoint.npz")
        except Exception:   # not started, or a file being replaced: look again
            continue
        a = st["attempts"][-1]
        if st["status"] == "running" and a["ended"] is None and 0 < ck["t"] < 1.0:
            return d, a["pid"], float(ck["t"])
        if st["status"] == "completed":   # fail now, not at the end of the wait
            raise AssertionError(f"{d} finished before it could be killed: make SLOW longer")
    return None


def _assert_resumed_and_complete(run_dir, killed_pid, t_ck, t_end=1.0):
    att = _status(run_dir)["attempts"]
    # the killed attempt never ended; the next one resumed from the checkpoint the dead
    # worker left (or a later one), i.e. not from t = 0, and finished
    assert att[0]["pid"] == killed_pid and att[0]["ended"] is None and att[0]["start_mode"] == "fresh"
    assert len(att) == 2 and att[1]["start_mode"] == "resume" and att[1]["t_start"] >= t_ck > 0
    assert att[1]["pid"] != killed_pid and att[1]["ended"] is not None and att[1]["error"] is None
    s = json.loads((run_dir / "summary.json").read_text())
    assert math.isclose(s["t_final"], t_end, rel_tol=T_RTOL)
    # the diagnostics of the two attempts join up: no time twice, nothing missing
    t = np.asarray(read_diagnostics(run_dir / "diagnostics.h5")["t"])
    assert np.all(np.diff(t) > 0) and len(t) == round(t_end / 0.05) + 1
    assert math.isclose(t[-1], t_end, rel_tol=T_RTOL)


# --------------------------------------------------------------------------------------
def test_sweep_on_dask_scheduler_and_worker_processes(tmp_path, cluster):
    p = _sweep_file(tmp_path, TINY, "flow.capillary_number = [0.1, 0.2, 0.3]")
    worker = cluster.start_worker(nworkers=2)
    cluster.wait_scheduler()
    _wait(lambda: cluster.scheduler_state()[0] == 2, START_S, "2 workers to join")
    out = tmp_path / "out"
    rc = _finish(cluster.sweep(p, out))
    log = Path(cluster.procs[-1].log_path).read_text()
    assert rc == 0, log
    rows = _rows(out)
    assert len(rows) == 3 and {r["status"] for r in rows} == {"completed"}, rows
    for r in rows:
        s = json.loads((Path(r["run_dir"]) / "summary.json").read_text())
        assert math.isclose(s["t_final"], 0.5, rel_tol=T_RTOL)
        att = _status(r["run_dir"])["attempts"]
        # ran on the external workers (not a LocalCluster of the client): their pids are
        # children of the `dask worker` process, with the pinned thread libraries
        assert len(att) == 1 and att[0]["worker"].startswith("tcp://127.0.0.1:")
        assert att[0]["pid"] != worker.pid and att[0]["env"]["NUMBA_NUM_THREADS"] == "1"
    assert "3 of 3 runs to do on 2 worker thread(s)" in log
    # loopback only: the scheduler, both workers and their nanny listen on 127.0.0.1 and nowhere else
    addrs = cluster.listening()
    assert ("127.0.0.1", cluster.port) in addrs and {ip for ip, _ in addrs} == {"127.0.0.1"}, addrs
    # (running the same command again runs nothing: tests/test_sweep.py, on a LocalCluster)


def _kill_host_mid_run(tmp_path, cluster):
    """A one-run sweep on one worker host, killed once the run is past its first checkpoint:
    (sweep file, out, the dead host, the sweep process, run dir, the run's pid, checkpoint t)."""
    p = _sweep_file(tmp_path, SLOW, "flow.capillary_number = [0.2]")
    out = tmp_path / "out"
    host = cluster.start_worker()
    sweep = cluster.sweep(p, out)
    cluster.wait_scheduler()
    run_dir, pid, t_ck = _wait(lambda: _in_progress(out), RUN_S, "a run past its first checkpoint")
    cluster.kill_host(host)
    return p, out, host, sweep, run_dir, pid, t_ck


def test_dead_worker_host_then_the_same_command_again_resumes_from_the_checkpoint(tmp_path, cluster):
    # the whole allocation dies: the worker host mid-run, then the sweep's client; a new
    # worker joins and the same command is run again
    p, out, host, sweep, run_dir, pid, t_ck = _kill_host_mid_run(tmp_path, cluster)
    assert pid not in (host.pid, sweep.pid)   # the run was in the worker process, under the nanny
    sweep.kill()                               # the client dies too (e.g. the job's end)
    sweep.wait(timeout=30)
    # the scheduler forgets the dead client's task before the new worker joins
    _wait(lambda: cluster.scheduler_state() == (0, 0), START_S, "the scheduler to drop the dead worker and task")
    assert _status(run_dir)["status"] == "running"   # what the dead attempt left
    cluster.start_worker()
    rc = _finish(cluster.sweep(p, out))
    assert rc == 0, Path(cluster.procs[-1].log_path).read_text()
    assert [r["status"] for r in _rows(out)] == ["completed"]
    _assert_resumed_and_complete(run_dir, pid, t_ck)


def test_dead_worker_host_is_resumed_by_a_new_worker_within_the_same_command(tmp_path, cluster):
    # the scheduler keeps the task of a dead worker and gives it to the next worker that
    # joins: the running `capsule-fem sweep` finishes without being restarted
    p, out, host, sweep, run_dir, pid, t_ck = _kill_host_mid_run(tmp_path, cluster)
    _wait(lambda: cluster.scheduler_state()[0] == 0, START_S, "the scheduler to notice the dead worker")
    assert sweep.poll() is None                # the sweep waits for a worker
    cluster.start_worker()
    rc = _finish(sweep)
    assert rc == 0, Path(sweep.log_path).read_text()
    assert [r["status"] for r in _rows(out)] == ["completed"]
    _assert_resumed_and_complete(run_dir, pid, t_ck)


# --------------------------------------------------------------------------------------
def test_a_run_locked_by_another_attempt_is_never_started_again(tmp_path, monkeypatch):
    # A resume that finds the run directory locked by another process (an attempt the
    # scheduler gave up on that still runs; a dead node whose flock a network file system
    # frees only when its lease expires) must raise, so that Dask retries and the retry
    # resumes: falling back to a fresh start would wipe the checkpoint as soon as the lock
    # is free.  Here the lock goes away right after the refused resume (the worst timing).
    import capsule_fem.run.runner as runner
    from capsule_fem.rundir.lock import DirectoryLock
    from capsule_fem.run.runner import RunError
    from capsule_fem.sweep.spec import parse_sweep
    from capsule_fem.sweep.task import execute_run

    def spec(t_end):
        base = {"capsule": {"shape": "sphere", "mesh_level": 1}, "membrane": {"bending_modulus": 0.0},
                "time": {"t_end": t_end},
                "output": {"diagnostics_every": 0.05, "vtk_every": 0.0, "checkpoint_every": 0.1}}
        sw = parse_sweep({"sweep": {"name": "lock"}, "base": base, "axes": {"flow.capillary_number": [0.2]}},
                         "lock").with_out(tmp_path / "out")
        (r,) = sw.runs.values()
        return r.to_dict() | {"analyze": False, "threads_per_run": 1}

    first = execute_run(spec(0.2))
    assert first["status"] == "completed" and first["start_mode"] == "fresh"
    run_dir = Path(first["run_dir"])
    t_ck = load_checkpoint(run_dir / "checkpoint.npz")["t"]
    assert math.isclose(t_ck, 0.2, rel_tol=T_RTOL)

    other = DirectoryLock(run_dir)
    other.acquire()                     # "another attempt" holds the run
    real_run, calls = runner.run, []

    def run_then_unlock(*a, **kw):
        calls.append({k: kw.get(k) for k in ("resume", "force")})
        try:
            return real_run(*a, **kw)
        finally:
            other.release()             # the other attempt ends just after the refusal

    monkeypatch.setattr(runner, "run", run_then_unlock)
    with pytest.raises(RunError, match="in use by another run"):
        execute_run(spec(0.4))          # t_end raised: a resume
    assert calls == [{"resume": True, "force": None}]   # no second, fresh start
    att = _status(run_dir)["attempts"][-1]
    assert att["start_mode"] == "resume" and "in use" in att["error"] and "note" not in att
    # nothing was wiped: the checkpoint and the results of the first attempt are as they were
    assert math.isclose(load_checkpoint(run_dir / "checkpoint.npz")["t"], t_ck, rel_tol=T_RTOL)
    assert len(read_diagnostics(run_dir / "diagnostics.h5")["t"]) == 5
    # the retry (Dask's, or the next sweep) resumes
    monkeypatch.setattr(runner, "run", real_run)
    again = execute_run(spec(0.4))
    assert again["start_mode"] == "resume" and math.isclose(again["t_final"], 0.4, rel_tol=T_RTOL)
    assert len(read_diagnostics(run_dir / "diagnostics.h5")["t"]) == 9
