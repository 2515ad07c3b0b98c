"""Bad input: malformed scene, mesh and sweep files through the real CLI.

Every case is run through ``capsule_fem.cli.main`` (in process; two also as a
subprocess of the console script) and must give exit code 2, exactly one line on
stderr naming the key or file and what is allowed, and leave the file system as it
was: neither a fresh ``--out`` directory nor an existing run directory is created or
touched (the tree, sizes, mtimes and contents are compared before and after).

Decisions documented here (and in the scene module's docstring):
* angles are degrees in [-360, 360]; radians cannot be told from small angles in
  degrees, so ``orientation_deg = [1.57, 0.09]`` is accepted as degrees, while 720 is
  refused and an ``orientation_rad`` key is refused with a pointer to ``orientation_deg``;
* "huge" means beyond the documented upper bounds of scene.py (aspect_ratio <= 20,
  Ca <= 1e3, ...), or output intervals giving more than 1e7 records per run;
* an empty scene file is a valid scene (every key has a default), not bad input.

Hypothesis fuzzing: random dicts / TOML values never make the scene parser raise
anything but SceneError, and accepted scenes round-trip through TOML exactly; the
membrane laws give finite energies and tensions for finite positive stretches and, by
the decision recorded here, propagate NaN (never raise) for non-finite stretches --
the runner's guards stop a run on the first non-finite value (dynamics.Guards).
"""
import hashlib
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from capsule_fem.cli.main import main
from capsule_fem.mesh.shapes import icosphere
from capsule_fem.membrane.laws import NeoHookean, Skalak, Tension
from capsule_fem.model.scene import SceneError, parse_scene, scene_from_toml, scene_to_toml

TINY = """
[capsule]
shape = "sphere"
mesh_level = 1
[membrane]
bending_modulus = 0.0
[time]
t_end = 0.05
[output]
diagnostics_every = 0.05
vtk_every = 0.0
checkpoint_every = 0.05
"""

