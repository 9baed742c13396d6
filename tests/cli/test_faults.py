"""Faults, end to end: kills, signals, read-only and full disks, bad checkpoints, and a soak
of forced restarts. Real `pdem` processes (and `mpirun`), each with a bounded timeout.

Every test that resumes a run checks that it ends bitwise where an uninterrupted run ends
(`state_sha256`, the history and the crack events).
"""

import contextlib
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from pdem.io.checkpoint import FORMAT, read_checkpoint
from test_cli import JOB, ROOT, SMALL, _mpirun, pdem

ENV = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
PDEM = [sys.executable, "-m", "pdem.cli"]
SLOW = SMALL + ["--set", "loading.strain_rate=0.05"]  # about four times the steps: time to hit it


def start(args, ranks=0, env=None, **kw):
    """`pdem ARGS` in the background (under `mpirun -n RANKS` if RANKS)."""
    cmd = (_mpirun(ranks) if ranks else []) + PDEM + list(args)
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(ENV, **(env or {})), cwd=ROOT, **kw)


def wait_for(cond, timeout, what):
    t0 = time.time()
    while not cond():
        if time.time() - t0 > timeout:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.05)


def finish(proc, timeout=120):
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise
    return proc.returncode, out, err


def checkpoint_step(path):
    """The step of a checkpoint, or -1 while there is none (a complete file is renamed into place)."""
    try:
        with h5py.File(path, "r") as h5:
            return int(h5.attrs["step_count"])
    except (OSError, KeyError):
        return -1


def rank_pids(launcher_pid, n, timeout=60):
    """{rank: pid} of the ranks an mpirun started (its children, by OMPI_COMM_WORLD_RANK)."""
    found = {}

    def look():
        with open(f"/proc/{launcher_pid}/task/{launcher_pid}/children") as fh:
            for pid in map(int, fh.read().split()):
                try:
                    env = open(f"/proc/{pid}/environ", "rb").read().split(b"\0")
                except OSError:
                    continue
                for item in env:
                    if item.startswith(b"OMPI_COMM_WORLD_RANK="):
                        found[int(item.split(b"=")[1])] = pid
        return len(found) == n

    wait_for(look, timeout, f"{n} ranks under mpirun")
    return found


def summary(out):
    with open(os.path.join(out, "summary.json")) as fh:
        return json.load(fh)


def parts(out):
    return sorted(f for f in os.listdir(out) if ".part" in f)


def assert_same_run(ref, out):
    """Bitwise the same final state, history and crack events as the uninterrupted run."""
    a, b = summary(ref), summary(out)
    assert b["stop_reason"] == a["stop_reason"] and b["steps"] == a["steps"]
    assert b["state_sha256"] == a["state_sha256"]
    with h5py.File(os.path.join(ref, "results.h5")) as h1, h5py.File(os.path.join(out, "results.h5")) as h2:
        for group in ("history", "events"):
            assert sorted(h1[group]) == sorted(h2[group])
            for name in h1[group]:
                assert np.array_equal(h1[group][name][()], h2[group][name][()]), (group, name)
    assert parts(out) == []


@pytest.fixture(scope="module")
def ref(tmp_path_factory):
    """The small job, uninterrupted, on one rank."""
    out = str(tmp_path_factory.mktemp("ref") / "out")
    r = pdem("run", JOB, "--out", out, "--quiet", *SMALL)
    assert r.returncode == 0, r.stderr
    return out


@contextlib.contextmanager
def tmpfs(path, size, options=""):
    """A small tmpfs at ``path`` (root only; skips where mounting is not allowed)."""
    os.makedirs(path, exist_ok=True)
    opts = f"size={size}" + (f",{options}" if options else "")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(path)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield str(path)
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


def can_mount():
    return os.geteuid() == 0 and shutil.which("mount") is not None


# ---------------------------------------------------------------------------- kills


