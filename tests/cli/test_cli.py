"""End-to-end: the real `pdem` command in a subprocess, with a timeout."""

import json
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from pdem.api import read_results

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
JOB = os.path.join(ROOT, "jobs", "paper-compression-lubricated.toml")
# the command is under test, not the law: the paper job under `brittle`, whose post-peak collapse is
# short (under the job's own `yield` a residual plateau takes about six times the steps)
SMALL = ["--set", "specimen.n_blocks=150", "--set", "specimen.width=0.075", "--set", "specimen.height=0.15",
         "--set", "material.interface_law='brittle'"]


def pdem(*args, timeout=300, cwd=None):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "pdem.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=cwd or ROOT)


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("run") / "out")
    r = pdem("run", JOB, "--out", out, "--quiet", *SMALL)
    assert r.returncode == 0, r.stderr
    return out, r


def test_run_writes_results_and_summary(small_run):
    out, r = small_run
    assert "peak" in r.stdout
    s = json.load(open(os.path.join(out, "summary.json")))
    for key in ("n_blocks", "n_interfaces", "n_ranks", "steps", "simulated_time_s", "wall_s", "block_steps_per_s",
                "peak_stress_Pa", "strain_at_peak", "final_stress_Pa", "failed_springs", "cracked_interfaces",
                "energy_balance_error", "state_sha256"):
        assert key in s, key
    assert s["n_blocks"] == 150 and s["n_ranks"] == 1
    assert s["peak_stress_Pa"] > 1e6 and s["cracked_interfaces"] > 0
    assert s["final_stress_Pa"] < 0.5 * s["peak_stress_Pa"]  # softened after the peak
    assert abs(s["energy_balance_error"]) < 0.02
    assert len(s["state_sha256"]) == 64
    with h5py.File(os.path.join(out, "results.h5")) as h5:
        hist = h5["history"]
        for name in ("time", "platen_displacement", "strain", "stress", "force_top", "force_bottom",
                     "kinetic_energy", "elastic_energy", "dissipated_energy", "platen_work", "failed_springs",
                     "cracked_interfaces"):
            assert hist[name].shape == hist["time"].shape and hist[name].shape[0] > 10
        assert np.all(np.diff(hist["time"][()]) > 0)
        assert np.isclose(hist["stress"][()].max(), s["peak_stress_Pa"])
        ev = h5["events"]
        n_spring = int(np.sum(ev["kind"][()] == 0))
        n_crack = int(np.sum(ev["kind"][()] == 1))
        assert n_spring == s["failed_springs"] and n_crack == s["cracked_interfaces"]
        assert set(np.unique(ev["mode"][()])) <= {0, 1}
        frames = sorted(h5["frames"])
        assert len(frames) >= 2
        last = h5["frames"][frames[-1]]
        assert np.array_equal(last["block_id"][()], np.arange(150))
        assert last["position"].shape == (150, 2)
        assert last.attrs["step"] == s["steps"]
        assert "[specimen]" in h5.attrs["config"]
    res = read_results(out)  # the Python API reads the same frame back
    fr = res.frame(-1)
    assert np.array_equal(fr["block_id"], np.arange(150)) and fr["position"].shape == (150, 2)


def test_info(small_run):
    out, _ = small_run
    r = pdem("info", out)
    assert r.returncode == 0 and "peak_stress_Pa" in r.stdout and "state_sha256" in r.stdout


def test_same_job_same_result(small_run, tmp_path):
    out, _ = small_run
    r = pdem("run", JOB, "--out", str(tmp_path / "again"), "--quiet", *SMALL)
    assert r.returncode == 0, r.stderr
    a = json.load(open(os.path.join(out, "summary.json")))
    b = json.load(open(tmp_path / "again" / "summary.json"))
    assert a["state_sha256"] == b["state_sha256"] and a["steps"] == b["steps"]


