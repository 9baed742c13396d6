"""End to end: a tiled run (``specimen.generator = "tiled"``) checkpointed on 1 rank and
restarted on 3, and checkpointed on 4 and restarted on 2, ends bitwise in the state of the
uninterrupted run, with the same history (`pdem run` and `pdem resume` under mpirun)."""

import json
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from test_cli import ROOT, _mpirun

JOB = """\
[specimen]
generator = "tiled"
width = 0.1
height = 0.2
n_blocks = 800

[loading]
test = "compression"
platens = "fixed"
strain_rate = 20.0

[material]
strength_spread = 0.2

[solver]
max_steps = 300

[output]
history_every = 20
frame_every = 0
checkpoint_every = 0

[parallel]
rebalance_threshold = 0
"""


def launch(ranks: int, *args):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = (_mpirun(ranks) if ranks > 1 else []) + [sys.executable, "-m", "pdem.cli", *args, "--quiet"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    return r


@pytest.fixture(scope="module")
def job_and_reference(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tiled-restart")
    job = tmp / "job.toml"
    job.write_text(JOB)
    launch(1, "run", str(job), "--out", str(tmp / "whole"))
    return job, tmp / "whole"


@pytest.mark.parametrize("first, then", [(1, 3), (4, 2)])
def test_a_tiled_restart_on_another_rank_count_is_bitwise(job_and_reference, tmp_path, first, then):
    job, whole = job_and_reference
    part = tmp_path / "part"
    launch(first, "run", str(job), "--out", str(part), "--set", "solver.max_steps=140")
    s = json.load(open(part / "summary.json"))
    assert s["stop_reason"] == "max_steps" and s["n_ranks"] == first and (part / "checkpoint.h5").exists()
    launch(then, "resume", str(part), "--set", "solver.max_steps=300")
    a = json.load(open(whole / "summary.json"))
    b = json.load(open(part / "summary.json"))
    assert b["restarted_from_step"] == 140 and b["n_ranks"] == then and b["steps"] == a["steps"] == 300
    assert b["state_sha256"] == a["state_sha256"]
    assert b["n_interfaces"] == a["n_interfaces"] and b["time_step_s"] == a["time_step_s"]
    with h5py.File(whole / "results.h5") as h1, h5py.File(part / "results.h5") as h2:
        assert sorted(h1["history"]) == sorted(h2["history"])
        for name in h1["history"]:
            assert np.array_equal(h1["history"][name][()], h2["history"][name][()]), name
        for name in h1["events"]:
            assert np.array_equal(h1["events"][name][()], h2["events"][name][()]), name
    assert a["peak_stress_Pa"] > 0
