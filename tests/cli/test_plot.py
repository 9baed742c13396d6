"""`pdem plot`: the real command on a small run (subprocess, timeout), and the data selection by hand."""

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from pdem import plot
from pdem.errors import InputError

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
JOB = os.path.join(ROOT, "jobs", "paper-compression-lubricated.toml")
# the command is under test, not the law: the paper job under `brittle`, whose post-peak collapse is
# short (under the job's own `yield` a residual plateau takes about six times the steps)
SMALL = ["--set", "specimen.n_blocks=150", "--set", "specimen.width=0.075", "--set", "specimen.height=0.15",
         "--set", "material.interface_law='brittle'"]
PNG, PDF = b"\x89PNG\r\n\x1a\n", b"%PDF-"


def pdem(*args, timeout=300):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""), MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "pdem.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=ROOT, check=False)


def assert_valid(path):
    with open(path, "rb") as fh:
        data = fh.read()
    if path.endswith(".png"):
        assert data.startswith(PNG) and data[12:16] == b"IHDR", path
    else:
        assert data.startswith(PDF) and data.rstrip().endswith(b"%%EOF"), path


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("plotrun") / "small")
    r = pdem("run", JOB, "--out", out, "--quiet", *SMALL)
    assert r.returncode == 0, r.stderr
    return out


def test_all_figures_of_one_run(run_dir):
    r = pdem("plot", run_dir, timeout=240)
    assert r.returncode == 0, r.stderr
    res = plot.Run(run_dir)
    peak_frame = plot.frame_after_peak(res.frame_steps, res.peak_step)
    last = len(res.frame_names) - 1
    stems = ["stress-strain", "post-peak", "events", f"cracks-{peak_frame:05d}", f"cracks-{last:05d}",
             f"displacement-{peak_frame:05d}", f"displacement-{last:05d}"]
    files = sorted(os.listdir(os.path.join(run_dir, "plots")))
    assert files == sorted(f"{s}.{ext}" for s in stems for ext in ("png", "pdf"))
    for f in files:
        assert_valid(os.path.join(run_dir, "plots", f))
    assert r.stdout.strip().splitlines() and all(os.path.exists(p) for p in r.stdout.split())


def test_overlay_of_two_runs_into_one_folder(run_dir, tmp_path):
    other = str(tmp_path / "copy")
    shutil.copytree(run_dir, other, ignore=shutil.ignore_patterns("plots"))
    figs = tmp_path / "figs"
    r = pdem("plot", run_dir, other, "--out", str(figs), "--format", "png", "--labels", "a,b c",
             "--which", "stress-strain,post-peak,events,cracks", "--frames", "0,-1", timeout=240)
    assert r.returncode == 0, r.stderr
    last = len(plot.Run(run_dir).frame_names) - 1
    expect = {"stress-strain.png", "post-peak.png", "a-events.png", "b_c-events.png", "a-cracks-00000.png",
              f"a-cracks-{last:05d}.png", "b_c-cracks-00000.png", f"b_c-cracks-{last:05d}.png"}
    assert set(os.listdir(figs)) == expect
    for f in expect:
        assert_valid(str(figs / f))


def test_at_strain_picks_the_nearest_frame(run_dir, tmp_path):
    res = plot.Run(run_dir)
    k = len(res.frame_names) // 2
    r = pdem("plot", run_dir, "--out", str(tmp_path), "--format", "pdf", "--which", "displacement",
             "--at-strain", repr(float(res.frame_strains[k])), timeout=240)
    assert r.returncode == 0, r.stderr
    assert os.listdir(tmp_path) == [f"small-displacement-{k:05d}.pdf"]
    assert_valid(str(tmp_path / f"small-displacement-{k:05d}.pdf"))


@pytest.mark.parametrize("args, expect", [
    (["{empty}"], "no results.h5 here"),
    (["{empty}/nope"], "no such folder"),
    (["{run}", "{empty}"], "no results.h5 here"),
    (["{run}", "--which", "cracks,bogus"], "unknown figure 'bogus'"),
    (["{run}", "--format", "gif"], "--format gif"),
    (["{run}", "--frames", "999"], "out of range"),
])
def test_bad_input_is_one_line_and_exit_2(run_dir, tmp_path, args, expect):
    args = [a.format(empty=str(tmp_path), run=run_dir) for a in args]
    r = pdem("plot", *args, "--out", str(tmp_path / "figs"), timeout=120)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and expect in lines[0] and "Traceback" not in r.stderr, lines
    assert not (tmp_path / "figs").exists()


# ------------------------------------------------------------------ data selection, by hand

def test_post_peak_displacement_by_hand():
    d = np.array([0.0, 1e-4, 2e-4, 3e-4, 4e-4, 5e-4])   # [m]
    s = np.array([0.0, 10e6, 20e6, 15e6, 5e6, 1e6])     # [Pa], peak at sample 2
    delta, tail = plot.post_peak(d, s)
    assert np.allclose(delta, [0.0, 0.1, 0.2, 0.3])     # [mm] beyond the peak's 0.2 mm
    assert np.array_equal(tail, [20e6, 15e6, 5e6, 1e6])
    assert plot.peak_index(s) == 2


def test_frame_selection():
    steps = np.array([0, 100, 200, 300, 400])
    strains = np.array([0.0, 1e-4, 2e-4, 3e-4, 4e-4])
    assert plot.frame_after_peak(steps, 250) == 3
    assert plot.frame_after_peak(steps, 400) == 4               # nothing after it: the last frame
    assert plot.select_frames(steps, strains, 250) == [3, 4]    # default: just past the peak, and the last
    assert plot.select_frames(steps, strains, 400) == [4]
    assert plot.select_frames(steps, strains, 250, frames=[0, -1, 4]) == [0, 4]
    assert plot.select_frames(steps, strains, 250, at_strain=[1.4e-4, 1.6e-4]) == [1, 2]
    with pytest.raises(InputError, match="out of range"):
        plot.select_frames(steps, strains, 250, frames=[5])


def test_event_strains_and_geometry():
    assert np.allclose(plot.event_strains([50, 150], [0, 100, 200], [0.0, 1e-4, 3e-4]), [0.5e-4, 2e-4])
    # a unit square turned by 90 degrees about its centroid at (2, 1)
    ptr = np.array([0, 4])
    sq = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    (poly,) = plot.block_polygons(ptr, sq, np.array([[2.0, 1.0]]), np.array([np.pi / 2]))
    assert np.allclose(poly, [[2.5, 0.5], [2.5, 1.5], [1.5, 1.5], [1.5, 0.5]])
    # its right edge as an interface: centre (0.5, 0), shear direction +y, width 1
    ifaces = {"block_a": np.array([0]), "width": np.array([1.0]), "tangent": np.array([[0.0, 1.0]]),
              "rho_a": np.array([[0.5, 0.0]])}
    seg = plot.interface_segments(ifaces, np.array([[2.0, 1.0]]), np.array([np.pi / 2]))
    assert np.allclose(seg, [[[2.5, 1.5], [1.5, 1.5]]])   # turned with the block: now its top edge
