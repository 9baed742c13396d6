"""The batch scripts under a real, one-node SLURM (Debian's slurmctld, slurmd and munge,
set up by scripts/slurm-local.sh): production.sbatch through two signals to completion,
bitwise equal to an uninterrupted one-rank run; strong.sbatch and weak.sbatch on 1 and 2
ranks; a `pdem sweep --slurm` job array to its table, equal to the local sweep's.

Run with ``make test-slurm`` (or ``PDEM_TEST_SLURM=1 pytest tests/slurm``): it installs
the packages when they are missing (root and apt-get needed) and takes a few minutes.
Skipped otherwise, with the reason.
"""

import json
import os
import shutil
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.slurm

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
JOB = os.path.join(ROOT, "jobs", "paper-compression-lubricated.toml")
SLOW = ["--set", "loading.strain_rate=0.03"]  # about 127,000 steps: long enough for two signals
SWEEP = f"""job = "{os.path.join(ROOT, 'jobs', 'paper-tension.toml')}"
[sweep]
"specimen.n_blocks" = [60]
"material.cohesion" = [5e6, 10e6, 20e6]
"specimen.seed" = [1, 2]
"""


def _why_not() -> str | None:
    if not os.environ.get("PDEM_TEST_SLURM"):
        return "set PDEM_TEST_SLURM=1 (make test-slurm) to set up a one-node SLURM and run the batch scripts"
    if os.geteuid() != 0:
        return "needs root to install and start slurmd (scripts/slurm-local.sh)"
    if not shutil.which("sbatch") and not shutil.which("apt-get"):
        return "no SLURM and no apt-get to install Debian's slurmctld, slurmd and munge"
    return None


@pytest.fixture(scope="module")
def slurm(tmp_path_factory):
    why = _why_not()
    if why:
        pytest.skip(why)
    d = os.environ.get("PDEM_SLURM_DIR", "/tmp/pdem-slurm")  # scripts/slurm-local.sh's default
    conf = os.path.join(d, "slurm.conf")
    setup = dict(os.environ, PDEM_SLURM_DIR=d)
    was_up = os.path.exists(conf) and subprocess.run(
        ["sinfo", "-h"], env=dict(os.environ, SLURM_CONF=conf), capture_output=True, timeout=30).returncode == 0 \
        if shutil.which("sinfo") else False
    t = time.perf_counter()
    r = subprocess.run(["bash", os.path.join(ROOT, "scripts", "slurm-local.sh")], capture_output=True, text=True,
                       timeout=600, env=setup)
    if r.returncode != 0:
        pytest.skip(f"no one-node SLURM here: {r.stderr.strip().splitlines()[-1] if r.stderr.strip() else r.returncode}")
    print(f"one-node SLURM {'already up' if was_up else 'up'} in {time.perf_counter() - t:.1f} s")
    env = dict(os.environ, SLURM_CONF=conf, PYTHONPATH=ROOT, PDEM_CMD=f"{sys.executable} -m pdem.cli",
               PDEM_SRUN_ARGS="--mpi=pmix", PDEM_NO_MODULES="1",
               PATH=os.path.dirname(sys.executable) + os.pathsep + os.environ["PATH"])
    yield env
    if not was_up:  # stop only the daemons this fixture started
        subprocess.run(["bash", os.path.join(ROOT, "scripts", "slurm-local.sh"), "stop"], env=setup, timeout=60)


def sh(env, *cmd, cwd=None, timeout=120):
    r = subprocess.run(list(cmd), capture_output=True, text=True, env=env, cwd=cwd, timeout=timeout)
    assert r.returncode == 0, f"{' '.join(cmd)}: {r.stdout}{r.stderr}"
    return r.stdout


def queue(env) -> list[str]:
    """Job ids with their state, e.g. ['7 RUNNING']."""
    return sh(env, "squeue", "-h", "-o", "%i %T").split("\n")[:-1]


def wait_until_empty(env, timeout):
    t0 = time.time()
    while queue(env):
        assert time.time() - t0 < timeout, f"still queued after {timeout} s: {queue(env)}"
        time.sleep(1)


def wait_running(env, timeout=120) -> str:
    t0 = time.time()
    while True:
        running = [q.split()[0] for q in queue(env) if q.endswith("RUNNING")]
        if running:
            return running[0]
        assert time.time() - t0 < timeout, f"no job running after {timeout} s: {queue(env)}"
        time.sleep(0.5)


