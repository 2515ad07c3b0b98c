"""A drift map: short probes from several initial orientations, run as a sweep on Dask.

:func:`drift_map` turns one scene into a :class:`~capsule_fem.sweep.spec.Sweep` of probe
runs (``t_end = t_probe``, no VTK, no per-run analysis), one per initial orientation
``theta0`` (the sweep pseudo-key ``capsule.theta0_deg``; ``phi0`` stays the scene's) and
one per ``from_runs`` run directory (a continuation from that run's final state, through
the sweep's own continuation mechanism: the finished run is a plan entry that is never
run again).  :func:`capsule_fem.sweep.execute.run_sweep` runs what is not finished, so a
rerun of the same map runs nothing (the probes' ids are the sweep's run identities:
same physics, same directory).  Then every probe's ``theta(t)`` is read back and
:func:`capsule_fem.drift.rate.drift_rate` gives ``(theta_bar, d theta_bar / dt +- err)``,
and :func:`capsule_fem.drift.rate.fixed_points` the fixed orbits.

The probes' directories are the sweep's run identities, i.e. hashes of the whole resolved
scene: a change of the scene model itself (a key added with a default) gives every probe a
new id, and the next call runs them all again (seen on 2026-12-16 while ``time.tolerance``
came and went in a colleague's working copy).

Output, in ``out``::

    drift.json   scene parameters, probe settings, method, samples, fixed points
    drift.png    rate against theta_bar, fixed points marked (stable filled, unstable open)
    plan.json, results.csv   the sweep's own records; runs/<id>/ one directory per probe
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

from capsule_fem.model.scene import (
    Scene,
    SceneError,
    load_scene,
    parse_scene,
    scene_to_dict,
)
from capsule_fem.rundir.atomic import write_json_atomic
from capsule_fem.rundir.diagnostics import read_diagnostics
from capsule_fem.rundir.names import CHECKPOINT, DIAGNOSTICS, SCENE, SUMMARY
from capsule_fem.sweep.spec import (
    RunSpec,
    SweepError,
    identity_hash,
    parse_sweep,
    run_identity,
)

from .rate import SIGNIFICANCE, drift_rate, fixed_points, orbit_constant_deg

__all__ = ["drift_map", "DriftError", "probe_sweep", "measure_probe", "DEFAULT_THETA0",
           "DEFAULT_T_PROBE", "DEFAULT_T_DISCARD", "QUANTITIES", "DRIFT_JSON", "DRIFT_PNG"]

from .defaults import DEFAULT_T_DISCARD, DEFAULT_T_PROBE, DEFAULT_THETA0, QUANTITIES

DRIFT_JSON, DRIFT_PNG = "drift.json", "drift.png"
FORMAT_VERSION = 1


class DriftError(ValueError):
    """Bad input to a drift map; ``key`` names the argument (the CLI maps it to its option)."""

    def __init__(self, key: str, message: str):
        super().__init__(f"{key}: {message}")
        self.key, self.detail = key, message


# --------------------------------------------------------------------------- checks
def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check(theta0_deg, t_probe, t_discard, quantity, workers):
    theta0 = list(theta0_deg)
    for v in theta0:
        if not _finite(v) or not 0.0 <= v <= 90.0:
            raise DriftError("theta0_deg", f"each initial orientation must be a number of degrees in "
                                           f"[0, 90], got {v!r}")
    if not _finite(t_probe) or t_probe <= 0 or t_probe > 1e6:
        raise DriftError("t_probe", f"must be a number in (0, 1e6], got {t_probe!r}")
    if not _finite(t_discard) or t_discard < 0:
        raise DriftError("t_discard", f"must be a number >= 0, got {t_discard!r}")
    if t_discard >= t_probe:
        raise DriftError("t_discard", f"must be below t_probe = {t_probe:g} (the drift is measured "
                                      f"after the transient), got {t_discard:g}")
    if quantity not in QUANTITIES:
        raise DriftError("quantity", f"allowed: {', '.join(QUANTITIES)}; got {quantity!r}")
    if workers is not None and (not isinstance(workers, int) or isinstance(workers, bool) or workers < 1):
        raise DriftError("workers", f"must be an integer >= 1, got {workers!r}")
    return [float(v) for v in theta0]


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _source_run(run_dir, scene: Scene):
    """(RunSpec of a finished run to continue from, its scene) or DriftError."""
    d = Path(run_dir).resolve()
    summary = _read_json(d / SUMMARY)
    if not d.is_dir() or not isinstance(summary, dict) or summary.get("t_final") is None:
        raise DriftError("from_runs", f"{run_dir}: not a finished run directory (no {SUMMARY} with t_final)")
    if not (d / CHECKPOINT).is_file():
        raise DriftError("from_runs", f"{run_dir}: no {CHECKPOINT} (the final state to start from)")
    try:
        import sys
        if sys.version_info >= (3, 11):
            import tomllib
        else:  # pragma: no cover
            import tomli as tomllib
        src = parse_scene(tomllib.loads((d / SCENE).read_text()), source=str(d / SCENE))
    except (OSError, ValueError, SceneError) as exc:
        raise DriftError("from_runs", f"{run_dir}: unreadable {SCENE} ({exc})") from None
    for key in ("shape", "mesh_level", "aspect_ratio", "mesh_mapping", "mesh_axis_through"):
        a, b = getattr(src.capsule, key), getattr(scene.capsule, key)
        if a != b:
            raise DriftError("from_runs", f"{run_dir}: capsule.{key} = {a!r}, but the drift scene has "
                                          f"{b!r}; allowed: a run of the same mesh")
    rid = identity_hash(run_identity(src))
    sd = scene_to_dict(src)
    sd["output"]["dir"] = str(d)
    t_final = float(summary["t_final"])
    return RunSpec(rid, str(d), sd, {}, f"source run {d}", t_final)


# --------------------------------------------------------------------------- the sweep
def _probe_base(scene: Scene, t_probe: float) -> dict:
    base = scene_to_dict(scene)
    base["time"]["t_end"] = float(t_probe)
    base["output"]["vtk_every"] = 0.0
    base["output"]["checkpoint_every"] = float(min(base["output"]["checkpoint_every"], t_probe))
    return base


def probe_sweep(scene: Scene, out, theta0_deg=DEFAULT_THETA0, t_probe=DEFAULT_T_PROBE, from_runs=(),
                retries: int = 1):
    """The :class:`~capsule_fem.sweep.spec.Sweep` of a drift map's probes (nothing written)."""
    out = Path(out).resolve()
    base = _probe_base(scene, t_probe)
    data = {"sweep": {"name": "drift", "out": str(out), "analyze": False, "retries": retries},
            "base": base, "runs": [{"capsule.theta0_deg": float(v)} for v in theta0_deg]}
    sources = [_source_run(r, scene) for r in from_runs]
    if not data["runs"]:   # only continuations: the sweep still needs a point; it is the scene's own
        data["runs"] = [{"capsule.theta0_deg": float(scene.capsule.orientation_deg[1])}]
    try:
        sweep = parse_sweep(data, source="drift map", base_dir=Path.cwd())
    except SweepError as exc:
        raise DriftError("scene", str(exc)) from None
    if not theta0_deg:     # drop the placeholder point again
        sweep.runs.clear()
    runs = {}
    for src in sources:
        runs[src.run_id] = src
    for rid, r in sweep.runs.items():
        runs[rid] = r
    for src in sources:
        origin = {"run": src.run_id, "t_end": src.t_end}
        rid = identity_hash(run_identity(parse_scene(base, source="drift map"), origin))
        rd = str(out / "runs" / rid)
        sd = {k: dict(v) for k, v in base.items()}
        sd["output"]["dir"] = rd
        runs[rid] = RunSpec(rid, rd, sd, {}, f"from {src.run_dir}", float(t_probe), chain="from",
                            chain_step=1, predecessor=src.run_id)
    sweep.runs = runs
    if "capsule.theta0_deg" not in sweep.axes:
        sweep.axes.append("capsule.theta0_deg")
    return sweep, {s.run_id for s in sources}


