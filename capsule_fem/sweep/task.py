"""What a sweep worker does for one run: skip it, resume it, or start it; record each attempt.

:func:`execute_run` is the Dask task (a plain function of plain dicts, so any worker
that can import ``capsule_fem`` runs it).  For the run directory ``RUN_DIR``:

* ``summary.json`` with ``t_final >= t_end``: finished, nothing is run;
* ``checkpoint.npz``: resume from it (``runner.run(..., resume=True)``), which also
  extends a finished run whose ``time.t_end`` was raised; a checkpoint that cannot be
  resumed (damaged, or a run killed before its first checkpoint) -> start again; a run
  directory locked by another process (``DIR/.lock``) -> raise (Dask retries; the retry
  resumes), never start again;
* otherwise start (``force=True`` clears the remains of a run killed early); a
  continuation step starts from its predecessor's final state
  (``runner.run(..., initial_state_from=PREV_RUN_DIR)``).

An :class:`~capsule_fem.stepping.guards.InstabilityError` is deterministic, so it is not
retried: the task returns status ``"unstable"`` with the message.  Any other exception
propagates, and Dask retries the task (``retries``); the retry resumes from the
checkpoint.  Each attempt is appended to ``RUN_DIR/sweep_run.json`` (pid, host, worker,
how it started, when it ended, its error), so a worker killed mid-run leaves an attempt
without an end, and the next attempt shows how it resumed.

Threads: ``threads_per_run`` caps Numba's threads in the task's thread
(``numba.set_num_threads``), on top of the ``NUMBA_NUM_THREADS`` / ``OMP_NUM_THREADS`` /
``OPENBLAS_NUM_THREADS`` the sweep's LocalCluster sets before its workers start.
"""
from __future__ import annotations

import inspect
import os
import socket
import time
import traceback
from pathlib import Path

from capsule_fem.rundir.names import ANALYSIS, CHECKPOINT, SUMMARY, SWEEP_STATUS

__all__ = ["execute_run", "run_finished", "read_status", "write_status", "supports_continuation",
           "STATUS_FILE", "TOPIC", "T_END_RTOL"]

STATUS_FILE = SWEEP_STATUS
TOPIC = "capsule-fem-sweep"
# t_final >= t_end within this relative tolerance counts as finished (the runner lands
# exactly on t_end; the tolerance only absorbs float64 round-off of the time sum)
T_END_RTOL = 1e-9


def supports_continuation() -> bool:
    """True when :func:`capsule_fem.run.runner.run` takes ``initial_state_from``."""
    from capsule_fem.run.runner import run
    return "initial_state_from" in inspect.signature(run).parameters


def _read_json(path: Path):
    import json
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def run_finished(run_dir, t_end: float):
    """The run's summary dict if it has reached ``t_end``, else None."""
    s = _read_json(Path(run_dir) / SUMMARY)
    if not isinstance(s, dict) or s.get("t_final") is None:
        return None
    return s if s["t_final"] >= t_end * (1 - T_END_RTOL) else None


def read_status(run_dir) -> dict:
    st = _read_json(Path(run_dir) / STATUS_FILE)
    return st if isinstance(st, dict) else {"attempts": []}


def write_status(run_dir, status: dict) -> None:
    from capsule_fem.rundir.atomic import write_json_atomic
    status["updated"] = time.time()
    write_json_atomic(Path(run_dir) / STATUS_FILE, status)


def _emit(event: dict) -> None:
    """Tell the sweep's client (subscribed to TOPIC) about the run; no-op outside a worker."""
    try:
        from distributed import get_worker
        get_worker().log_event(TOPIC, event)
    except Exception:  # not in a Dask worker, or no scheduler: progress is best effort
        pass


def _worker_address() -> str:
    try:
        from distributed import get_worker
        return get_worker().address
    except Exception:
        return ""


def _set_threads(n: int) -> int:
    import numba
    numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))
    return numba.get_num_threads()


def _analyze(run_dir: Path):
    """Write RUN_DIR/analysis.json; returns None or the reason it could not."""
    from capsule_fem.post.analyze import analyze_run
    from capsule_fem.rundir.atomic import write_json_atomic

    try:
        write_json_atomic(run_dir / ANALYSIS, analyze_run(run_dir))
    except Exception as exc:  # analysis is a convenience: never fail a finished run over it
        return f"{type(exc).__name__}: {exc}"
    return None


def _in_use(exc) -> bool:
    """True for the runner's error on a directory whose lock another process holds."""
    from capsule_fem.rundir.lock import DirectoryInUse
    return isinstance(exc, DirectoryInUse) or isinstance(exc.__context__, DirectoryInUse)


def _start(run, scene, run_dir, init_from):
    kw = {"initial_state_from": init_from} if init_from else {}
    return run(scene, run_dir, force=True, quiet=True, **kw)


