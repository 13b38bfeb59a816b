"""dd_sph's files opened by the readers people use: MDAnalysis (H5MD, run from its own
venv: tests/readers_venv.py), OVITO (GSD) and VTK's XDMF reader (ParaView's), each
against what h5py reads from the same file."""
from pathlib import Path

import h5py
import numpy as np
import pytest

from mpirun import run_python
from readers_venv import mdanalysis_frames

JOBS = Path(__file__).resolve().parents[1] / "jobs"
# the LJ melt (in.lj) at 256 atoms: two trajectory segments (a checkpoint at step 300)
MELT = ["system.cells=[4, 4, 4]", "run.steps=600", "output.every=50", "checkpoint.every=300",
        "run.thermo_every=100", "output.gsd=true"]
# a small dam break, SI units left out for MDAnalysis (which knows no metre)
DAM = ["fluid.dx=0.0028575", "fluid.blocks[0].hi=[0.05715, 0.1143, 0.0142875]",
       "box.edges=[0.28575, 0.142875, 0.0142875]", "run.time=0.0", "run.steps=40",
       "output.every=20", "checkpoint.every=0", "output.h5md_units=false", "output.gsd=true"]


def run(folder, job, sets, nranks=2):
    args = ["-m", "dd_sph", "run", JOBS / job, "--set", f"output.dir=\"{folder}\""]
    args += [a for s in sets for a in ("--set", s)]
    r = run_python(args, nranks, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return sorted(Path(folder).glob("trajectory.*.h5"))


def h5md_frames(segments):
    """(step, time, position, velocity, edges) of every frame, as h5py reads them."""
    out = []
    for path in segments:
        with h5py.File(path, "r") as f:
            p = f["particles/all"]
            for k in range(p["position/value"].shape[0]):
                out.append((int(p["position/step"][k]), float(p["position/time"][k]),
                            p["position/value"][k], p["velocity/value"][k],
                            p["box/edges/value"][k]))
    return out


@pytest.fixture(scope="module")
def melt(tmp_path_factory):
    folder = tmp_path_factory.mktemp("melt")
    return folder, run(folder, "lj_melt.toml", MELT)


def test_mdanalysis_reads_every_frame_of_an_lj_trajectory(melt, tmp_path):
    folder, segments = melt
    assert len(segments) == 2
    expected = h5md_frames(segments)
    # (reduced LJ units: the file declares none, so MDAnalysis converts nothing)
    got = mdanalysis_frames(segments, 256, tmp_path)
    assert len(got["step"]) == len(expected) == 13
    for k, (step, time, x, v, edges) in enumerate(expected):
        assert got["step"][k] == step and got["time"][k] == pytest.approx(time)
        assert np.allclose(got["positions"][k], x, rtol=2e-7, atol=1e-6)
        assert np.allclose(got["velocities"][k], v, rtol=2e-7, atol=1e-6)
        assert np.allclose(got["dimensions"][k], [*edges, 90.0, 90.0, 90.0], rtol=2e-7)
        assert got["temperature"][k] > 0


def test_mdanalysis_reads_an_sph_trajectory_written_without_units(tmp_path):
    segments = run(tmp_path, "dam_break.toml", DAM)
    expected = h5md_frames(segments)
    with h5py.File(segments[0], "r") as f:
        n = len(f["particles/all/id"])
        assert "modules" not in f["h5md"] and "unit" not in f["particles/all/position/value"].attrs
    got = mdanalysis_frames(segments[:1], n, tmp_path)
    assert len(got["step"]) == len(expected) == 3
    for k, (step, time, x, v, edges) in enumerate(expected):
        assert got["step"][k] == step
        assert np.allclose(got["positions"][k], x, rtol=2e-7, atol=1e-9)
        assert np.allclose(got["velocities"][k], v, rtol=2e-7, atol=1e-9)
        assert np.allclose(got["dimensions"][k][:3], edges, rtol=2e-7)
    # the GSD frames carry the SPH fields under log/particles, species as types
    gsd_hoomd = pytest.importorskip("gsd.hoomd")
    with gsd_hoomd.open(tmp_path / "trajectory.0000.gsd", "r") as f, \
            h5py.File(segments[0], "r") as h:
        frames = list(f)
        assert len(frames) == 3
        p = h["particles/all"]
        for k, frame in enumerate(frames):
            assert np.array_equal(frame.log["particles/density"], p["density/value"][k])
            assert np.array_equal(frame.log["particles/pressure"], p["pressure/value"][k])
            assert np.array_equal(frame.particles.typeid, p["species"][:])
        assert frames[0].particles.types == ["0", "1"]  # fluid and wall


def test_vtk_xdmf_reader_sees_every_frame_of_every_segment(melt):
    vtk = pytest.importorskip("vtkmodules.vtkIOXdmf2")
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline
    from vtkmodules.util.numpy_support import vtk_to_numpy
    folder, segments = melt
    expected = h5md_frames(segments)
    r = vtk.vtkXdmfReader()
    r.SetFileName(str(folder / "trajectory.xmf"))
    r.UpdateInformation()
    times = r.GetOutputInformation(0).Get(vtkStreamingDemandDrivenPipeline.TIME_STEPS())
    assert np.allclose(times, [t for _, t, *_ in expected], rtol=1e-12)
    for (step, time, x, v, edges) in expected[::4] + expected[-1:]:
        r.UpdateTimeStep(time)
        grid = r.GetOutputDataObject(0)
        assert grid.GetNumberOfPoints() == 256
        assert np.array_equal(vtk_to_numpy(grid.GetPoints().GetData()), x)
        point_data = grid.GetPointData()
        assert np.array_equal(vtk_to_numpy(point_data.GetArray("velocity")), v)
        assert np.array_equal(vtk_to_numpy(point_data.GetArray("id")), np.arange(256))
        names = {point_data.GetArrayName(i) for i in range(point_data.GetNumberOfArrays())}
        assert {"image", "species", "mass", "rank"} <= names


def test_gsd_frames_are_the_h5md_frames(melt):
    gsd_hoomd = pytest.importorskip("gsd.hoomd")
    folder, segments = melt
    expected = h5md_frames(segments)
    frames = []
    for path in sorted(folder.glob("trajectory.*.gsd")):
        with gsd_hoomd.open(path, "r") as f:
            frames += list(f)
    assert len(frames) == len(expected)
    with h5py.File(segments[0], "r") as f:
        lo = f["particles/all/box/offset/value"][0]
    for frame, (step, time, x, v, edges) in zip(frames, expected):
        assert frame.configuration.step == step and frame.log["time"][0] == time
        assert np.allclose(frame.configuration.box[:3], edges) and not np.any(frame.configuration.box[3:])
        # the HOOMD box is centred on the origin; positions wrapped, images counted
        unwrapped = frame.particles.position + frame.particles.image * edges + lo + edges / 2
        d = unwrapped - x
        d -= np.round(d / edges) * edges  # (the H5MD frame is wrapped only at list builds)
        assert np.abs(d).max() < 1e-5
        assert np.all(np.abs(frame.particles.position) <= edges / 2)
        assert np.allclose(frame.particles.velocity, v, rtol=1e-6, atol=1e-6)
        assert frame.particles.types == ["0"] and not frame.particles.typeid.any()


def test_ovito_finds_the_lj_liquids_first_peak_at_1_1_sigma(melt):
    """g(r) of the melted in.lj liquid (T* = 1.44, rho* = 0.8442) has its first peak near
    1.1 sigma (e.g. Verlet 1968, Fig. 2; Allen & Tildesley 2017, Fig. 2.3), inside the
    fcc start's nearest-neighbour distance a / sqrt(2) = 1.19 sigma."""
    pytest.importorskip("ovito")
    from ovito.io import import_file
    from ovito.modifiers import CoordinationAnalysisModifier
    folder, _ = melt
    pipeline = import_file(str(folder / "trajectory.*.gsd"))
    assert pipeline.source.num_frames == 13
    pipeline.modifiers.append(CoordinationAnalysisModifier(cutoff=3.2, number_of_bins=160))
    g = []
    for k in range(7, 13):  # steps 300 .. 600, after the melt
        data = pipeline.compute(k)
        assert data.particles.count == 256
        r, gk = data.tables["coordination-rdf"].xy().T
        g.append(gk)
    g = np.mean(g, axis=0)
    peak = r[np.argmax(g)]
    assert peak == pytest.approx(1.1, abs=0.05)
    assert 2.5 < g.max() < 3.5  # (a liquid's first peak; an fcc solid's is far sharper)


def test_gsd_output_without_the_gsd_package_names_it(monkeypatch):
    import sys
    from dd_sph.errors import UserError
    from dd_sph.io.gsd_writer import require_gsd
    monkeypatch.setitem(sys.modules, "gsd", None)  # (import gsd then raises ImportError)
    monkeypatch.setitem(sys.modules, "gsd.hoomd", None)
    with pytest.raises(UserError, match="output.gsd = true needs the gsd package"):
        require_gsd()