# --------------------------------------------------------------------------- one probe
def measure_probe(run_dir, t_discard=DEFAULT_T_DISCARD, aspect_ratio=None) -> dict:
    """Both estimates of one probe: ``{"theta": RateEstimate dict, "orbit_constant": ...}``."""
    d = read_diagnostics(Path(run_dir) / DIAGNOSTICS)
    t, th, ph = d["t"], d["theta_deg"], d["phi_deg"]
    out = {"theta": drift_rate(t, th, t_discard).to_dict()}
    if aspect_ratio is not None:
        out["orbit_constant"] = drift_rate(t, orbit_constant_deg(th, ph, aspect_ratio), t_discard).to_dict()
    return out


def _sample(spec: RunSpec, status: str, est: dict | None, quantity: str, wall_s) -> dict:
    theta0 = spec.scene["capsule"]["orientation_deg"][1] if not spec.predecessor else None
    s = {"run_id": spec.run_id, "label": spec.label, "theta0_deg": theta0,
         "from_run": None, "status": status, "wall_s": wall_s,
         "theta_bar_deg": None, "rate_deg_per_time": None, "rate_err": None}
    if est is not None:
        key = "theta" if quantity == "theta" else "orbit_constant"
        e = est[key]
        s.update(theta_bar_deg=e["theta_bar_deg"], rate_deg_per_time=e["rate_deg_per_time"],
                 rate_err=e["rate_err"], period=e["period"], blocks=e["blocks"],
                 t_from=e["t_from"], t_to=e["t_to"], estimates=est)
    return s