def execute_run(spec: dict, prev: dict | None = None) -> dict:
    """Run one :class:`~capsule_fem.sweep.spec.RunSpec` (as a dict); returns a result dict.

    ``prev`` is the predecessor's result for a continuation step (Dask passes the
    result of the task it depends on).  Result keys: ``run_id``, ``run_dir``,
    ``status`` (``"completed"`` | ``"unstable"`` | ``"skipped"``), ``ran`` (False when
    it was already finished), ``start_mode`` (``"finished"`` | ``"fresh"`` | ``"resume"``
    | ``"restart"``), ``wall_s`` (this attempt), ``t_final``, ``error``, ``analysis_error``.
    """
    from capsule_fem.model.scene import parse_scene
    from capsule_fem.run.runner import RunError, run
    from capsule_fem.rundir.checkpoint import CheckpointError, load_checkpoint
    from capsule_fem.stepping.guards import InstabilityError

    run_dir = Path(spec["run_dir"])
    rid = spec["run_id"]
    t_end = float(spec["t_end"])
    result = {"run_id": rid, "run_dir": str(run_dir), "status": "completed", "ran": False,
              "start_mode": "finished", "wall_s": 0.0, "t_final": None, "error": None,
              "analysis_error": None}

    init_from = None
    if spec.get("predecessor"):
        if prev is None or prev.get("status") != "completed":
            why = "did not run" if prev is None else f"ended {prev.get('status')}: {prev.get('error')}"
            result.update(status="skipped", error=f"predecessor {spec['predecessor']} {why}")
            run_dir.mkdir(parents=True, exist_ok=True)
            st = read_status(run_dir)
            st.update(run_id=rid, status="skipped", error=result["error"])
            write_status(run_dir, st)
            return result
        init_from = prev["run_dir"]

    done = run_finished(run_dir, t_end)
    if done is not None:
        result["t_final"] = done["t_final"]
        return result

    threads = _set_threads(spec.get("threads_per_run", 1))
    run_dir.mkdir(parents=True, exist_ok=True)
    ck = run_dir / CHECKPOINT
    mode, t_start = "fresh", 0.0
    if ck.is_file():
        try:
            t_start = load_checkpoint(ck)["t"]
            mode = "resume"
        except CheckpointError:
            mode = "restart"
    st = read_status(run_dir)
    attempt = {"pid": os.getpid(), "host": socket.gethostname(), "worker": _worker_address(),
               "start_mode": mode, "t_start": t_start, "started": time.time(), "ended": None,
               "numba_threads": threads, "env": {k: os.environ.get(k) for k in
                                                 ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS",
                                                  "OPENBLAS_NUM_THREADS")},
               "initial_state_from": init_from, "error": None}
    st.setdefault("attempts", []).append(attempt)
    st.update(run_id=rid, status="running", error=None)
    write_status(run_dir, st)
    _emit({"run_id": rid, "event": "start", "pid": os.getpid(), "start_mode": mode, "t_start": t_start})

    wall0, cpu0 = time.perf_counter(), time.process_time()
    try:
        try:
            # validated when the sweep was planned; checked again here, where it runs (a mesh
            # file may be missing on this machine)
            scene = parse_scene(spec["scene"], source=f"sweep run {rid}")
            if mode == "resume":
                try:
                    summary = run(scene, run_dir, resume=True, quiet=True)
                except (RunError, CheckpointError, OSError) as exc:
                    if _in_use(exc):
                        # another attempt still holds the run (a worker the scheduler gave up on
                        # but that runs on, a dead node whose lock the file server has not freed
                        # yet): never start it again from t = 0 -- raise, and the retry resumes
                        raise
                    # e.g. killed while the diagnostics were being rebuilt: start again
                    attempt["start_mode"] = mode = "restart"
                    attempt["note"] = f"resume failed ({type(exc).__name__}: {exc}); started again"
                    summary = _start(run, scene, run_dir, init_from)
            else:
                summary = _start(run, scene, run_dir, init_from)
        except InstabilityError as exc:
            result.update(status="unstable", error=str(exc), ran=True, start_mode=mode)
            st.update(status="unstable", error=str(exc))
            attempt["error"] = str(exc)
        except BaseException as exc:
            attempt["error"] = f"{type(exc).__name__}: {exc}"
            attempt["traceback"] = traceback.format_exc(limit=8)
            st.update(status="error", error=attempt["error"])
            _emit({"run_id": rid, "event": "error", "error": attempt["error"]})
            raise
        else:
            result.update(ran=True, start_mode=mode, t_final=summary.get("t_final"))
            st.update(status="completed", error=None)
            if spec.get("analyze", True):
                result["analysis_error"] = _analyze(run_dir)
                st["analysis_error"] = result["analysis_error"]
    finally:
        result["wall_s"] = time.perf_counter() - wall0
        attempt["ended"] = time.time()
        attempt["wall_s"] = result["wall_s"]
        # CPU seconds of the worker process during the attempt (its run thread + Dask's own)
        attempt["cpu_s"] = result["cpu_s"] = time.process_time() - cpu0
        write_status(run_dir, st)
    _emit({"run_id": rid, "event": "end", "status": result["status"], "wall_s": result["wall_s"]})
    return result
