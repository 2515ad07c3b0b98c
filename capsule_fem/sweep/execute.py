"""Running a sweep on dask.distributed: one task per run, continuation steps as dependent tasks.

:func:`run_sweep` writes ``OUT/sweep.toml`` (the sweep file as given) and ``OUT/plan.json``
(every run: id, directory, resolved scene, swept values, predecessor), then

1. skips the runs that are finished (``summary.json`` reached ``t_end``) or ended
   unstable in an earlier sweep (an InstabilityError repeats: change the scene instead);
2. submits the others with :func:`capsule_fem.sweep.task.execute_run`: independent runs
   in parallel, a continuation step depending on the task of the run before it;
   ``retries`` re-submissions of a task that raised (each one resumes from the run's
   checkpoint);
3. reports ``done / running / failed`` and an ETA every ``progress_every`` seconds and
   at each finished run;
4. writes ``OUT/results.csv`` (:mod:`capsule_fem.sweep.results`), also when interrupted.

Where the runs go: a :class:`distributed.LocalCluster` of ``workers`` processes with one
thread each (default: as many as cores, at most the number of runs), started with
``NUMBA_NUM_THREADS``, ``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS`` and
``MKL_NUM_THREADS`` = ``threads_per_run`` set before each worker process is spawned, so
N workers use N cores, not N x cores; or an existing scheduler (``scheduler="tcp://host:8786"``)
whose workers see the same file system.  A worker that dies (killed, out of memory,
node lost) takes its run with it; the scheduler gives the task to another worker, and
that attempt resumes from the run's last checkpoint.  A task whose workers died more
than ``distributed.scheduler.allowed-failures`` times (default 3) is recorded as failed.
"""
from __future__ import annotations

import logging
import math
import os
import sys
import threading
import time
import uuid
from contextlib import contextmanager
from pathlib import Path

from .results import results_rows, write_results
from .spec import Sweep, SweepError
from .task import (
    TOPIC,
    execute_run,
    read_status,
    run_finished,
    supports_continuation,
    write_status,
)

__all__ = ["run_sweep", "open_client", "pinned_environment", "default_workers", "SweepOutcome"]

PROGRESS_EVERY_S = 10.0


def pinned_environment(threads: int = 1) -> dict:
    """Environment of a worker process: every threaded library limited to ``threads``."""
    n = str(int(threads))
    return {"NUMBA_NUM_THREADS": n, "OMP_NUM_THREADS": n, "OPENBLAS_NUM_THREADS": n, "MKL_NUM_THREADS": n}