# (id, scene text, substrings the one-line message must contain: the key/file, then the allowed values)
SCENES = [
    ("unknown-key", "[capsule]\ncolour = 'red'\n", ["capsule.colour", "allowed keys in [capsule]"]),
    ("unknown-section", "[solver]\ntol = 1e-6\n", ["[solver]", "allowed sections"]),
    ("section-not-table", "capsule = 3\n", ["[capsule]", "table"]),
    ("ca-string", "[flow]\ncapillary_number = '0.2'\n", ["flow.capillary_number", "(0, 1e3]"]),
    ("ca-zero", "[flow]\ncapillary_number = 0.0\n", ["flow.capillary_number", "> 0"]),
    ("ca-negative", "[flow]\ncapillary_number = -1\n", ["flow.capillary_number", "> 0"]),
    ("ca-nan", "[flow]\ncapillary_number = nan\n", ["flow.capillary_number", "finite"]),
    ("ca-inf", "[flow]\ncapillary_number = inf\n", ["flow.capillary_number", "finite"]),
    ("ca-huge", "[flow]\ncapillary_number = 1e300\n", ["flow.capillary_number", "(0, 1e3]"]),
    ("ca-bool", "[flow]\ncapillary_number = true\n", ["flow.capillary_number", "number"]),
    ("lambda-zero", "[flow]\nviscosity_ratio = 0\n", ["flow.viscosity_ratio", "> 0"]),
    ("lambda-minus-inf", "[flow]\nviscosity_ratio = -inf\n", ["flow.viscosity_ratio", "finite"]),
    ("lambda-huge", "[flow]\nviscosity_ratio = 1e12\n", ["flow.viscosity_ratio", "1e4"]),
    ("flow-kind", "[flow]\nkind = 'poiseuille'\n", ["flow.kind", "simple-shear"]),
    ("ar-below-1", "[capsule]\naspect_ratio = 0.5\n", ["capsule.aspect_ratio", ">= 1"]),
    ("ar-nan", "[capsule]\naspect_ratio = nan\n", ["capsule.aspect_ratio", "finite"]),
    ("ar-huge", "[capsule]\naspect_ratio = 1e6\n", ["capsule.aspect_ratio", "<= 20"]),
    ("ar-array", "[capsule]\naspect_ratio = [2.0]\n", ["capsule.aspect_ratio", "[1, 20]"]),
    ("level-9", "[capsule]\nmesh_level = 9\n", ["capsule.mesh_level", "0..5"]),
    ("level-negative", "[capsule]\nmesh_level = -1\n", ["capsule.mesh_level", "0..5"]),
    ("level-float", "[capsule]\nmesh_level = 2.0\n", ["capsule.mesh_level", "integer"]),
    ("level-string", "[capsule]\nmesh_level = '2'\n", ["capsule.mesh_level", "0..5"]),
    ("level-bigint", "[capsule]\nmesh_level = " + "9" * 400 + "\n", ["capsule.mesh_level", "0..5"]),
    ("orient-one", "[capsule]\norientation_deg = [90.0]\n", ["capsule.orientation_deg", "[phi0, theta0]"]),
    ("orient-three", "[capsule]\norientation_deg = [90, 5, 1]\n", ["capsule.orientation_deg", "[phi0, theta0]"]),
    ("orient-string", "[capsule]\norientation_deg = '90, 5'\n", ["capsule.orientation_deg", "[phi0, theta0]"]),
    ("orient-nan", "[capsule]\norientation_deg = [90, nan]\n", ["capsule.orientation_deg", "finite"]),
    ("orient-720", "[capsule]\norientation_deg = [720.0, 5.0]\n", ["capsule.orientation_deg", "[-360, 360]"]),
    ("orient-radians-key", "[capsule]\norientation_rad = [1.57, 0.09]\n",
     ["capsule.orientation_rad", "use capsule.orientation_deg"]),
    ("shape-unknown", "[capsule]\nshape = 'cube'\n", ["capsule.shape", '"sphere", "prolate", "oblate"']),
    ("shape-number", "[capsule]\nshape = 3\n", ["capsule.shape", "path to a mesh file"]),
    ("law-unknown", "[membrane]\nlaw = 'hooke'\n", ["membrane.law", "skalak"]),
    ("C-zero", "[membrane]\nskalak_C = 0\n", ["membrane.skalak_C", "> 0"]),
    ("C-huge", "[membrane]\nskalak_C = 1e9\n", ["membrane.skalak_C", "(0, 1e4]"]),
    ("kb-negative", "[membrane]\nbending_modulus = -0.1\n", ["membrane.bending_modulus", ">= 0"]),
    ("kb-inf", "[membrane]\nbending_modulus = inf\n", ["membrane.bending_modulus", "finite"]),
    ("kb-huge", "[membrane]\nbending_modulus = 1e9\n", ["membrane.bending_modulus", "[0, 1e3]"]),
    ("c0-word", "[membrane]\nspontaneous_curvature = 'flat'\n", ["membrane.spontaneous_curvature", '"rest"']),
    ("c0-nan", "[membrane]\nspontaneous_curvature = nan\n", ["membrane.spontaneous_curvature", "finite"]),
    ("c0-huge", "[membrane]\nspontaneous_curvature = -1e8\n", ["membrane.spontaneous_curvature", "[-1e3, 1e3]"]),
    ("bending-force-word", "[membrane]\nbending_force = 'exact'\n", ["membrane.bending_force", "'balanced'"]),
    ("t-end-zero", "[time]\nt_end = 0\n", ["time.t_end", "> 0"]),
    ("t-end-inf", "[time]\nt_end = inf\n", ["time.t_end", "finite"]),
    ("t-end-huge", "[time]\nt_end = 1e300\n", ["time.t_end", "(0, 1e6]"]),
    ("t-end-bigint", "[time]\nt_end = " + "1" * 400 + "\n", ["time.t_end", "(0, 1e6]"]),
    ("dt-factor-zero", "[time]\ndt_factor = 0.0\n", ["time.dt_factor", "> 0"]),
    ("dt-factor-word", "[time]\ndt_factor = 'fast'\n", ["time.dt_factor", "(0, 1e3]"]),
    # a step that underflows to 0 (subnormal factors) would never end the run
    ("dt-factor-subnormal", "[time]\ndt_factor = 5e-324\n", ["time.dt_factor", "underflows", ">= 1e-200"]),
    ("ca-subnormal", "[flow]\ncapillary_number = 5e-324\n", ["time.dt_factor", "flow.capillary_number"]),
    ("bending-dt-subnormal", "[time]\nbending_dt_factor = 1e-320\n", ["time.bending_dt_factor", "underflows"]),
    ("scheme", "[time]\nscheme = 'rk4'\n", ["time.scheme", "'ab2', 'ab3', 'abm4', 'ros2', 'ros34pw2' or 'rk2'"]),
    ("volcorr-string", "[time]\nvolume_correction = 'yes'\n", ["time.volume_correction", "true | false"]),
    ("volcorr-int", "[time]\nvolume_correction = 1\n", ["time.volume_correction", "true | false"]),
    ("max-dt-negative", "[time]\nmax_dt = -1.0\n", ["time.max_dt", ">= 0"]),
    ("diag-zero", "[output]\ndiagnostics_every = 0\n", ["output.diagnostics_every", "> 0"]),
    ("diag-tiny", "[output]\ndiagnostics_every = 1e-300\n", ["output.diagnostics_every", "at most 1e7"]),
    ("vtk-negative", "[output]\nvtk_every = -1.0\n", ["output.vtk_every", ">= 0"]),
    ("vtk-too-many", "[time]\nt_end = 1000.0\n[output]\nvtk_every = 1e-4\n", ["output.vtk_every", "at most 1e5"]),
    ("ckpt-nan", "[output]\ncheckpoint_every = nan\n", ["output.checkpoint_every", "finite"]),
    ("dir-empty", "[output]\ndir = ' '\n", ["output.dir", "non-empty"]),
    ("dir-number", "[output]\ndir = 5\n", ["output.dir", "directory path"]),
    ("toml-syntax", "[capsule\nshape = 1\n", ["not valid TOML"]),
    ("toml-duplicate-key", "[flow]\ncapillary_number = 0.1\ncapillary_number = 0.2\n", ["not valid TOML"]),
]