def test_refuses_to_overwrite(small_run):
    out, _ = small_run
    r = pdem("run", JOB, "--out", out, "--quiet", *SMALL)
    assert r.returncode == 2
    assert "--overwrite" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("text, expect", [
    ("[material]\nyoung_modulus = -1.0\n", "[material] young_modulus = -1.0: must be > 0"),
    ("[specimen]\nn_blok = 10\n", "[specimen] n_blok: unknown key"),
    ("[loading]\ntest = 'shear'\n", "[loading] test = 'shear': expected one of"),
    ("[loading]\ntest = 'tension'\nplatens = 'lubricated'\n", "a tension test needs bonded platens"),
    ("[solver]\ngravity = [1.0]\n", "[solver] gravity = [1.0]: expected a list of two numbers"),
    ("[nonsense]\nx = 1\n", "[nonsense]: unknown section"),
    ("[specimen\n", "not valid TOML"),
    ("[solver]\ntime_step = 1.0\n", "[solver] time_step = 1: above the stable limit"),
])
def test_bad_job_is_one_line_and_exit_2(tmp_path, text, expect):
    job = tmp_path / "bad.toml"
    job.write_text(text)
    for cmd in (["validate", str(job)], ["run", str(job), "--out", str(tmp_path / "o"), "--quiet"]):
        r = pdem(*cmd)
        assert r.returncode == 2, (cmd, r.stderr)
        assert "Traceback" not in r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and expect in lines[0] and str(job) in lines[0], lines
    assert not (tmp_path / "o" / "results.h5").exists()


def test_every_error_at_once(tmp_path):
    job = tmp_path / "bad.toml"
    job.write_text("[material]\ndensity = 0\npoisson_ratio = 0.7\n[output]\nframes = 3\n")
    r = pdem("validate", str(job))
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 3


def test_missing_job_file(tmp_path):
    r = pdem("run", str(tmp_path / "nope.toml"), "--quiet")
    assert r.returncode == 2 and "no such job file" in r.stderr and "Traceback" not in r.stderr


def test_validate_ok():
    r = pdem("validate", JOB)
    assert r.returncode == 0 and "626 blocks" in r.stdout


def test_blow_up_is_reported_and_results_kept(tmp_path):
    out = tmp_path / "blow"
    r = pdem("run", JOB, "--out", str(out), "--quiet", *SMALL, "--set", "solver.max_overlap=1e-6")
    assert r.returncode == 3, r.stderr
    assert "overlap" in r.stderr and "Traceback" not in r.stderr
    s = json.load(open(out / "summary.json"))
    assert s["stop_reason"] == "error" and "overlap" in s["error"]
    with h5py.File(out / "results.h5") as h5:
        assert h5["history"]["time"].shape[0] >= 1 and len(h5["frames"]) >= 1
    assert s["error_checkpoint"] == "checkpoint-error.h5"  # the failed state, for inspection
    with h5py.File(out / "checkpoint-error.h5") as h5:
        assert int(h5.attrs["step_count"]) >= 1


def test_tension_weaker_than_compression(small_run, tmp_path):
    out, _ = small_run
    comp = json.load(open(os.path.join(out, "summary.json")))
    r = pdem("run", JOB, "--out", str(tmp_path / "t"), "--quiet", *SMALL, "--set", "loading.test='tension'",
             "--set", "loading.platens='glued'")
    assert r.returncode == 0, r.stderr
    ten = json.load(open(tmp_path / "t" / "summary.json"))
    assert 0 < ten["peak_stress_Pa"] < 0.5 * comp["peak_stress_Pa"]
    assert ten["cracked_interfaces"] > 0


