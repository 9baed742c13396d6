"""A group-loaded test end to end: `pdem run` of a coarse notched beam (the last line gives the
peak load, the CMOD and G_F), `pdem plot` drawing load-deflection and load-CMOD figures, and
the one-line errors (exit status 2) of the job keys of a group-loaded test."""

import json
import os

import pytest

from test_cli import pdem

BEAM = """
[specimen]
outline = "notched-beam"
width = 0.12
height = 0.03
notch_width = 0.003
notch_depth = 0.01
n_blocks = 150

[loading]
test = "none"
load_group = "load"
ramp_time = 2e-5
stop_fraction = 0.5

[solver]
damping = "local"
max_steps = 6000

[output]
history_every = 20
frame_every = 1000
cmod_points = [[0.056, 0.0], [0.064, 0.0]]

[[groups]]
name = "left"
near = [0.005, 0.0]
count = 2
fixed = true

[[groups]]
name = "right"
near = [0.115, 0.0]
count = 2
fixed = true
components = "y"

[[groups]]
name = "load"
near = [0.06, 0.03]
count = 2
velocity = [0.0, -0.2]
components = "y"
"""


@pytest.fixture(scope="module")
def beam_job(tmp_path_factory):
    path = tmp_path_factory.mktemp("beam") / "beam.toml"
    path.write_text(BEAM)
    return str(path)


def test_run_and_plot_a_notched_beam(beam_job, tmp_path):
    out = str(tmp_path / "beam")
    r = pdem("run", beam_job, "--out", out, "--quiet")
    assert r.returncode == 0, r.stderr
    s = json.load(open(os.path.join(out, "summary.json")))
    assert s["peak_load_N"] > 0 and s["cmod_at_peak_m"] > 0 and s["separated"] and s["stop_reason"] == "softened"
    line = r.stdout.strip().splitlines()[-1]
    assert f"peak load {s['peak_load_N'] / 1e3:.4g} kN (thickness 1 m)" in line, line
    assert f"G_F {s['specific_fracture_energy_J_per_m2']:.4g} J/m^2" in line and "MPa" not in line, line
    info = pdem("info", out)
    assert "peak_load_N" in info.stdout and "specific_fracture_energy_J_per_m2" in info.stdout
    r = pdem("plot", out, "--format", "png", "--which", "stress-strain,load-deflection,load-cmod,events")
    assert r.returncode == 0, r.stderr
    written = {os.path.basename(p) for p in r.stdout.split() if p.endswith(".png")}
    assert written == {"load-deflection.png", "load-cmod.png", "events.png"}, r.stdout
    assert "stress-strain: no run has platens" in r.stdout


def test_bad_keys_are_one_line_errors_with_status_2(beam_job):
    r = pdem("validate", beam_job, "--set", "loading.load_group='lod'", "--set", "output.cmod_points=[[0.056, 0.0]]")
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines() == [
        f"pdem: error: {beam_job} (--set): [loading] load_group = 'lod': no [[groups]] table of that name (groups: "
        "left, right, load); did you mean 'load'?",
        f"pdem: error: {beam_job} (--set): [output] cmod_points = [[0.056, 0.0]]: 1 point; expected two points "
        "[[x1, y1], [x2, y2]], the ends of the gauge"]
    r = pdem("validate", beam_job, "--set", "output.cmod_points=[[0.06, 0.005], [0.064, 0.0]]")  # in the notch
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        f"pdem: error: {beam_job}: [output] cmod_points[0] = [0.06, 0.005]: outside the specimen"), lines