def _mesh_cases():
    """(id, writer(dir) -> relative path, substrings) for the capsule.shape mesh files."""
    ico = icosphere(1)
    p, t = ico.points, ico.triangles

    def mesh(name, pts, tris, cells="triangle"):
        def w(d):
            import meshio
            meshio.write(d / name, meshio.Mesh(np.asarray(pts), [(cells, np.asarray(tris))]))
            return name
        return w

    def raw(name, data):
        def w(d):
            (d / name).write_bytes(data)
            return name
        return w

    # an edge shared by three triangles: a fin on edge (t[0,0], t[0,1]) to a new vertex
    fin_pts = np.vstack([p, 1.5 * p[t[0, 0]] + 0.2])
    fin = np.vstack([t, [[t[0, 1], t[0, 0], len(p)], [t[0, 0], t[0, 1], len(p)]]])
    flipped = t.copy()
    flipped[0] = flipped[0, ::-1]
    dup = p.copy()
    a, b = t[0, 0], t[0, 1]
    dup[b] = dup[a]                                      # triangles on edge (a, b) have zero area
    nanp = p.copy()
    nanp[3, 1] = np.nan
    two = np.vstack([p, p + 5.0]), np.vstack([t, t + len(p)])
    rep = t.copy()
    rep[0, 2] = rep[0, 0]
    rng = np.random.default_rng(9)
    return [
        ("mesh-missing", lambda d: "nowhere.vtu", ["capsule.shape", "no file"]),
        ("mesh-directory", lambda d: (d / "adir").mkdir() or "adir", ["capsule.shape", "no file"]),
        ("mesh-empty-vtu", raw("empty.vtu", b""), ["empty.vtu", "cannot be read"]),
        ("mesh-empty-stl", raw("empty.stl", b""), ["empty.stl", "capsule.shape"]),
        ("mesh-garbage-vtu", raw("garbage.vtu", rng.bytes(4096)), ["garbage.vtu", "cannot be read"]),
        ("mesh-garbage-obj", raw("garbage.obj", rng.bytes(4096)), ["garbage.obj", "capsule.shape"]),
        ("mesh-unknown-format", raw("mesh.txt", b"1 2 3\n4 5 6\n"), ["mesh.txt", "cannot be read"]),
        ("mesh-open", mesh("open.vtu", p, t[1:]), ["open.vtu", "not closed"]),
        ("mesh-nonmanifold-edge", mesh("fin.vtu", fin_pts, fin), ["fin.vtu", "non-manifold edge"]),
        ("mesh-inverted", mesh("inverted.vtu", p, t[:, ::-1]), ["inverted.vtu", "oriented inward"]),
        ("mesh-inconsistent", mesh("flip.vtu", p, flipped), ["flip.vtu", "orientation"]),
        ("mesh-degenerate", mesh("degenerate.vtu", dup, t), ["degenerate.vtu", "degenerate"]),
        ("mesh-nan", mesh("nan.vtu", nanp, t), ["nan.vtu", "non-finite"]),
        ("mesh-two-pieces", mesh("two.vtu", *two), ["two.vtu", "disconnected"]),
        ("mesh-repeated-vertex", mesh("rep.vtu", p, rep), ["rep.vtu", "repeats a vertex"]),
        ("mesh-no-triangles", mesh("lines.vtu", p, ico_edges(t), cells="line"), ["lines.vtu", "no triangle"]),
        # meshio pads 2-D points with z = 0 (and warns): a flat, self-overlapping "surface"
        ("mesh-2d-points", mesh("flat.vtu", p[:, :2], t), ["flat.vtu", "capsule.shape"]),
    ]


