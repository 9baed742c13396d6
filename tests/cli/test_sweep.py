"""`pdem sweep` end to end: a 3 x 2 sweep of tiny jobs, its table and figures, a kill of the
sweep process and the resume (bitwise), a failing point, bad sweep files, --dry-run, --slurm."""

import csv
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from pdem import api

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SWEEP = """job = "{job}"
[sweep]
"specimen.n_blocks" = [60]
"material.cohesion" = [5e6, 10e6, 20e6]
"specimen.seed" = [1, 2]
"""
NAMES = [f"cohesion={c}_seed={s}" for c in ("5e6", "1e7", "2e7") for s in (1, 2)]


def env():
    return dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""), MPLBACKEND="Agg")


def pdem(*args, cwd, timeout=300):
    return subprocess.run([sys.executable, "-m", "pdem.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=env(), cwd=cwd)


def sweep_file(folder, text=SWEEP):
    path = folder / "sweep.toml"
    path.write_text(text.format(job=os.path.join(ROOT, "jobs", "paper-tension.toml")))
    return path


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep")
    sweep_file(d)
    r = pdem("sweep", "sweep.toml", "--out", "ref", "--parallel", "2", cwd=d)
    assert r.returncode == 0, r.stdout + r.stderr
    return d, r


def test_sweep_runs_every_point_into_one_table(reference):
    d, r = reference
    assert r.stdout.count("done in") == 6 and "6/6 done, 0 failed" in r.stdout
    with open(d / "ref" / "sweep.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [row["name"] for row in rows] == NAMES
    for row in rows:
        assert row["status"] == "done" and len(row["state_sha256"]) == 64 and float(row["peak_stress_Pa"]) > 1e6
        s = json.load(open(d / "ref" / row["name"] / "summary.json"))
        assert s["state_sha256"] == row["state_sha256"] and s["n_blocks"] == 60
    table = api.read_sweep(str(d / "ref"))
    assert table.keys == ["specimen.n_blocks", "material.cohesion", "specimen.seed"]
    assert table.column("material.cohesion") == [5e6, 5e6, 10e6, 10e6, 20e6, 20e6]
    assert table.column("state_sha256") == [row["state_sha256"] for row in rows]
    # the same sweep again: nothing runs
    t = time.perf_counter()
    r = pdem("sweep", "sweep.toml", "--out", "ref", cwd=d)
    assert r.returncode == 0 and "0 to run" in r.stdout and "6 already done" in r.stdout
    assert time.perf_counter() - t < 30


def test_a_changed_point_runs_again(reference, tmp_path):
    d, _ = reference
    out = tmp_path / "changed"
    import shutil
    shutil.copytree(d / "ref", out)
    text = SWEEP.replace("[5e6, 10e6, 20e6]", "[5e6, 10e6, 30e6]")
    sweep_file(tmp_path, text)
    r = pdem("sweep", "sweep.toml", "--out", "changed", "--dry-run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stdout.splitlines() if "cohesion=" in ln]
    assert sum(ln.endswith(": done") for ln in lines) == 4 and sum(": run: " in ln for ln in lines) == 2
    assert not os.path.exists(out / "cohesion=3e7_seed=1")  # a dry run writes nothing


def test_kill_of_the_sweep_resumes_bitwise(reference, tmp_path):
    """kill -9 of the sweep process after its first finished point; the next pdem sweep runs
    only the unfinished points and every state equals the uninterrupted sweep's."""
    d, _ = reference
    sweep_file(tmp_path)
    p = subprocess.Popen([sys.executable, "-m", "pdem.cli", "sweep", "sweep.toml", "--out", "k", "--parallel", "2"],
                         stdout=subprocess.PIPE, text=True, env=env(), cwd=tmp_path)
    seen = []
    for line in p.stdout:
        seen.append(line)
        if "done in" in line:
            break
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=60)
    first = seen[-1].split("]", 1)[1].split(":", 1)[0].strip()
    mtime = os.path.getmtime(tmp_path / "k" / first / "summary.json")
    r = pdem("sweep", "sweep.toml", "--out", "k", "--parallel", "2", cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    ran = r.stdout.count("done in")
    assert 1 <= ran <= 5 and f"{first}:" not in r.stdout
    assert os.path.getmtime(tmp_path / "k" / first / "summary.json") == mtime
    a, b = api.read_sweep(str(d / "ref")), api.read_sweep(str(tmp_path / "k"))
    assert b.column("status") == ["done"] * 6
    assert a.column("state_sha256") == b.column("state_sha256")
    assert a.column("steps") == b.column("steps")


def test_failing_point_is_recorded_and_the_others_run(tmp_path):
    text = SWEEP.split("[sweep]")[0] + """[sweep]
"specimen.n_blocks" = [60]
[sweep.zip]
"solver.max_overlap" = [1e-6, 0.25]
"specimen.seed" = [1, 2]
"""
    sweep_file(tmp_path, text)
    r = pdem("sweep", "sweep.toml", "--out", "f", cwd=tmp_path)
    assert r.returncode == 3, r.stdout + r.stderr
    assert "FAILED" in r.stdout and "1/2 done, 0 running, 1 failed" in r.stdout
    t = api.read_sweep(str(tmp_path / "f"))
    assert t.column("name") == ["max_overlap=1e-6_seed=1", "max_overlap=0.25_seed=2"]
    assert t.column("status") == ["failed", "done"]
    assert "overlap" in t.rows[0]["error"] and t.rows[1]["error"] == ""
    with open(tmp_path / "f" / "sweep.csv") as fh:
        assert "overlap" in fh.read()


def test_plot_of_a_sweep_folder(reference, tmp_path):
    d, _ = reference
    r = pdem("plot", str(d / "ref"), "--out", str(tmp_path), "--format", "png", cwd=d)
    assert r.returncode == 0, r.stderr
    for stem in ("sweep-stress-strain", "sweep-peak-material-cohesion"):
        with open(tmp_path / f"{stem}.png", "rb") as fh:
            assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    assert not (tmp_path / "sweep-peak-specimen-seed.png").exists()  # seeds are the error bars


@pytest.mark.parametrize("text, expect", [
    (SWEEP.replace("[5e6, 10e6, 20e6]", "[1e6, 10e6]"),
     ["sweep.toml [point cohesion=1e6_seed=1]: [material] tensile_strength",
      "sweep.toml [point cohesion=1e6_seed=2]: [material] tensile_strength"]),
    (SWEEP.replace('"material.cohesion"', '"material.cohesoin"'), ["sweep.toml [every point]: [material] cohesoin: unknown key; did you mean 'cohesion'?"]),
    (SWEEP.replace("[5e6, 10e6, 20e6]", "[]"), ["[sweep] material.cohesion = []: expected a non-empty list"]),
    (SWEEP + '[sweep.zip]\n"loading.strain_rate" = [0.1, 0.2]\n"solver.max_overlap" = [0.1]\n',
     ["[sweep.zip]: the lists vary together and must have one length"]),
    (SWEEP.replace("{job}", "nowhere.toml"), ["job = 'nowhere.toml': no such job file"]),
    ('job = "x.toml"\n', ["expected a [sweep] table"]),
])
def test_bad_sweep_files_are_one_line_each_and_nothing_runs(tmp_path, text, expect):
    sweep_file(tmp_path, text)
    r = pdem("sweep", "sweep.toml", "--out", "bad", cwd=tmp_path)
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == len(expect) and "Traceback" not in r.stderr
    for line, want in zip(lines, expect):
        assert line.startswith("pdem: error: ") and want in line, line
    assert not (tmp_path / "bad").exists()


def test_slurm_array_script(tmp_path):
    sweep_file(tmp_path)
    r = pdem("sweep", "sweep.toml", "--out", "s", "--slurm", "--ranks", "2", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    text = (tmp_path / "s" / "sweep.sbatch").read_text()
    assert "#SBATCH --array=0-5" in text and "#SBATCH --ntasks=2" in text
    assert str(tmp_path / "s" / "sweep.sbatch") in text  # resubmits its own copy, not SLURM's spool copy
    assert "sbatch s/sweep.sbatch" in r.stdout and "--collect" in r.stdout
    assert subprocess.run(["bash", "-n", str(tmp_path / "s" / "sweep.sbatch")]).returncode == 0
