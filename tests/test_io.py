"""Round trips and crash safety of capsule_fem.rundir.diagnostics (values are stored exactly: float64)."""
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

from capsule_fem.mesh.shapes import icosphere
from capsule_fem.rundir.diagnostics import DIAGNOSTICS_ATTRS, DiagnosticsFile, read_diagnostics
from capsule_fem.rundir.vtk import VTKSeries, read_series
from capsule_fem.rundir.atomic import write_json_atomic


def record(i, k=6):
    t = 0.05 * i
    return {
        "t": t, "theta_deg": 10.0 + i, "phi_deg": -i * 0.5, "taylor_deformation": 0.01 * i,
        "inclination_deg": 45.0 - i, "volume": 4.18879, "area": 12.566, "energy_shear": i ** 2,
        "energy_bending": 0.5 * i, "dt": 1e-3, "particle_stress": np.full((3, 3), float(i)),
        "markers": np.arange(k * 3, dtype=float).reshape(k, 3) + i, "step": i,
    }


def test_diagnostics_round_trip_with_units(tmp_path):
    path = tmp_path / "diagnostics.h5"
    with DiagnosticsFile(path, attrs={"scene": '{"Ca": 0.2}'}) as d:
        for i in range(7):
            d.append(record(i))
    data = read_diagnostics(path)
    assert data["t"].shape == (7,) and data["particle_stress"].shape == (7, 3, 3)
    assert data["markers"].shape == (7, 6, 3) and data["step"].dtype == np.int64
    # float64 storage: exact round trip
    np.testing.assert_array_equal(data["t"], [0.05 * i for i in range(7)])
    np.testing.assert_array_equal(data["markers"][3], record(3)["markers"])
    with h5py.File(path, "r", libver="latest", swmr=True) as f:
        assert f["theta_deg"].attrs["units"] == DIAGNOSTICS_ATTRS["theta_deg"][0]
        assert f.attrs["scene"] == '{"Ca": 0.2}'


def test_diagnostics_rejects_changed_keys(tmp_path):
    with DiagnosticsFile(tmp_path / "d.h5") as d:
        d.append(record(0))
        rec = record(1)
        del rec["dt"]
        with pytest.raises(KeyError, match="missing \\['dt'\\]"):
            d.append(rec)
        rec = record(1)
        rec["markers"] = np.zeros((5, 3))
        with pytest.raises(ValueError, match="markers"):
            d.append(rec)


def test_buffered_diagnostics_write_in_blocks_on_flush_and_close(tmp_path):
    # flush_every_s > 0 (the runner's setting): rows wait in memory until the interval has
    # passed, flush(), truncate_after() or close(); n_rows counts them all; the file then
    # holds exactly what per-row writing would (float64: bitwise).
    path = tmp_path / "d.h5"
    d = DiagnosticsFile(path, flush_every_s=3600.0)
    for i in range(5):
        d.append(record(i))
    assert d.n_rows == 5
    assert read_diagnostics(path)["t"].shape == (0,)      # nothing written yet (SWMR read)
    d.flush()
    np.testing.assert_array_equal(read_diagnostics(path)["t"], [0.05 * i for i in range(5)])
    for i in range(5, 8):
        d.append(record(i))
    with pytest.raises(ValueError, match="markers"):      # a bad row is refused at once
        d.append({**record(8), "markers": np.zeros((2, 3))})
    assert d.n_rows == 8
    d.close()
    buffered = read_diagnostics(path)
    with DiagnosticsFile(tmp_path / "ref.h5") as ref:
        for i in range(8):
            ref.append(record(i))
    direct = read_diagnostics(tmp_path / "ref.h5")
    assert set(buffered) == set(direct)
    for k in direct:
        np.testing.assert_array_equal(buffered[k], direct[k])
    # truncate_after flushes first: pending rows take part in the cut
    d = DiagnosticsFile(path, "a", flush_every_s=3600.0)
    for i in range(8, 11):
        d.append(record(i))
    assert d.truncate_after(0.05 * 9 + 1e-9) == 10
    d.close()
    np.testing.assert_array_equal(read_diagnostics(path)["t"], [0.05 * i for i in range(10)])


def test_vtk_listing_deferred_until_sync(tmp_path):
    # list_every_s > 0: frames are written at once but listed in the collection on sync()
    m = icosphere(0)
    s = VTKSeries(tmp_path, "capsule", list_every_s=3600.0)
    s.write(0.0, m.points, m.triangles)     # first frame: listed (interval counts from creation)
    for t in (1.0, 2.0):
        s.write(t, m.points, m.triangles)
    assert (tmp_path / "capsule_000002.vtp").exists()
    assert s.times == [0.0, 1.0, 2.0]
    listed = pvd_times(tmp_path / "capsule.pvd") if (tmp_path / "capsule.pvd").exists() else []
    assert listed in ([], [0.0])
    s.sync()
    assert pvd_times(tmp_path / "capsule.pvd") == [0.0, 1.0, 2.0]


