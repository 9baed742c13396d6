"""End-to-end: bad jobs through the real `pdem validate` and `pdem run` (exit status 2, one
stderr line per problem, no traceback, no output folder)."""

import os
import subprocess
import sys

import pytest

from test_cli import _mpirun

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SMALL = "[specimen]\nn_blocks = 150\nwidth = 0.075\nheight = 0.15\n"


def pdem(*args, timeout=300, launcher=()):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([*launcher, sys.executable, "-m", "pdem.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=ROOT)


def _errors(r, launched=False):
    """The error lines of a failed command, checked for the common contract (``launched``:
    under mpirun, whose own notice of a non-zero exit status is left out)."""
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip() and (not launched or ln.startswith("pdem"))]
    assert all(ln.startswith("pdem: error: ") for ln in lines), lines
    return [ln[len("pdem: error: "):] for ln in lines]


# (job text, extra arguments, one expected substring per error line)
CASES = [
    ("[specimen]\nwidth = 0.1\nheight = \n", [], ["line 3, column 10: not valid TOML"]),
    ("[material]\nyoungs_modulus = 3e10\n[loading]\ntest = 'tension'\n[output]\nframe_every = 75\n", [],
     ["[material] youngs_modulus: unknown key; did you mean 'young_modulus'?",
      "[loading] platens = 'lubricated' (the default): a tension test needs bonded platens",
      "[output] frame_every = 75: frames are decided at history samples"]),
    ("[specimen]\nfile = 'meshes/wall.msh'\n", [], ["[specimen] file = 'meshes/wall.msh': no such mesh file"]),
    ("[material]\nfriction = -0.5\n[specimen]\naggregate_fraction = 0.0\n", [],
     ["[specimen] aggregate_fraction = 0.0: must be > 0", "[material] friction = -0.5: must be >= 0"]),
    (SMALL + "[solver]\ntime_step = 1e-5\n", [], ["[solver] time_step = 1e-05: above the stable limit"]),
    (SMALL, ["--set", "solver.time_step=1e-5", "--set", "output.frame_evry=100"],
     ["(--set): [output] frame_evry: unknown key; did you mean 'frame_every'?"]),
]


@pytest.mark.parametrize("text, extra, expect", CASES, ids=[f"case{i}" for i in range(len(CASES))])
@pytest.mark.parametrize("command", ["validate", "run"])
def test_bad_job(tmp_path, command, text, extra, expect):
    job = tmp_path / "bad.toml"
    job.write_text(text)
    out = tmp_path / "out"
    args = [command, str(job), *extra] + (["--out", str(out), "--quiet"] if command == "run" else [])
    lines = _errors(pdem(*args))
    assert len(lines) == len(expect), lines
    for line, words in zip(lines, expect):
        assert line.startswith(f"{job}"), line
        assert words in line, (words, line)
    assert not out.exists()


def test_validate_ranks(tmp_path):
    job = tmp_path / "small.toml"
    job.write_text(SMALL)
    r = pdem("validate", str(job))
    assert r.returncode == 0, r.stderr
    usable = int(r.stdout.split("for up to ")[1].split()[0])
    assert pdem("validate", str(job), "--ranks", str(usable)).returncode == 0
    (line,) = _errors(pdem("validate", str(job), "--ranks", str(usable + 1)))
    assert line.startswith(f"{job}: ranks = {usable + 1}: the strips along y would be narrower than the halo")
    assert line.endswith(f"use at most {usable} ranks for this specimen")
    # with a time step above the limit as well: both at once
    lines = _errors(pdem("validate", str(job), "--ranks", "500", "--set", "solver.time_step=1e-5"))
    assert len(lines) == 2 and "[solver] time_step" in lines[0] and "ranks = 500" in lines[1]
    (line,) = _errors(pdem("validate", str(job), "--ranks", "0"))
    assert line == "--ranks 0: expected a positive integer"


def test_unreadable_job_files(tmp_path):
    (line,) = _errors(pdem("validate", str(tmp_path / "nope.toml")))
    assert line == f"{tmp_path / 'nope.toml'}: no such job file"
    bad = tmp_path / "latin1.toml"
    bad.write_bytes("[specimen]\n# épaisseur\n".encode("latin-1"))
    (line,) = _errors(pdem("run", str(bad), "--quiet", "--out", str(tmp_path / "out")))
    assert line.startswith(f"{bad}: not valid TOML: not UTF-8 text")


def test_too_many_ranks_under_mpirun(tmp_path):
    """A run on more ranks than its strips fit: one line from rank 0, before any output."""
    launcher = _mpirun(2)
    job = tmp_path / "tiny.toml"
    job.write_text("[specimen]\nn_blocks = 20\nwidth = 0.02\nheight = 0.02\n")
    out = tmp_path / "out"
    r = pdem("run", str(job), "--out", str(out), "--quiet", launcher=launcher, timeout=120)
    assert r.returncode != 0 and "Traceback" not in r.stderr, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("pdem:")]
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith(f"pdem: error: {job}: ranks = 2: the strips along")
    assert lines[0].endswith("use at most 1 rank for this specimen")
    assert not out.exists()


TILED = "[specimen]\ngenerator = 'tiled'\nn_blocks = 3000\nwidth = 0.2\nheight = 0.1\n"


def test_tiled_validate_streamed_and_under_mpirun_prints_the_same_line_once(tmp_path):
    """A tiled specimen is checked a batch of tiles at a time, and under mpirun on every
    rank (its tiles of the run's set-up): the same line as on one process, printed once; a
    problem is one line and exit status 2."""
    launcher = _mpirun(2)
    job = tmp_path / "tiled.toml"
    job.write_text(TILED)
    serial = pdem("validate", str(job))
    assert serial.returncode == 0 and serial.stdout.startswith(f"{job}: ok: 3000 blocks"), serial.stderr
    assert pdem("validate", str(job), "--batch-tiles", "1").stdout == serial.stdout
    par = pdem("validate", str(job), "--batch-tiles", "2", launcher=launcher, timeout=120)
    assert par.returncode == 0 and par.stdout == serial.stdout, par.stderr
    mpi = dict(launcher=launcher, timeout=120)
    (line,) = _errors(pdem("validate", str(job), "--set", "solver.time_step=1e-3", **mpi), launched=True)
    assert line.startswith(f"{job}: [solver] time_step = 0.001: above the stable limit")
    (line,) = _errors(pdem("validate", str(job), "--ranks", "1000", **mpi), launched=True)
    assert line.startswith(f"{job}: ranks = 1000: the strips along x") and "use at most" in line
    (line,) = _errors(pdem("validate", str(job), "--batch-tiles", "0", **mpi), launched=True)
    assert line == "--batch-tiles 0: expected a positive integer"
    whole = tmp_path / "whole.toml"
    whole.write_text(SMALL)
    (line,) = _errors(pdem("validate", str(whole), "--batch-tiles", "4"))
    assert line.startswith("--batch-tiles 4: only for a tiled specimen")
    assert pdem("validate", str(whole), launcher=launcher, timeout=120).returncode == 0