def default_workers(n_runs: int, threads: int = 1) -> int:
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(n_runs, cores // max(threads, 1)))


@contextmanager
def open_client(workers: int = 1, scheduler: str | None = None, threads_per_run: int = 1):
    """A :class:`distributed.Client`: on ``scheduler``, or on a new LocalCluster of
    ``workers`` single-thread processes whose thread libraries are pinned (see module doc)."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise SweepError(f"--scheduler {scheduler}: cannot connect ({type(exc).__name__}: {exc})") from None
        try:
            yield client
        finally:
            client.close()
        return
    env = pinned_environment(threads_per_run)
    saved = {k: os.environ.get(k) for k in env}
    pre = dict(dask.config.get("distributed.nanny.pre-spawn-environ", default={}) or {})
    try:
        # pre-spawn: set before the process starts, i.e. before numpy / numba read them.
        # (The nanny sets them in this process's environment to do so; restored below.)
        with dask.config.set({"distributed.nanny.pre-spawn-environ": {**pre, **env}}):
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.ERROR, env=env)
        try:
            client = Client(cluster)
            try:
                yield client
            finally:
                client.close()
        finally:
            cluster.close()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _fmt_s(s: float) -> str:
    if not math.isfinite(s):
        return "n/a"
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else (f"{m}m{sec:02d}s" if m else f"{sec}s")


class _Progress:
    """done / running / failed counts and an ETA, as periodic log lines."""

    def __init__(self, name, total, before, stream, quiet, every):
        self.name, self.total, self.before = name, total, before
        self.stream, self.quiet, self.every = stream, quiet, every
        self.lock = threading.Lock()
        self.running: dict[str, float] = {}
        self.done = self.failed = self.unstable = self.skipped = 0
        self.durations: list[float] = []
        self.parallel = 1
        self.t0 = time.perf_counter()
        self.last = 0.0

    def on_event(self, event):
        _, msg = event
        with self.lock:
            rid = msg.get("run_id")
            if msg.get("event") == "start":
                self.running[rid] = time.perf_counter()
            elif msg.get("event") in ("end", "error"):
                self.running.pop(rid, None)

    def finished(self, rid, status, wall_s, ran):
        with self.lock:
            self.running.pop(rid, None)
            if status == "completed":
                self.done += 1
                if ran and wall_s and wall_s > 0:
                    self.durations.append(wall_s)
            elif status == "unstable":
                self.unstable += 1
            elif status == "skipped":
                self.skipped += 1
            else:
                self.failed += 1

    def eta(self) -> float:
        left = self.total - self.before - self.done - self.failed - self.unstable - self.skipped
        if left <= 0:
            return 0.0
        if not self.durations:
            return float("nan")
        mean = sum(self.durations) / len(self.durations)
        now = time.perf_counter()
        running_left = sum(max(mean - (now - t), 0.0) for t in self.running.values())
        waiting = max(left - len(self.running), 0)
        return (running_left + waiting * mean) / max(self.parallel, 1)

    def line(self) -> str:
        with self.lock:
            n_run = len(self.running)
            done = self.before + self.done
            left = self.total - done - self.failed - self.unstable - self.skipped - n_run
            text = (f"sweep {self.name}: {done}/{self.total} done"
                    + (f" ({self.before} before)" if self.before else "")
                    + f", {n_run} running, {self.failed} failed"
                    + (f", {self.unstable} unstable" if self.unstable else "")
                    + (f", {self.skipped} skipped" if self.skipped else "")
                    + f", {max(left, 0)} waiting; elapsed {_fmt_s(time.perf_counter() - self.t0)}, "
                    f"ETA {_fmt_s(self.eta())}")
        return text

    def log(self, text):
        if self.quiet:
            return
        print(text, file=self.stream, flush=True)

    def tick(self, force=False):
        now = time.perf_counter()
        if force or now - self.last >= self.every:
            self.last = now
            self.log(self.line())


class SweepOutcome(dict):
    """Counts per status (``completed``, ``unstable``, ``failed``, ...), ``rows``, ``table``."""

    @property
    def ok(self) -> bool:
        return self["counts"].get("completed", 0) == len(self["rows"])


def _write_plan(sweep: Sweep) -> None:
    from capsule_fem.rundir.atomic import write_json_atomic
    sweep.out.mkdir(parents=True, exist_ok=True)
    if sweep.text:
        (sweep.out / "sweep.toml").write_text(sweep.text)
    write_json_atomic(sweep.out / "plan.json", sweep.plan_dict())


def _known_outcome(r, t_end):
    """Outcome of a run from an earlier sweep that is not to be run again, or None."""
    s = run_finished(r.run_dir, t_end)
    if s is not None:
        return {"run_id": r.run_id, "run_dir": r.run_dir, "status": "completed", "ran": False,
                "t_final": s["t_final"], "error": None}
    st = read_status(r.run_dir)
    if st.get("status") == "unstable":
        return {"run_id": r.run_id, "run_dir": r.run_dir, "status": "unstable", "ran": False,
                "error": st.get("error")}
    return None


def run_sweep(sweep: Sweep, *, workers: int | None = None, scheduler: str | None = None,
              client=None, retries: int | None = None, stream=None, quiet: bool = False,
              progress_every: float = PROGRESS_EVERY_S) -> SweepOutcome:
    """Run every run of ``sweep`` that is not finished; returns a :class:`SweepOutcome`.

    ``client``: an existing :class:`distributed.Client` to use (it is not closed);
    otherwise ``scheduler`` (an address) or a LocalCluster of ``workers`` processes.
    Raises :class:`~capsule_fem.sweep.spec.SweepError` for a plan that cannot run here
    (continuation without runner support, a scheduler that cannot be reached).
    """
    from distributed import wait

    stream = stream or sys.stdout
    retries = sweep.retries if retries is None else retries
    if sweep.has_chains and not supports_continuation():
        raise SweepError(f"{sweep.source}: [[chains]] need capsule_fem.run.runner.run(initial_state_from=...), "
                         "which this version of capsule_fem does not have yet")
    known = {rid: o for rid, r in sweep.runs.items() if (o := _known_outcome(r, r.t_end)) is not None}
    todo = [rid for rid in sweep.runs if rid not in known]
    prog = _Progress(sweep.name, len(sweep.runs), sum(o["status"] == "completed" for o in known.values()),
                     stream, quiet, progress_every)
    prog.unstable = sum(o["status"] == "unstable" for o in known.values())
    outcomes = dict(known)
    if not todo:
        _write_plan(sweep)
        prog.log(f"sweep {sweep.name}: all {len(sweep.runs)} runs already ended "
                 f"({prog.before} completed, {prog.unstable} unstable); nothing to run")
    else:
        n_workers = workers or default_workers(len(todo), sweep.threads_per_run)
        if client is not None:
            ctx = _borrowed(client)
        else:
            ctx = open_client(n_workers, scheduler, sweep.threads_per_run)
        try:
            with ctx as cl:
                _write_plan(sweep)  # once the cluster is there: bad input writes nothing
                _execute(cl, sweep, todo, outcomes, prog, retries, wait)
        except KeyboardInterrupt:
            write_results(sweep, results_rows(sweep, refresh_analysis=False))
            raise
    rows = results_rows(sweep)
    paths = write_results(sweep, rows)
    counts = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    prog.log(f"sweep {sweep.name}: " + ", ".join(f"{v} {k}" for k, v in counts.items())
             + f"; table {paths[0]}")
    return SweepOutcome(counts=counts, rows=rows, table=str(paths[0]), outcomes=outcomes)


@contextmanager
def _borrowed(client):
    yield client


def _execute(client, sweep: Sweep, todo, outcomes, prog: _Progress, retries, wait):
    token = uuid.uuid4().hex[:8]
    try:
        client.subscribe_topic(TOPIC, prog.on_event)
    except Exception:  # progress "running" counts are a convenience
        pass
    prog.parallel = max(sum(client.nthreads().values()), 1)
    prog.log(f"sweep {sweep.name}: {len(todo)} of {len(sweep.runs)} runs to do on {prog.parallel} "
             f"worker thread(s); output {sweep.out}")
    futures, rid_of = {}, {}
    for rid in sweep.runs:
        if rid not in todo:
            continue
        r = sweep.runs[rid]
        spec = r.to_dict() | {"analyze": sweep.analyze, "threads_per_run": sweep.threads_per_run}
        prev = None
        if r.predecessor:
            prev = futures.get(r.predecessor) or outcomes.get(r.predecessor)
        fut = client.submit(execute_run, spec, prev, key=f"capsule-fem-run-{rid}-{token}",
                            retries=retries, pure=False)
        futures[rid] = fut
        rid_of[fut.key] = rid
    pending = set(futures.values())
    prog.tick(force=True)
    try:
        while pending:
            try:
                done, pending = wait(pending, timeout=min(prog.every, 2.0), return_when="FIRST_COMPLETED")
            except TimeoutError:
                done = set()
            for fut in done:
                rid = rid_of[fut.key]
                outcomes[rid] = o = _collect(fut, sweep.runs[rid], futures)
                prog.finished(rid, o["status"], o.get("wall_s"), o.get("ran"))
                what = o["status"] + (f" in {o['wall_s']:.1f} s" if o.get("ran") and o.get("wall_s") else "")
                if o.get("error"):
                    what += f": {o['error']}"
                prog.log(f"  {rid} ({sweep.runs[rid].label}) {what}")
            prog.tick(force=bool(done))
    except KeyboardInterrupt:
        prog.log(f"sweep {sweep.name}: interrupted; cancelling; run the sweep again to resume")
        client.cancel(list(futures.values()))
        raise
    finally:
        try:
            client.unsubscribe_topic(TOPIC)
        except Exception:
            pass


def _collect(fut, spec, futures) -> dict:
    """The outcome of a finished future; a task that raised is recorded as failed."""
    try:
        return fut.result()
    except Exception as exc:
        err = f"{type(exc).__name__}: {exc}"
        if spec.predecessor and futures.get(spec.predecessor) is not None \
                and futures[spec.predecessor].status == "error":
            err = f"predecessor {spec.predecessor} failed ({err})"
        Path(spec.run_dir).mkdir(parents=True, exist_ok=True)
        st = read_status(spec.run_dir)
        st.update(run_id=spec.run_id, status="failed", error=err)
        write_status(spec.run_dir, st)
        return {"run_id": spec.run_id, "run_dir": spec.run_dir, "status": "failed", "ran": True,
                "error": err, "wall_s": None}