def _mpirun(n: int) -> list:
    """``mpirun -n N`` for a test. With --oversubscribe when the ranks outnumber the cores
    (Open MPI then yields the core in every wait, which slows ranks that have a core each).
    Beside the other pytest-xdist workers of `make test`, which share the cores, also when
    the ranks outnumber this worker's share of them: then the ranks are not bound to a core
    and yield it in every wait (Open MPI does so of itself only when it counts more ranks
    than cores, and it does not count the other workers), since a rank that spins on a
    core keeps the other worker's test, or its job's ranks, off it."""
    import shutil
    exe = shutil.which("mpirun") or shutil.which("mpiexec")
    if exe is None:
        pytest.skip("no mpirun")
    cores = os.cpu_count() or 1
    share = max(1, cores // int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))
    shared = ["--bind-to", "none", "--mca", "mpi_yield_when_idle", "1"] if share < n <= cores else []
    return ([exe] + (["--oversubscribe"] if n > cores else []) + shared
            + (["--allow-run-as-root"] if os.geteuid() == 0 else []) + ["-n", str(n)])


def test_two_ranks_match_one_rank(small_run, tmp_path):
    out, _ = small_run
    env = dict(os.environ, PYTHONPATH=ROOT)
    r = subprocess.run(_mpirun(2) + [sys.executable, "-m", "pdem.cli", "run", JOB, "--out",
                       str(tmp_path / "p2"), "--quiet", *SMALL], capture_output=True, text=True, timeout=600,
                       env=env, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    a = json.load(open(os.path.join(out, "summary.json")))
    b = json.load(open(tmp_path / "p2" / "summary.json"))
    assert b["n_ranks"] == 2 and sum(b["blocks_per_rank"]) == 150 and b["halo_bytes_per_step"] > 0
    assert a["state_sha256"] == b["state_sha256"] and a["steps"] == b["steps"]
    with h5py.File(os.path.join(out, "results.h5")) as h1, h5py.File(tmp_path / "p2" / "results.h5") as h2:
        for name in h1["history"]:
            assert np.array_equal(h1["history"][name][()], h2["history"][name][()]), name
        for name in h1["events"]:
            assert np.array_equal(h1["events"][name][()], h2["events"][name][()]), name
        f1, f2 = sorted(h1["frames"]), sorted(h2["frames"])
        assert f1 == f2
        for key in ("position", "interface_mode"):
            assert np.array_equal(h1["frames"][f1[-1]][key][()], h2["frames"][f2[-1]][key][()])
        n_if = len(h2["interfaces"]["interface_id"])
    # one .pvtu per frame with one piece per rank, read back with VTK's parallel reader
    r = pdem("export", str(tmp_path / "p2"), "--vtu", "--pieces", "--frames", "-1")
    assert r.returncode == 0, r.stderr
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy
    pvtu = tmp_path / "p2" / "vtu" / f"frame_{len(f2) - 1:05d}.pvtu"
    assert pvtu.read_text().count("<Piece ") == 2
    reader = vtk.vtkXMLPUnstructuredGridReader()
    reader.SetFileName(str(pvtu))
    reader.Update()
    grid = reader.GetOutput()
    assert grid.GetNumberOfCells() == 150 + n_if
    cd = grid.GetCellData()
    ids = vtk_to_numpy(cd.GetArray("block_id"))
    rank = vtk_to_numpy(cd.GetArray("rank"))
    blocks = ids >= 0
    assert sorted(ids[blocks].astype(int)) == list(range(150))
    assert set(rank[blocks].astype(int)) == {0, 1}
    assert np.count_nonzero(vtk_to_numpy(cd.GetArray("interface_id")) >= 0) == n_if


def test_error_on_one_rank_ends_all_ranks(tmp_path):
    """An exception on rank 1 only: the whole job ends quickly with that rank's message."""
    script = tmp_path / "boom.py"
    script.write_text(
        "import sys\n"
        "from mpi4py import MPI\n"
        "import pdem.run.simulation as s\n"
        "orig = s.Simulation.step\n"
        "def step(self, tally=True):\n"
        "    if self.rank == 1 and self.step_count == 50:\n"
        "        raise RuntimeError('disk on fire')\n"
        "    orig(self, tally)\n"
        "s.Simulation.step = step\n"
        "from pdem.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n")
    env = dict(os.environ, PYTHONPATH=ROOT)
    import time
    t0 = time.time()
    r = subprocess.run(_mpirun(2) + [sys.executable, str(script), "run", JOB, "--out",
                       str(tmp_path / "x"), "--quiet", *SMALL], capture_output=True, text=True, timeout=120,
                       env=env, cwd=ROOT)
    assert r.returncode != 0
    assert time.time() - t0 < 100
    assert "rank 1" in r.stderr and "disk on fire" in r.stderr
    assert not (tmp_path / "x" / "results.h5").exists()


def test_paper_job_peaks_and_softens(tmp_path):
    """The paper's 626-block compression job, as shipped: a peak, then a softening branch."""
    # about 100 s on a core of its own; under `make test` the core is shared with the other
    # pytest-xdist worker (and its mpirun ranks): a wider bound on a hang than the 300 s default
    r = pdem("run", JOB, "--out", str(tmp_path / "paper"), "--quiet", timeout=900)
    assert r.returncode == 0, r.stderr
    s = json.load(open(tmp_path / "paper" / "summary.json"))
    assert s["n_blocks"] == 626 and s["stop_reason"] == "softened"
    assert 10e6 < s["peak_stress_Pa"] < 100e6  # tens of MPa, as concrete
    with h5py.File(tmp_path / "paper" / "results.h5") as h5:
        stress = h5["history"]["stress"][()]
        strain = h5["history"]["strain"][()]
    k = int(np.argmax(stress))
    assert 0 < k < len(stress) - 1
    pre = stress[: k // 2]
    assert np.all(np.diff(pre) > -0.01 * stress[k])  # loading branch rises (to within noise)
    assert stress[-1] < 0.2 * stress[k] and strain[-1] > strain[k]  # softened after the peak
    assert s["cracked_interfaces"] > 100 and abs(s["energy_balance_error"]) < 0.02


def test_export_vtu_frames(small_run):
    import meshio
    out, _ = small_run
    r = pdem("export", out, "--vtu", "--frames", "0,-1")
    assert r.returncode == 0, r.stderr
    vtu = os.path.join(out, "vtu")
    with h5py.File(os.path.join(out, "results.h5")) as h5:
        names = sorted(h5["frames"])
        last = h5["frames"][names[-1]]
        pos, ang = last["position"][()], last["angle"][()]
        ptr, shape = h5["blocks"]["shape_ptr"][()], h5["blocks"]["shape_xy"][()]
        n_if = len(h5["interfaces"]["interface_id"])
        modes = last["interface_mode"][()]
    mesh = meshio.read(os.path.join(vtu, f"frame_{len(names) - 1:05d}.vtu"))
    poly = [c for c in mesh.cells if c.type != "line"]
    lines = [c for c in mesh.cells if c.type == "line"]
    assert sum(len(c.data) for c in poly) == 150 and sum(len(c.data) for c in lines) == n_if
    ids = np.concatenate([mesh.cell_data["block_id"][i] for i, c in enumerate(mesh.cells) if c.type != "line"])
    assert sorted(ids.astype(int)) == list(range(150))
    # the first cell of the first polygon block, in world coordinates
    j = int(ids[0])
    c, s = np.cos(ang[j]), np.sin(ang[j])
    local = shape[ptr[j]:ptr[j + 1]]
    world = pos[j] + np.column_stack([c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1]])
    assert np.allclose(mesh.points[poly[0].data[0], :2], world, rtol=0, atol=1e-12)
    k = [i for i, c in enumerate(mesh.cells) if c.type == "line"][0]
    assert np.array_equal(mesh.cell_data["interface_mode"][k].astype(int), modes)
    pvd = open(os.path.join(vtu, "frames.pvd")).read()
    assert pvd.count("<DataSet") == 2 and "frame_00000.vtu" in pvd
    r = pdem("export", out, "--vtu", "--frames", "999")
    assert r.returncode == 2 and "frames 0 to" in r.stderr


def test_restart_is_exact_on_another_rank_count(small_run, tmp_path):
    """Stop at a step limit, resume (1 -> 2 ranks): the same final state and history."""
    out, _ = small_run
    part = tmp_path / "part"
    r = pdem("run", JOB, "--out", str(part), "--quiet", *SMALL, "--set", "solver.max_steps=9000")
    assert r.returncode == 0, r.stderr
    s = json.load(open(part / "summary.json"))
    assert s["stop_reason"] == "max_steps" and (part / "checkpoint.h5").exists()
    env = dict(os.environ, PYTHONPATH=ROOT)
    r = subprocess.run(_mpirun(2) + [sys.executable, "-m", "pdem.cli", "resume", str(part), "--quiet",
                                    "--set", "solver.max_steps=2000000"],
                       capture_output=True, text=True, timeout=600, env=env, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    a = json.load(open(os.path.join(out, "summary.json")))
    b = json.load(open(part / "summary.json"))
    assert b["restarted_from_step"] == 9000 and b["n_ranks"] == 2
    assert a["state_sha256"] == b["state_sha256"] and a["steps"] == b["steps"]
    with h5py.File(os.path.join(out, "results.h5")) as h1, h5py.File(part / "results.h5") as h2:
        for name in ("step", "stress", "kinetic_energy", "cracked_interfaces"):
            assert np.array_equal(h1["history"][name][()], h2["history"][name][()]), name
        for name in h1["events"]:
            assert np.array_equal(h1["events"][name][()], h2["events"][name][()]), name
        steps = [h2["frames"][k].attrs["step"] for k in sorted(h2["frames"])]
        assert steps[0] == 0 and 9000 in steps and steps[-1] == b["steps"] and steps == sorted(steps)


def test_sigterm_writes_a_checkpoint_that_resumes_exactly(tmp_path):
    slow = SMALL + ["--set", "loading.strain_rate=0.05"]
    ref = tmp_path / "ref"
    r = pdem("run", JOB, "--out", str(ref), "--quiet", *slow)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "killed"
    env = dict(os.environ, PYTHONPATH=ROOT)
    proc = subprocess.Popen([sys.executable, "-m", "pdem.cli", "run", JOB, "--out", str(out), "--quiet", *slow],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    import signal
    import time
    t0 = time.time()
    while not (out / "results.h5.part").exists() and time.time() - t0 < 60:
        time.sleep(0.05)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    s = json.load(open(out / "summary.json"))
    assert s["stop_reason"] == "signal" and (out / "checkpoint.h5").exists()
    r = pdem("resume", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    a = json.load(open(ref / "summary.json"))
    b = json.load(open(out / "summary.json"))
    assert b["restarted_from_step"] > 0 and a["state_sha256"] == b["state_sha256"]


def test_bad_checkpoint_is_refused(tmp_path, small_run):
    d = tmp_path / "bad"
    d.mkdir()
    (d / "checkpoint.h5").write_bytes(b"not an HDF5 file at all")
    r = pdem("resume", str(d), "--quiet")
    assert r.returncode == 2 and "not a readable checkpoint" in r.stderr and "Traceback" not in r.stderr
    out, _ = small_run
    r = pdem("run", JOB, "--restart", os.path.join(out, "checkpoint.h5"), "--out", str(tmp_path / "x"), "--quiet",
             "--set", "specimen.n_blocks=151", "--set", "specimen.width=0.075", "--set", "specimen.height=0.15")
    assert r.returncode == 2 and "[specimen] differs from the checkpoint" in r.stderr


def test_xdmf_time_series_reads_in_vtk(small_run):
    """results.xdmf through VTK's XDMF reader (what ParaView uses): times, cells, fields."""
    pytest.importorskip("vtkmodules.vtkIOXdmf2")
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as Pipeline
    from vtkmodules.vtkIOXdmf2 import vtkXdmfReader
    out, _ = small_run
    with h5py.File(os.path.join(out, "results.h5")) as h5:
        names = sorted(h5["frames"])
        times = [float(h5["frames"][k].attrs["time"]) for k in names]
        last = h5["frames"][names[-1]]
        pos, ang, modes = last["position"][()], last["angle"][()], last["interface_mode"][()]
        vel = last["velocity"][()]
        shape = h5["blocks"]["shape_xy"][()]  # block 0 starts the CSR list
        n_if = len(h5["interfaces"]["interface_id"])
    reader = vtkXdmfReader()
    reader.SetFileName(os.path.join(out, "results.xdmf"))
    reader.UpdateInformation()
    steps = reader.GetOutputInformation(0).Get(Pipeline.TIME_STEPS())
    assert np.allclose(steps, times, rtol=0, atol=0)
    reader.UpdateTimeStep(times[-1])
    reader.Update()
    grid = reader.GetOutputDataObject(0)
    assert grid.GetNumberOfCells() == 150 + n_if
    kinds = [grid.GetCellType(i) for i in range(grid.GetNumberOfCells())]
    assert set(kinds[:150]) == {7} and set(kinds[150:]) == {4}  # VTK_POLYGON, VTK_POLY_LINE
    cd = grid.GetCellData()
    mode = np.array([cd.GetArray("interface_mode").GetValue(i) for i in range(150, 150 + n_if)])
    assert np.array_equal(mode.astype(int), modes)
    assert [cd.GetArray("block_id").GetValue(i) for i in range(3)] == [0.0, 1.0, 2.0]
    v = cd.GetArray("velocity")
    assert v.GetNumberOfComponents() == 3
    assert np.array_equal(np.array([v.GetTuple3(i)[:2] for i in range(150)]), vel)
    assert np.isnan(v.GetTuple3(150)[0])  # interface cells carry no velocity
    c, s = np.cos(ang[0]), np.sin(ang[0])
    x0 = pos[0] + np.array([c * shape[0, 0] - s * shape[0, 1], s * shape[0, 0] + c * shape[0, 1]])
    assert np.allclose(grid.GetPoint(0)[:2], x0, rtol=0, atol=1e-12)


def test_frames_at_first_crack_and_past_the_peak(small_run):
    out, _ = small_run
    with h5py.File(os.path.join(out, "results.h5")) as h5:
        hist = h5["history"]
        step, cracked, stress = hist["step"][()], hist["cracked_interfaces"][()], hist["stress"][()]
        frame_steps = {int(h5["frames"][k].attrs["step"]) for k in h5["frames"]}
    first_crack = int(step[np.argmax(cracked > 0)])
    assert first_crack in frame_steps
    k = int(np.argmax(stress))
    past = int(step[k + np.argmax(stress[k:] < 0.98 * stress[k])])
    assert past in frame_steps
    s = json.load(open(os.path.join(out, "summary.json")))
    assert s["output"]["bytes_per_frame"] > 150 * 8 and s["output"]["seconds_per_frame"] > 0