def _params(scene: Scene) -> dict:
    return {"shape": scene.capsule.shape, "aspect_ratio": scene.capsule.aspect_ratio,
            "mesh_level": scene.capsule.mesh_level, "phi0_deg": scene.capsule.orientation_deg[0],
            "law": scene.membrane.law, "skalak_C": scene.membrane.skalak_C,
            "bending_modulus": scene.membrane.bending_modulus,
            "capillary_number": scene.flow.capillary_number,
            "viscosity_ratio": scene.flow.viscosity_ratio, "flow": scene.flow.kind,
            "dt_factor": scene.time.dt_factor, "diagnostics_every": scene.output.diagnostics_every}


METHOD = ("Each probe runs to t_probe from its initial orientation; samples before t_discard "
          "(the transient) are dropped.  The rest of y(t) (theta, or atan of Jeffery's orbit "
          "constant) is cut, from the end backwards, into whole periods of its oscillation "
          "(upward mean crossings of y minus its trend, refined twice with the fitted slope; "
          "span/6 when it does not oscillate); the mean over each period is a sample of "
          "theta_bar, and the slope of "
          "the least-squares line through them is the drift rate, with its standard error "
          "(1 sigma) from the scatter about the line.  A rate is nonzero when |rate| > "
          f"{SIGNIFICANCE:g} rate_err.  Fixed orbits: zeros of the linear interpolation "
          "between neighbouring samples of opposite sign, runs of zero-rate samples between "
          "opposite signs (or at the end of the sampled range: stability from the one side "
          "measured), and the symmetric orbits theta = 0 and 90 (error 0) where no fixed point "
          "was found within 3 deg of them; stable where the rate goes from + to -.  Assumes "
          "no further zero between neighbouring samples.")