def test_production_chain_through_two_signals_is_bitwise(slurm, tmp_path):
    """The first job gets SLURM's own time-limit signal (--time=1 --signal=B:USR1@50), the
    second one sent as SLURM sends it (scancel --signal=USR1 --batch); the third finishes."""
    script = os.path.join(ROOT, "jobs", "slurm", "production.sbatch")
    t0 = time.perf_counter()
    first = sh(slurm, "sbatch", "--parsable", "-n", "2", "--time=1", "--signal=B:USR1@50", script, JOB, "chain",
               *SLOW, cwd=tmp_path).strip()
    ref = subprocess.Popen([sys.executable, "-m", "pdem.cli", "run", JOB, "--out", "ref", "--quiet", *SLOW],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=slurm, cwd=tmp_path)
    t = time.time()
    while first in [q.split()[0] for q in queue(slurm)]:  # the time-limit signal, then the resubmission
        assert time.time() - t < 180
        time.sleep(1)
    second = wait_running(slurm)
    assert second != first
    time.sleep(6)
    sh(slurm, "scancel", "--signal=USR1", "--batch", second)
    wait_until_empty(slurm, 600)
    _, err = ref.communicate(timeout=600)
    assert ref.returncode == 0, err
    logs = sorted(p for p in os.listdir(tmp_path) if p.startswith("pdem-") and p.endswith(".out"))
    text = "".join(open(tmp_path / p).read() for p in logs)
    assert len(logs) == 3 and text.count("got SIGUSR1") == 2 and text.count("resubmitting") == 2, text
    assert "run complete: chain" in text
    a = json.load(open(tmp_path / "ref" / "summary.json"))
    b = json.load(open(tmp_path / "chain" / "summary.json"))
    assert b["stop_reason"] == "softened" and b["n_ranks"] == 2 and b["restarted_from_step"] > 0
    assert a["state_sha256"] == b["state_sha256"] and a["steps"] == b["steps"]
    print(f"production chain of 3 jobs on 2 ranks: {time.perf_counter() - t0:.0f} s")


@pytest.mark.parametrize("study", ["strong", "weak"])
def test_scaling_scripts_on_one_and_two_ranks(slurm, tmp_path, study):
    # submitted from a copy of the checkout: the studies write into its scaling/results/
    for part in ("pdem", "scaling", "jobs"):
        shutil.copytree(os.path.join(ROOT, part), tmp_path / part,
                        ignore=shutil.ignore_patterns("__pycache__", "results"))
    env = dict(slurm, PYTHONPATH=str(tmp_path), PDEM_SIZES="2000", PDEM_REPEATS="1")
    script = os.path.join(ROOT, "jobs", "slurm", f"{study}.sbatch")
    for n, ranks in (("1", [1]), ("2", [1, 2])):  # rank counts 1, 2, 4, ... up to the job's task count
        sh(env, "sbatch", "-n", n, script, cwd=tmp_path)
        wait_until_empty(env, 300)
        with open(tmp_path / "scaling" / "results" / f"{study}-bonded-2000.json") as fh:
            rows = json.load(fh)["rows"]
        assert [r["ranks"] for r in rows] == ranks, rows
        assert all(r["time_per_step_s"] > 0 for r in rows)


def test_sweep_array_gives_the_local_table(slurm, tmp_path):
    (tmp_path / "sweep.toml").write_text(SWEEP)
    local = subprocess.run([sys.executable, "-m", "pdem.cli", "sweep", "sweep.toml", "--out", "local"],
                           capture_output=True, text=True, env=slurm, cwd=tmp_path, timeout=600)
    assert local.returncode == 0, local.stdout + local.stderr
    out = sh(slurm, sys.executable, "-m", "pdem.cli", "sweep", "sweep.toml", "--out", "arr", "--slurm", "--ranks",
             "2", cwd=tmp_path)
    assert "sbatch arr/sweep.sbatch" in out
    sh(slurm, "sbatch", "arr/sweep.sbatch", cwd=tmp_path)
    wait_until_empty(slurm, 600)
    sh(slurm, sys.executable, "-m", "pdem.cli", "sweep", "sweep.toml", "--out", "arr", "--collect", cwd=tmp_path)
    from pdem import api
    a, b = api.read_sweep(str(tmp_path / "local")), api.read_sweep(str(tmp_path / "arr"))
    assert b.column("status") == ["done"] * 6, [r.get("error") for r in b.rows]
    for col in ("name", "material.cohesion", "specimen.seed", "state_sha256", "steps", "peak_stress_Pa",
                "cracked_interfaces"):
        assert a.column(col) == b.column(col), col
    ranks = {json.load(open(os.path.join(d, "summary.json")))["n_ranks"] for d in b.dirs()}
    assert ranks == {2}