def ico_edges(t):
    from capsule_fem.mesh.topology import edges
    return edges(t)


MESHES = _mesh_cases()

# sweep files: (id, text, substrings); OUT is replaced by the sweep's output directory
SWEEP_BASE = "[base.capsule]\nshape = 'sphere'\nmesh_level = 1\n[base.time]\nt_end = 0.1\n"
SWEEPS = [
    ("sweep-unknown-key", "[sweep]\nretrys = 1\n[axes]\nflow.capillary_number = [0.2]\n",
     ["sweep.retrys", "allowed keys"]),
    ("sweep-unknown-table", "[grid]\nflow.capillary_number = [0.2]\n", ["grid", "allowed keys"]),
    ("sweep-retries-string", "[sweep]\nretries = 'two'\n[axes]\nflow.capillary_number = [0.2]\n",
     ["sweep.retries", "integer >= 0"]),
    ("sweep-threads-zero", "[sweep]\nthreads_per_run = 0\n[axes]\nflow.capillary_number = [0.2]\n",
     ["sweep.threads_per_run", ">= 1"]),
    ("sweep-axis-not-list", "[axes]\nflow.capillary_number = 0.2\n", ["flow.capillary_number", "non-empty list"]),
    ("sweep-axis-empty", "[axes]\nflow.capillary_number = []\n", ["flow.capillary_number", "non-empty list"]),
    ("sweep-axis-unknown", "[axes]\nflow.capilary_number = [0.2]\n", ["flow.capilary_number", "allowed keys"]),
    ("sweep-axis-negative", "[axes]\nflow.capillary_number = [0.2, -1.0]\n", ["flow.capillary_number", "> 0"]),
    ("sweep-axis-nan", "[axes]\nflow.viscosity_ratio = [nan]\n", ["flow.viscosity_ratio", "finite"]),
    ("sweep-axis-degrees", "[axes]\ncapsule.theta0_deg = [1000.0]\n", ["capsule.orientation_deg", "[-360, 360]"]),
    ("sweep-axis-dir", "[axes]\noutput.dir = ['a']\n", ["output.dir", "cannot be varied"]),
    ("sweep-runs-type", "[[runs]]\nflow.capillary_number = 'fast'\n", ["flow.capillary_number", "number"]),
    # TOML dates, times and datetimes have no JSON form: the run's label must still be written
    # so that the scene's own validation names the key
    ("sweep-axis-date", "[axes]\nflow.capillary_number = [2000-01-01, 0.65]\n",
     ["flow.capillary_number=2000-01-01", "flow.capillary_number: Input should be a valid number", "(0, 1e3]"]),
    ("sweep-axis-datetime-in-list", "[axes]\ncapsule.orientation_deg = [[1979-05-27T07:32:00Z, 5.0]]\n",
     ["capsule.orientation_deg", "[-360, 360]"]),
    ("sweep-runs-time", "[[runs]]\ntime.scheme = 07:32:00\n", ["time.scheme=07:32:00", '"abm4"']),
    ("sweep-chain-across-date", "[[chains]]\naxis = 'flow.capillary_number'\nvalues = [0.2, 0.3]\n"
                                "across = { 'capsule.theta0_deg' = [2000-01-01] }\n",
     ["capsule.theta0_deg=2000-01-01", "capsule.orientation_deg", "[-360, 360]"]),
    ("sweep-chain-values-date", "[[chains]]\naxis = 'flow.capillary_number'\nvalues = [2000-01-01, 0.3]\n",
     ["chains[0].direction", "numeric values", '"as-listed"']),
    ("sweep-base-date", "[base.capsule]\nshape = 2000-01-01\n[axes]\nflow.capillary_number = [0.2]\n",
     ["capsule.shape", '"sphere"']),
    ("sweep-chain-direction", "[[chains]]\naxis = 'flow.capillary_number'\nvalues = [0.2, 0.3]\n"
                              "direction = 'sideways'\n", ["chains[0].direction", '"up"']),
    ("sweep-chain-no-axis", "[[chains]]\nvalues = [0.2]\n", ["chains[0].axis", "section.key"]),
    ("sweep-base-missing", "[sweep]\nbase = 'nowhere.toml'\n[axes]\nflow.capillary_number = [0.2]\n",
     ["sweep.base", "not found"]),
    ("sweep-base-garbage", "[sweep]\nbase = 'garbage.toml'\n[axes]\nflow.capillary_number = [0.2]\n",
     ["sweep.base", "not valid TOML"]),
    ("sweep-base-bad-value", "[base.flow]\nviscosity_ratio = inf\n[axes]\ncapsule.theta0_deg = [5.0]\n",
     ["flow.viscosity_ratio", "finite"]),
    ("sweep-nothing", "", ["nothing to sweep", "allowed"]),
    ("sweep-syntax", "[axes\n", ["not valid TOML"]),
]