def test_truncate_and_resume_leave_no_duplicate_times(tmp_path):
    path = tmp_path / "d.h5"
    with DiagnosticsFile(path) as d:
        for i in range(10):
            d.append(record(i))
    # a resumed run restarts from its checkpoint at t = 0.2 and rewrites what followed
    with DiagnosticsFile(path, mode="a") as d:
        assert d.n_rows == 10
        assert d.truncate_after(0.2 + 1e-12) == 5
        for i in range(5, 12):
            d.append(record(i))
    data = read_diagnostics(path)
    np.testing.assert_array_equal(data["t"], [0.05 * i for i in range(12)])
    assert np.all(np.diff(data["t"]) > 0)
    with h5py.File(path, "r", libver="latest", swmr=True) as f:   # attributes survive the rebuild
        assert f["markers"].attrs["units"] == "a"


WRITER = textwrap.dedent("""
    import sys, numpy as np
    from capsule_fem.rundir.diagnostics import DiagnosticsFile
    d = DiagnosticsFile(sys.argv[1])
    i = 0
    while True:
        d.append({"t": 0.01 * i, "x": np.full((4, 3), float(i))})
        if i == 200:
            print("ready", flush=True)
        i += 1
""")


def test_reader_sees_file_while_writer_runs_and_after_sigkill(tmp_path):
    path = tmp_path / "live.h5"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        seen = []
        for _ in range(3):      # concurrent reads while the writer appends
            data = read_diagnostics(path)
            seen.append(len(data["t"]))
            assert len(data["x"]) == len(data["t"])
            np.testing.assert_array_equal(data["x"][:, 0, 0], np.arange(len(data["t"])))
            time.sleep(0.05)
        assert seen[0] >= 201 and seen[-1] >= seen[0]
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    # nothing written is lost or corrupted; the file resumes (rebuilt) and continues
    data = read_diagnostics(path)
    n = len(data["t"])
    assert n >= seen[-1]
    np.testing.assert_array_equal(data["t"], 0.01 * np.arange(n))
    with DiagnosticsFile(path, mode="a") as d:
        d.truncate_after(data["t"][n // 2])
        d.append({"t": 1e6, "x": np.zeros((4, 3))})
    again = read_diagnostics(path)
    assert len(again["t"]) == n // 2 + 2 and again["t"][-1] == 1e6


# ---------------------------------------------------------------------------
# VTK series
# ---------------------------------------------------------------------------
def pvd_times(path):
    return [float(d.get("timestep")) for d in ET.parse(path).getroot().iter("DataSet")]


def test_vtk_series_round_trip(tmp_path):
    m = icosphere(1)
    s = VTKSeries(tmp_path / "vtk", "capsule")
    mk = VTKSeries(tmp_path / "vtk", "markers")
    for i, t in enumerate([0.0, 0.5, 1.0]):
        pts = m.points * (1 + 0.1 * i)
        s.write(t, pts, m.triangles, point_data={"velocity": pts * 2, "mean_curvature": pts[:, 0]},
                cell_data={"area": np.arange(len(m.triangles), dtype=float)})
        mk.write(t, pts[:6], None, point_data={"id": np.arange(6)})
    assert pvd_times(tmp_path / "vtk" / "capsule.pvd") == [0.0, 0.5, 1.0]
    frames = read_series(tmp_path / "vtk" / "capsule.pvd")
    assert [t for t, _ in frames] == [0.0, 0.5, 1.0]
    t, mesh = frames[2]
    np.testing.assert_array_equal(mesh.points, m.points * 1.2)      # binary float64: exact
    np.testing.assert_array_equal(mesh.regular_faces, m.triangles)
    np.testing.assert_array_equal(mesh.point_data["velocity"], m.points * 2.4)
    assert mesh.field_data["time"][0] == 1.0 and mesh.cell_data["area"][-1] == len(m.triangles) - 1
    t, marks = read_series(tmp_path / "vtk" / "markers.pvd")[1]
    assert marks.n_points == 6 and marks.n_verts == 6 and marks.n_faces == 0


def test_vtk_series_truncate_and_reopen_continue(tmp_path):
    m = icosphere(0)
    s = VTKSeries(tmp_path, "capsule")
    for t in (0.0, 1.0, 2.0, 3.0):
        s.write(t, m.points, m.triangles)
    # resume from a checkpoint at t = 1.5: reopen, drop later frames, go on
    s2 = VTKSeries(tmp_path, "capsule")
    assert s2.times == [0.0, 1.0, 2.0, 3.0]
    assert s2.truncate_after(1.5) == 2
    assert not (tmp_path / "capsule_000002.vtp").exists()
    for t in (2.0, 2.5):
        s2.write(t, m.points * 2, m.triangles)
    times = pvd_times(tmp_path / "capsule.pvd")
    assert times == [0.0, 1.0, 2.0, 2.5] and len(set(times)) == len(times)
    files = sorted(p.name for p in tmp_path.glob("capsule_*.vtp"))
    assert files == [f"capsule_{i:06d}.vtp" for i in range(4)]
    assert not list(tmp_path.glob(".*"))     # no temporaries left behind
    np.testing.assert_array_equal(read_series(tmp_path / "capsule.pvd")[-1][1].points, m.points * 2)


def test_write_json_atomic(tmp_path):
    p = tmp_path / "summary.json"
    write_json_atomic(p, {"a": np.float64(1.5), "b": np.arange(3), "c": float("nan"), "d": [np.int64(2)]})
    assert json.loads(p.read_text()) == {"a": 1.5, "b": [0, 1, 2], "c": None, "d": [2]}
    write_json_atomic(p, {"a": 2})
    assert json.loads(p.read_text()) == {"a": 2}
    assert [q.name for q in tmp_path.iterdir()] == ["summary.json"]