def drift_map(scene, theta0_deg=DEFAULT_THETA0, *, t_probe=DEFAULT_T_PROBE, t_discard=DEFAULT_T_DISCARD,
              out=None, from_runs=(), quantity="theta", workers=None, scheduler=None, client=None,
              overrides=None, quiet=False, stream=None, plot=True) -> dict:
    """Run (what is not yet run of) a drift map and write ``out/drift.json`` + ``drift.png``.

    ``scene``: a :class:`~capsule_fem.model.scene.Scene` or a scene file (with
    ``overrides``, ``"section.key=value"`` strings as for ``capsule-fem run --set``);
    ``theta0_deg``: initial orientations (deg, in [0, 90]); ``t_probe``: each probe's
    length; ``t_discard``: the transient dropped; ``from_runs``: finished run
    directories whose final states start further probes; ``quantity``: ``"theta"``
    (theta_bar, the paper's quantity) or ``"orbit-constant"`` (atan C); ``workers`` /
    ``scheduler`` / ``client``: where the probes run (see :func:`capsule_fem.sweep.execute.run_sweep`).
    Returns the drift.json dict.  Raises :class:`DriftError` (nothing written) on bad input.
    """
    theta0 = _check(theta0_deg, t_probe, t_discard, quantity, workers)
    from_runs = [str(r) for r in (from_runs or ())]
    if not theta0 and not from_runs:
        raise DriftError("theta0_deg", "no probes: give at least one initial orientation or a run to start from")
    if workers is not None and scheduler:
        raise DriftError("workers", "starts a local cluster; with a scheduler its workers run the probes: give one")
    if not isinstance(scene, Scene):
        path = Path(scene)
        try:
            scene = load_scene(path, overrides=overrides)
        except SceneError as exc:
            raise DriftError("scene", str(exc)) from None
        stem = path.stem
    else:
        stem = Path(scene.output.dir).name or "scene"
    out = Path(out if out is not None else Path("runs") / "drift" / stem).resolve()
    if out.exists() and not out.is_dir():
        raise DriftError("out", f"{out} exists and is not a directory")
    sweep, sources = probe_sweep(scene, out, theta0, float(t_probe), from_runs)

    from capsule_fem.sweep.execute import run_sweep
    from capsule_fem.sweep.task import read_status

    t0 = time.perf_counter()
    try:
        outcome = run_sweep(sweep, workers=workers, scheduler=scheduler, client=client,
                            stream=stream, quiet=quiet)
    except SweepError as exc:
        raise DriftError("scheduler", str(exc)) from None
    wall = time.perf_counter() - t0
    ran_any = any(o.get("ran") for o in outcome.get("outcomes", {}).values())
    prev = _read_json(out / DRIFT_JSON)
    prev_elapsed = prev.get("elapsed_s_last_run") if isinstance(prev, dict) else None
    rows = {r["run_id"]: r for r in outcome["rows"]}
    samples = []
    for rid, spec in sweep.runs.items():
        if rid in sources:
            continue
        row = rows.get(rid, {})
        status = row.get("status", "missing")
        est = None
        if status == "completed":
            try:
                est = measure_probe(spec.run_dir, t_discard, scene.capsule.aspect_ratio)
            except (ValueError, OSError, KeyError) as exc:
                status = f"unmeasurable: {exc}"
        s = _sample(spec, status, est, quantity, row.get("wall_s"))
        if spec.predecessor:
            s["from_run"] = sweep.runs[spec.predecessor].run_dir
        err = read_status(spec.run_dir).get("error")
        if err and status != "completed":
            s["error"] = err
        samples.append(s)
    starts, ends = [], []
    for rid, spec in sweep.runs.items():
        if rid in sources:
            continue
        for a in read_status(spec.run_dir).get("attempts", []):
            if a.get("started") and a.get("ended"):
                starts.append(a["started"])
                ends.append(a["ended"])
    span_s = (max(ends) - min(starts)) if starts else None
    good = [s for s in samples if s["rate_deg_per_time"] is not None
            and s["rate_deg_per_time"] == s["rate_deg_per_time"]]
    fps = fixed_points(good)
    result = {
        "format_version": FORMAT_VERSION,
        "scene": _params(scene),
        "t_probe": float(t_probe), "t_discard": float(t_discard), "quantity": quantity,
        "significance": SIGNIFICANCE,
        "method": METHOD,
        "fixed_points": fps,
        "samples": sorted(samples, key=lambda s: (s["theta_bar_deg"] is None, s["theta_bar_deg"] or 0.0)),
        "probes": {"total": len(samples), "completed": len(good),
                   "wall_s_sum": float(sum(s["wall_s"] or 0.0 for s in samples
                                           if isinstance(s.get("wall_s"), (int, float))
                                           and math.isfinite(s["wall_s"]))),
                   # first probe start to last probe end, from the probes' sweep_run.json
                   "elapsed_s": span_s},
        "wall_s_this_call": wall,
        "elapsed_s_last_run": wall if ran_any else prev_elapsed,
        "out": str(out),
    }
    write_json_atomic(out / DRIFT_JSON, result)
    if plot:
        from .plot import plot_drift
        plot_drift(result, out / DRIFT_PNG)
    return result