def _tree(root: Path) -> dict:
    """Every path under root with (size, mtime_ns, sha256) -- to compare before/after."""
    out = {}
    if not root.exists():
        return out
    for p in sorted(root.rglob("*")):
        st_ = p.stat()
        digest = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
        out[str(p.relative_to(root))] = (st_.st_size, st_.st_mtime_ns, digest)
    return out


@pytest.fixture(scope="module")
def existing_run(tmp_path_factory):
    """A finished tiny run, the --out that bad input must not touch."""
    d = tmp_path_factory.mktemp("existing")
    scene = d / "tiny.toml"
    scene.write_text(TINY)
    out = d / "run"
    assert main(["run", str(scene), "--out", str(out), "--quiet"]) == 0
    return out


def _check_refused(argv_for, capsys, existing_run, tmp_path, expect):
    """Run argv_for(out) for a fresh and an existing --out: exit 2, one line, nothing touched."""
    fresh = tmp_path / "fresh_out"
    before_existing, before_tmp = _tree(existing_run), _tree(tmp_path)
    for out, extra in ((fresh, []), (existing_run, ["--resume"]), (existing_run, ["--force"])):
        rc = main(argv_for(out) + extra)
        err = capsys.readouterr().err
        assert rc == 2, (extra, err)
        # one line: the CLI contract (cli.py docstring)
        assert err.count("\n") == 1 and err.endswith("\n"), err
        for s in expect:
            assert s in err, (s, err)
    assert not fresh.exists()
    assert _tree(existing_run) == before_existing
    assert _tree(tmp_path) == before_tmp


@pytest.mark.parametrize("text, expect", [c[1:] for c in SCENES], ids=[c[0] for c in SCENES])
def test_bad_scene_file(tmp_path, capsys, existing_run, text, expect):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    _check_refused(lambda out: ["run", str(p), "--out", str(out), "--quiet"], capsys, existing_run,
                   tmp_path, expect)


@pytest.mark.parametrize("writer, expect", [c[1:] for c in MESHES], ids=[c[0] for c in MESHES])
def test_bad_mesh_file(tmp_path, capsys, existing_run, writer, expect):
    name = writer(tmp_path)
    capsys.readouterr()  # drop meshio's own warnings while writing the case
    p = tmp_path / "scene.toml"
    p.write_text(TINY.replace('shape = "sphere"', f'shape = "{name}"'))
    _check_refused(lambda out: ["run", str(p), "--out", str(out), "--quiet"], capsys, existing_run,
                   tmp_path, expect)


