"""`pdem resume` accepts every checkpoint `pdem run` wrote, whatever keys were left at their defaults."""

import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def pdem(*args, cwd):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "pdem.cli", *args], capture_output=True, text=True, timeout=300,
                          env=env, cwd=cwd)


def test_resume_with_frame_strain_left_at_its_default(tmp_path):
    """frame_strain (default 5e-4) above max_strain = 1e-4 is fine when the user did not set
    it; the saved effective job has it filled in, and resume must not count it as set."""
    with open(os.path.join(ROOT, "jobs", "paper-tension.toml")) as fh:
        text = "".join(line for line in fh if not line.startswith("frame_strain"))
    job = tmp_path / "job.toml"
    job.write_text(text)
    small = ["--set", "specimen.n_blocks=60", "--set", "loading.max_strain=1e-4"]
    r = pdem("run", str(job), "--out", "a", "--quiet", *small, "--set", "solver.max_steps=500", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = pdem("resume", "a", "--quiet", "--set", "solver.max_steps=100000", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    s = json.load(open(tmp_path / "a" / "summary.json"))
    assert s["restarted_from_step"] == 500 and s["stop_reason"] in ("softened", "max_strain")
    # a key the resume sets is still checked against the rules
    r = pdem("resume", "a", "--quiet", "--set", "output.frame_strain=0.01", cwd=tmp_path)
    assert r.returncode == 2 and "frame_strain = 0.01" in r.stderr and len(r.stderr.strip().splitlines()) == 1