def test_kill_9_of_one_rank_ends_the_job(tmp_path):
    """SIGKILL of rank 1 of a 2-rank run: the whole job ends within seconds, non-zero, and
    mpirun says which rank died and how."""
    out = tmp_path / "k"
    proc = start(["run", JOB, "--out", str(out), "--quiet", *SLOW], ranks=2)
    try:
        wait_for(lambda: (out / "results.h5.part").exists(), 120, "the run to start")
        pids = rank_pids(proc.pid, 2)
        time.sleep(0.5)
        t0 = time.time()
        os.kill(pids[1], signal.SIGKILL)
        rc, _, err = finish(proc, timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert time.time() - t0 < 60
    assert rc != 0
    assert "rank 1" in err and ("signal 9" in err or "Killed" in err), err
    assert not (out / "results.h5").exists()  # a killed run leaves no result that looks complete


def test_kill_9_inside_a_checkpoint_write_keeps_the_previous_one(ref, tmp_path):
    """The test hook holds rank 0 between the complete checkpoint.h5.part and its rename;
    SIGKILL there: checkpoint.h5 is the previous one, it reads, and the run resumes from it
    to the uninterrupted result."""
    out = tmp_path / "ck"
    proc = start(["run", JOB, "--out", str(out), "--quiet", *SMALL, "--set", "output.checkpoint_every=2000"],
                 env={"PDEM_TEST_PAUSE_IN_CHECKPOINT": "3"})
    try:
        # the second write's checkpoint.h5.part, complete (closed: readable), before its rename
        wait_for(lambda: (out / "checkpoint.h5").exists() and checkpoint_step(out / "checkpoint.h5.part") == 4000,
                 120, "the second checkpoint write")
        proc.kill()
        finish(proc, timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert checkpoint_step(out / "checkpoint.h5.part") == 4000  # the write that was killed
    ck = read_checkpoint(str(out / "checkpoint.h5"))
    assert int(ck["attrs"]["step_count"]) == 2000
    r = pdem("resume", str(out), "--quiet", timeout=300)
    assert r.returncode == 0, r.stderr
    assert summary(out)["restarted_from_step"] == 2000
    assert_same_run(ref, str(out))


def test_kill_9_at_random_moments_then_resume(ref, tmp_path):
    """Checkpoints every 100 steps and SIGKILL at three random moments (each resuming the
    last): checkpoint.h5 always reads, and the run still ends bitwise as the uninterrupted one."""
    out = tmp_path / "rnd"
    rng = random.Random(7)
    args = ["run", JOB, "--out", str(out), "--quiet", *SMALL, "--set", "output.checkpoint_every=100"]
    steps = []
    for attempt in range(3):
        proc = start(args)
        try:
            t_start = time.time()
            wait_for(lambda: checkpoint_step(out / "checkpoint.h5") >= (steps[-1] if steps else 0) + 100
                     and os.path.getmtime(out / "checkpoint.h5") > t_start, 120, "a new checkpoint")
            time.sleep(rng.uniform(0.0, 1.0))
            proc.kill()
            finish(proc, timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
        ck = read_checkpoint(str(out / "checkpoint.h5"))
        steps.append(int(ck["attrs"]["step_count"]))
        args = ["resume", str(out), "--quiet"]
    assert steps == sorted(steps) and steps[0] >= 100
    r = pdem("resume", str(out), "--quiet", timeout=300)
    assert r.returncode == 0, r.stderr
    assert summary(out)["restarted_from_step"] >= steps[-1]
    assert_same_run(ref, str(out))


# ---------------------------------------------------------------------------- signals


def test_sigint_stops_with_a_checkpoint_and_resumes_exactly(ref, tmp_path):
    """Ctrl-C (SIGINT) is handled as SIGTERM: exit 0 with results and a checkpoint; the
    resumed run ends bitwise as the uninterrupted one."""
    out = tmp_path / "int"
    proc = start(["run", JOB, "--out", str(out), "--quiet", *SMALL])
    try:
        wait_for(lambda: (out / "results.h5.part").exists(), 120, "the run to start")
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        rc, _, err = finish(proc, timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert rc == 0, err
    assert "interrupted" in err and "Traceback" not in err
    s = summary(out)
    assert s["stop_reason"] == "signal" and 0 < s["steps"] < summary(ref)["steps"]
    assert (out / "results.h5").exists() and parts(out) == []
    assert int(read_checkpoint(str(out / "checkpoint.h5"))["attrs"]["step_count"]) == s["steps"]
    r = pdem("resume", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    assert summary(out)["restarted_from_step"] == s["steps"]
    assert_same_run(ref, str(out))


def test_second_sigint_stops_at_once(tmp_path):
    """Two Ctrl-C: the run stops at once (status 130) and leaves no half-written file, or,
    if the first stop was already complete, a complete result."""
    out = tmp_path / "int2"
    proc = start(["run", JOB, "--out", str(out), "--quiet", *SLOW])
    try:
        wait_for(lambda: (out / "results.h5.part").exists(), 120, "the run to start")
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        time.sleep(0.002)
        proc.send_signal(signal.SIGINT)
        rc, _, err = finish(proc, timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert rc in (0, 130), err
    assert parts(out) == []
    if rc == 130:
        assert "interrupted at once" in err
        assert summary(out)["stop_reason"] in ("error", "signal")
    else:
        assert summary(out)["stop_reason"] == "signal" and (out / "results.h5").exists()


# ---------------------------------------------------------------------------- the output folder


@pytest.mark.parametrize("sub", ["", "new"])
def test_read_only_output_folder_is_refused_before_the_run(tmp_path, sub):
    """A folder that cannot be written: one line, exit 2, nothing run."""
    if can_mount():
        ctx = tmpfs(tmp_path / "ro", "1m", "ro")
    elif os.geteuid() != 0:
        (tmp_path / "ro").mkdir()
        os.chmod(tmp_path / "ro", 0o555)
        ctx = contextlib.nullcontext(str(tmp_path / "ro"))
    else:
        pytest.skip("root without mount: no read-only folder to test with")
    with ctx as ro:
        out = os.path.join(ro, sub) if sub else ro
        t0 = time.time()
        r = pdem("run", JOB, "--out", out, "--quiet", *SMALL, timeout=120)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2, r.stderr
        assert len(lines) == 1 and out in lines[0], lines
        assert "not writable" in lines[0] or "cannot create" in lines[0], lines
        assert "Read-only" in lines[0] or "ermission" in lines[0], lines
        assert time.time() - t0 < 60


def test_too_little_free_space_is_refused_before_the_run(tmp_path):
    """Less free space than a few frames and checkpoints of the specimen: one line, exit 2."""
    if not can_mount():
        pytest.skip("needs root to mount a small tmpfs")
    with tmpfs(tmp_path / "tiny", "64k") as disk:
        r = pdem("run", JOB, "--out", disk, "--quiet", *SMALL, timeout=120)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2, r.stderr
        assert len(lines) == 1 and "free" in lines[0] and "needs at least" in lines[0], lines
        assert os.listdir(disk) == []


@contextlib.contextmanager
def small_disk(tmp_path):
    """(folder, grow): a 1.2 MB tmpfs, which the small job fills; ``grow()`` gives room.
    (A file size limit, RLIMIT_FSIZE, is no substitute: it breaks MPI_Init's shared memory.)"""
    if not can_mount():
        pytest.skip("needs root to mount a small tmpfs")
    with tmpfs(tmp_path / "disk", "1200k") as disk:
        def grow():
            subprocess.run(["mount", "-o", "remount,size=50m", disk], check=True)
        yield disk, grow


@pytest.mark.parametrize("every, ranks", [(500, 0), (4000, 0), (500, 2), (4000, 2)],
                         ids=["checkpoint", "results", "checkpoint-2-ranks", "results-2-ranks"])
def test_full_disk_ends_the_run_with_the_last_checkpoint_intact(ref, tmp_path, every, ranks):
    """The disk fills during the run (in the checkpoint or in results.h5): one line, exit 3,
    no half-written file, the last checkpoint reads, and resumes once there is room."""
    with small_disk(tmp_path) as (disk, grow):
        out = os.path.join(disk, "o")
        proc = start(["run", JOB, "--out", out, "--quiet", *SMALL, "--set", f"output.checkpoint_every={every}"],
                     ranks=ranks)
        rc, _, err = finish(proc, timeout=300)
        assert rc == 3, err
        if ranks:  # rank 0's line, then Open MPI's note on MPI_ABORT
            mine = [ln for ln in err.splitlines() if ln.startswith("pdem:")]
            assert mine and mine[0].startswith("pdem: error: rank 0: disk full: cannot write "), err
        else:
            lines = err.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith(f"pdem: error: disk full: cannot write {out}/"), lines
        assert parts(out) == [] and not os.path.exists(os.path.join(out, "results.h5"))
        s = summary(out)
        assert s["stop_reason"] == "error" and s["error"].startswith("disk full") and s["results"] is None
        ck = read_checkpoint(os.path.join(out, "checkpoint.h5"))
        assert 0 < int(ck["attrs"]["step_count"]) <= s["steps"]
        grow()
        r = pdem("resume", out, "--quiet")
        assert r.returncode == 0, r.stderr
        assert summary(out)["restarted_from_step"] == int(ck["attrs"]["step_count"])
        assert_same_run(ref, out)


# ---------------------------------------------------------------------------- checkpoints


@pytest.fixture(scope="module")
def short_checkpoint(tmp_path_factory):
    out = tmp_path_factory.mktemp("short") / "out"
    r = pdem("run", JOB, "--out", str(out), "--quiet", *SMALL, "--set", "solver.max_steps=2000")
    assert r.returncode == 0, r.stderr
    return out / "checkpoint.h5"


def _set_attr(key, value):
    def change(path):
        with h5py.File(path, "r+") as h5:
            h5.attrs[key] = value
    return change


def _truncate(path):
    data = open(path, "rb").read()
    open(path, "wb").write(data[: len(data) // 2])


def _scribble(path):
    data = bytearray(open(path, "rb").read())
    k = int(0.6 * len(data))
    data[k:k + 4096] = random.Random(3).randbytes(4096)
    open(path, "wb").write(bytes(data))


def _random_file(path):
    open(path, "wb").write(random.Random(4).randbytes(200_000))


def _nudge_a_value(path):  # a valid HDF5 file with one number changed
    with h5py.File(path, "r+") as h5:
        h5["blocks"]["position"][0, 0] += 1e-9


@pytest.mark.parametrize("spoil, expect", [
    (_set_attr("pdem_version", "0.0.0-other"), "written by pdem 0.0.0-other, this is pdem"),
    (_set_attr("format", 1), f"checkpoint.h5: format 1, this pdem reads format {FORMAT}"),
    (_truncate, "not a readable checkpoint"),
    (_scribble, ("corrupted checkpoint", "not a readable checkpoint")),
    (_random_file, "not a readable checkpoint"),
    (_nudge_a_value, "corrupted checkpoint"),
], ids=["other-version", "other-format", "truncated", "scribbled", "random-bytes", "one-value-changed"])
def test_foreign_or_corrupted_checkpoint_is_refused(short_checkpoint, tmp_path, spoil, expect):
    d = tmp_path / "d"
    d.mkdir()
    shutil.copy(short_checkpoint, d / "checkpoint.h5")
    spoil(str(d / "checkpoint.h5"))
    for cmd in (["resume", str(d), "--quiet"],
                ["run", JOB, "--restart", str(d / "checkpoint.h5"), "--out", str(tmp_path / "x"), "--quiet", *SMALL]):
        r = pdem(*cmd, timeout=120)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2, (cmd, r.stderr)
        assert len(lines) == 1 and str(d / "checkpoint.h5") in lines[0], lines
        assert any(e in lines[0] for e in ((expect,) if isinstance(expect, str) else expect)), lines
    assert sorted(os.listdir(d)) == ["checkpoint.h5"] and not (tmp_path / "x" / "results.h5").exists()


# ---------------------------------------------------------------------------- files on error paths


BOOM = (
    "import sys\n"
    "import pdem.run.simulation as s\n"
    "orig = s.Simulation.step\n"
    "def step(self, tally=True):\n"
    "    if self.rank == self.size - 1 and self.step_count == 3000:\n"
    "        raise RuntimeError('disk on fire')\n"
    "    orig(self, tally)\n"
    "s.Simulation.step = step\n"
    "from pdem.cli import main\n"
    "sys.exit(main(sys.argv[1:]))\n")


@pytest.mark.parametrize("ranks", [0, 2])
def test_internal_error_leaves_no_half_written_file_and_a_summary(tmp_path, ranks):
    """An exception inside the run (on the last rank): no results.h5(.part) is left, the
    last checkpoint stays, and summary.json says what happened."""
    script = tmp_path / "boom.py"
    script.write_text(BOOM)
    out = tmp_path / "x"
    cmd = (_mpirun(ranks) if ranks else []) + [sys.executable, str(script), "run", JOB, "--out",
                                                                str(out), "--quiet", *SMALL,
                                                                "--set", "output.checkpoint_every=1000"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=180, env=ENV, cwd=ROOT)
    assert r.returncode != 0 and "disk on fire" in r.stderr
    assert parts(out) == [] and not (out / "results.h5").exists()
    s = summary(out)
    assert s["stop_reason"] == "error" and "internal error: RuntimeError: disk on fire" in s["error"]
    assert s["checkpoint"] == "checkpoint.h5" and s["steps"] == 3000
    assert int(read_checkpoint(str(out / "checkpoint.h5"))["attrs"]["step_count"]) == 3000


def test_files_are_closed_after_an_error_in_process(tmp_path, monkeypatch):
    """The same through the Python API: after the exception no file of the output folder is
    still open in this process."""
    from pdem import api
    import pdem.run.simulation as sim_mod
    orig = sim_mod.Simulation.step

    def step(self, tally=True):
        if self.step_count == 500:
            raise RuntimeError("disk on fire")
        orig(self, tally)

    monkeypatch.setattr(sim_mod.Simulation, "step", step)
    job = api.load_job(JOB, overrides=[a for a in SMALL if a != "--set"])
    out = tmp_path / "api"
    with pytest.raises(RuntimeError, match="disk on fire"):
        api.run(job, out_dir=str(out))
    open_files = [os.path.realpath(os.path.join("/proc/self/fd", fd)) for fd in os.listdir("/proc/self/fd")]
    assert not [f for f in open_files if f.startswith(str(out))]
    assert parts(out) == [] and not (out / "results.h5").exists()
    assert summary(out)["stop_reason"] == "error"


# ---------------------------------------------------------------------------- soak


def test_soak_forced_restarts_alternating_ranks_end_bitwise_equal(ref, tmp_path):
    """Through complete failure with checkpoints every 500 steps and four forced stops
    (SIGTERM to each rank, or SIGUSR1 to mpirun, which forwards it), resuming alternately
    on 2 and 1 ranks: the same final state, history and events as the uninterrupted run."""
    out = tmp_path / "soak"
    total = summary(ref)["steps"]
    args = ["run", JOB, "--out", str(out), "--quiet", *SMALL, "--set", "output.checkpoint_every=500"]
    ranks = [2, 1, 2, 1]
    stops = []
    for i, n in enumerate(ranks):
        target = (i + 1) * total // (len(ranks) + 1)  # spread over loading, peak and softening
        proc = start(args, ranks=n if n > 1 else 0)
        try:
            wait_for(lambda: checkpoint_step(out / "checkpoint.h5") >= target, 300, f"step {target}")
            if n == 1:
                proc.send_signal(signal.SIGTERM)
            elif i == 0:
                for pid in rank_pids(proc.pid, n).values():  # what a batch scheduler does
                    os.kill(pid, signal.SIGTERM)
            else:
                proc.send_signal(signal.SIGUSR1)
            rc, _, err = finish(proc, timeout=300)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert rc == 0, err
        s = summary(out)
        assert s["stop_reason"] == "signal" and s["n_ranks"] == n, s
        assert s["steps"] >= target and (not stops or s["restarted_from_step"] == stops[-1])
        stops.append(s["steps"])
        args = ["resume", str(out), "--quiet"]
    r = subprocess.run(_mpirun(2) + PDEM + args, capture_output=True, text=True, timeout=300,
                       env=ENV, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    s = summary(out)
    assert s["restarted_from_step"] == stops[-1] and s["n_ranks"] == 2
    assert_same_run(ref, str(out))
    with h5py.File(out / "results.h5") as h5:  # the frames of every segment are carried over
        steps = [int(h5["frames"][k].attrs["step"]) for k in sorted(h5["frames"])]
    assert steps[0] == 0 and steps == sorted(steps) and all(t in steps for t in stops)