def _garbage(path):
    path.write_bytes(np.random.default_rng(1).bytes(2048))
    return str(path)


OTHER = [
    ("scene-missing", lambda d: str(d / "nope.toml"), [], ["nope.toml", "not found"]),
    ("scene-directory", lambda d: str(d), [], [" not found"]),
    ("scene-binary", lambda d: _garbage(d / "b.toml"), [], ["b.toml", "not valid TOML"]),
    ("set-not-a-number", None, ["--set", "flow.capillary_number=abc"], ["flow.capillary_number", "number"]),
    ("set-unknown-key", None, ["--set", "capsule.colour=red"], ["capsule.colour", "allowed keys"]),
    ("set-no-dot", None, ["--set", "t_end=3"], ["t_end=3", "section.key=value"]),
    ("set-unknown-section", None, ["--set", "timing.t_end=3"], ["timing", "allowed sections"]),
    ("set-nan", None, ["--set", "time.t_end=nan"], ["time.t_end", "finite"]),
]


@pytest.mark.parametrize("make, extra, expect", [c[1:] for c in OTHER], ids=[c[0] for c in OTHER])
def test_bad_scene_argument_or_override(tmp_path, capsys, existing_run, make, extra, expect):
    if make is None:
        (tmp_path / "ok.toml").write_text(TINY)
        path = str(tmp_path / "ok.toml")
    else:
        path = make(tmp_path)
    _check_refused(lambda out: ["run", path, "--out", str(out), "--quiet"] + extra, capsys, existing_run,
                   tmp_path, expect)


@pytest.mark.parametrize("text, expect", [c[1:] for c in SWEEPS], ids=[c[0] for c in SWEEPS])
def test_bad_sweep_file(tmp_path, capsys, text, expect):
    out = tmp_path / "sweep_out"
    (tmp_path / "garbage.toml").write_bytes(b"\x00\xff\xfe garbage [[[")
    p = tmp_path / "bad_sweep.toml"
    body = text if "[base." in text or "base =" in text else text + SWEEP_BASE
    if body.startswith("[sweep]"):
        body = body.replace("[sweep]\n", f'[sweep]\nout = "{out}"\n', 1)
    else:
        body = f'[sweep]\nout = "{out}"\n' + body
    p.write_text(body)
    before = _tree(tmp_path)
    assert main(["sweep", str(p), "--workers", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    for s in expect:
        assert s in err, (s, err)
    assert not out.exists()
    assert _tree(tmp_path) == before


def test_case_count():
    # the suite promises at least 40 malformed scene, mesh and sweep files (docs/guide/scenes.md,
    # "Bad input"): a case list cut short by an edit fails here
    assert len(SCENES) + len(MESHES) + len(OTHER) + len(SWEEPS) >= 40


def _console():
    exe = Path(sys.executable).with_name("capsule-fem")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "capsule_fem"]


@pytest.mark.parametrize("case", ["ca-nan", "mesh-open"])
def test_bad_input_through_the_console_script(tmp_path, existing_run, case):
    if case == "mesh-open":
        writer = dict((c[0], c[1]) for c in MESHES)[case]
        name = writer(tmp_path)
        text, expect = TINY.replace('shape = "sphere"', f'shape = "{name}"'), [name, "not closed"]
    else:
        _, text, expect = next(c for c in SCENES if c[0] == case)
    p = tmp_path / "bad.toml"
    p.write_text(text)
    before = _tree(existing_run)
    for out in (tmp_path / "fresh", existing_run):
        r = subprocess.run(_console() + ["run", str(p), "--out", str(out)], capture_output=True,
                           text=True, timeout=120)
        assert r.returncode == 2, r.stderr
        assert r.stderr.count("\n") == 1 and all(s in r.stderr for s in expect), r.stderr
        assert r.stdout == ""
    assert not (tmp_path / "fresh").exists() and _tree(existing_run) == before


# ------------------------------------------------------------------ hypothesis: scene parser
KEYS = {"capsule": ["shape", "aspect_ratio", "mesh_level", "mesh_mapping", "mesh_axis_through", "orientation_deg",
                    "mesh_regularization", "x"],
        "membrane": ["law", "skalak_C", "bending_modulus", "spontaneous_curvature", "bending_force",
                     "spontaneous_curvature_laplacian", "y"],
        "flow": ["kind", "capillary_number", "viscosity_ratio", "single_layer_rule", "formulation"],
        "time": ["t_end", "dt_factor", "scheme", "bending_dt_factor", "max_dt", "volume_correction",
                 "max_volume_change", "max_area_change", "max_energy", "tolerance"],
        "output": ["dir", "diagnostics_every", "vtk_every", "checkpoint_every", "average_window", "log_every_s"],
        "extra": ["z"]}
scalars = (st.none() | st.booleans() | st.integers(-10**30, 10**30) | st.floats(allow_nan=True)
           | st.text(max_size=12) | st.sampled_from(["sphere", "prolate", "oblate", "skalak", "tension",
                                                      "neo-hookean", "rest", "ab2", "ab3", "abm4", "rk2", "simple-shear",
                                                      "planar-extension", "rest-analytic", "dropped",
                                                      "projected", "vertex", "strain-subtraction",
                                                      "single-layer-density"]))
values = st.recursive(scalars, lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=4), c,
                                                                                  max_size=2), max_leaves=6)
sections = st.fixed_dictionaries({}, optional={
    sec: st.dictionaries(st.sampled_from(keys), values, max_size=4) | values for sec, keys in KEYS.items()})


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=sections | values)
def test_parser_raises_only_scene_error_and_round_trips(data):
    try:
        scene = parse_scene(data)
    except SceneError as exc:
        assert "\n" not in str(exc)
        return
    # accepted: TOML round trip is exact (floats written with repr; tomli_w/tomllib)
    assert scene_from_toml(scene_to_toml(scene)) == scene


def _toml_value(v):
    import tomli_w
    return tomli_w.dumps({"v": v})[4:].strip()


toml_scalars = (st.booleans() | st.integers(-10**20, 10**20) | st.floats() | st.text(max_size=10)
                | st.lists(st.floats() | st.integers(-5, 5), max_size=3))


@settings(max_examples=300, deadline=None)
@given(sec=st.sampled_from(sorted(KEYS)), key=st.data(), value=toml_scalars)
def test_random_toml_values(sec, key, value):
    k = key.draw(st.sampled_from(KEYS[sec]))
    text = f"[{sec}]\n{k} = {_toml_value(value)}\n"
    try:
        scene = scene_from_toml(text)
    except SceneError as exc:
        assert "\n" not in str(exc) and (f"{sec}.{k}" in str(exc) or f"[{sec}]" in str(exc)), str(exc)
        return
    assert scene_from_toml(scene_to_toml(scene)) == scene


# ------------------------------------------------------------------ hypothesis: membrane laws
LAWS = [Skalak(10.0), Skalak(1e-3), NeoHookean(), Tension(1.0)]
positive = st.floats(1e-3, 1e3, allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=None)
@given(l1=positive, l2=positive)
def test_laws_finite_for_finite_positive_stretches(l1, l2):
    # stretches in [1e-3, 1e3]: W ~ C l^8 / 4 <= 2.5e24 and T ~ C l^7 -- far from overflow
    for law in LAWS:
        w = law.energy_density(l1, l2)
        t1, t2 = law.tensions(l1, l2)
        assert np.isfinite(w) and np.isfinite(t1) and np.isfinite(t2), (law, l1, l2)
        if law.elastic:
            assert w >= -1e-12 * (1 + abs(w))  # energies of these laws are >= 0 (minimum at rest)


@settings(max_examples=100, deadline=None)
@given(good=positive, bad=st.sampled_from([math.nan, math.inf, -math.inf]), which=st.integers(0, 1))
def test_laws_propagate_nan_for_non_finite_stretches(good, bad, which):
    # decision: the laws never raise on non-finite input; they give NaN (or inf for an
    # infinite stretch) so the runner's finite-value guard reports the cause and time
    l1, l2 = (bad, good) if which == 0 else (good, bad)
    with np.errstate(all="ignore"):
        for law in LAWS:
            w = law.energy_density(l1, l2)
            t1, t2 = law.tensions(l1, l2)
            assert not (np.isfinite(w) and np.isfinite(t1) and np.isfinite(t2)), (law, l1, l2)
