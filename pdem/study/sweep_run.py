"""Running the points of a sweep (`pdem.study.sweep`): J at a time, each a ``pdem run`` (or
``pdem resume``) subprocess on P ranks through the user's MPI launcher, with a progress
line per point; and the SLURM job-array script that runs one point per array task.

The sweep process forwards SIGTERM, SIGUSR1 and SIGINT to its running points as SIGUSR1
(pdem then writes a checkpoint and stops; mpirun and srun pass SIGUSR1 on to every rank)
and starts no new point; on Linux a point also gets SIGUSR1 if the sweep process dies
(kill -9). The next ``pdem sweep`` skips the finished points and resumes the stopped ones.
"""

from __future__ import annotations

import os
import shlex
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

from ..errors import InputError
from ..io import outdir
from .sweep import (FINISHED, JOB_FILE, LOG, STAMP, Point, Sweep, SweepTable, collect, job_text, point_state,
                    read_json, write_json)

PDEM_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _parent_death_signal():
    """A function for the child between fork and exec that asks Linux to send it SIGUSR1
    when the sweep dies (prctl PR_SET_PDEATHSIG), or None. libc is loaded here, in the
    parent: the child only makes the call."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        import ctypes
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    return lambda: prctl(1, int(signal.SIGUSR1))


def point_command(out: str, point: Point, state: str, ranks: int, mpirun: str) -> list:
    """The command that runs (state 'run') or resumes (state 'resume') a point."""
    folder = os.path.join(out, point.name)
    pdem = [sys.executable, "-m", "pdem.cli"]
    if state == "resume":
        pdem += ["resume", folder, "--quiet"]
    else:
        pdem += ["run", os.path.join(folder, JOB_FILE), "--out", folder, "--overwrite", "--quiet"]
    return (shlex.split(mpirun) + ["-n", str(ranks)] if ranks > 1 else []) + pdem


def _error_of(folder: str, rc: int) -> str:
    """The error of a failed point: summary.json's, else pdem's error lines in the log, else the status."""
    err = read_json(os.path.join(folder, outdir.SUMMARY)).get("error")
    if err:
        return err
    try:
        with open(os.path.join(folder, LOG), errors="replace") as fh:
            lines = [ln.strip() for ln in fh if ln.startswith("pdem: error:")]
    except OSError:
        lines = []
    if lines:
        return "; ".join(ln[len("pdem: error:"):].strip() for ln in lines[-3:])
    return f"exit status {rc}" if rc >= 0 else f"killed by signal {-rc}"


class Runner:
    """Runs the points of ``sweep`` into ``out``; `run` returns the table."""

    def __init__(self, sweep: Sweep, out: str, parallel: int = 1, ranks: int = 1, mpirun: str = "mpirun",
                 log=print):
        self.sweep, self.out, self.parallel, self.ranks, self.mpirun = sweep, out, max(1, parallel), ranks, mpirun
        self.log = log
        self.lock = threading.Lock()
        self.running: dict = {}  # name -> Popen
        self.stop = False
        self.status: dict = {}   # name -> done / failed / stopped / running / pending
        self.walls: list = []
        self.keep_table = True      # keep DIR/sweep.csv current (not in a one-point array task)
        self.t0 = time.perf_counter()
        self.preexec = _parent_death_signal()

    # ------------------------------------------------------------ one point
    def run_point(self, point: Point, state: str) -> str:
        folder = os.path.join(self.out, point.name)
        with self.lock:
            if self.stop:
                self.status[point.name] = "pending"
                return "pending"
            self.status[point.name] = "running"
        os.makedirs(folder, exist_ok=True)
        if state == "run":  # a fresh start: no checkpoint of another job may be resumed later
            for f in (outdir.CHECKPOINT, outdir.SUMMARY):
                if os.path.exists(os.path.join(folder, f)):
                    os.remove(os.path.join(folder, f))
        with open(os.path.join(folder, JOB_FILE), "w") as fh:
            fh.write(job_text(point))
        stamp = {"name": point.name, "values": point.values, "effective": point.effective, "status": "running"}
        write_json(os.path.join(folder, STAMP), stamp)
        cmd = point_command(self.out, point, state, self.ranks, self.mpirun)
        env = dict(os.environ, PYTHONPATH=PDEM_ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
        t = time.perf_counter()
        with open(os.path.join(folder, LOG), "a") as logf:
            logf.write(f"$ {shlex.join(cmd)}\n")
            logf.flush()
            proc = subprocess.Popen(cmd, stdout=logf, stderr=subprocess.STDOUT, env=env,
                                    preexec_fn=self.preexec)  # noqa: PLW1509 - one C call, no lock
            stamp["pid"] = proc.pid  # a later sweep waits for it (see `wait_for_previous`)
            write_json(os.path.join(folder, STAMP), stamp)
            with self.lock:
                self.running[point.name] = proc
                if self.stop:  # a signal came while it started
                    proc.send_signal(signal.SIGUSR1)
            rc = proc.wait()
        wall = time.perf_counter() - t
        summary = read_json(os.path.join(folder, outdir.SUMMARY))
        reason = summary.get("stop_reason")
        if rc == 0 and reason in FINISHED:
            status = "done"
        elif (rc == 0 and reason == "signal") or (rc < 0 and self.stop):
            status = "stopped"  # rc < 0: signalled before pdem could take the signal (no checkpoint)
        else:
            status = "failed"
        stamp.pop("pid", None)
        stamp.update(status=status, wall_s=wall, returncode=rc, command=cmd,
                     error=_error_of(folder, rc) if status == "failed" else "")
        write_json(os.path.join(folder, STAMP), stamp)
        with self.lock:
            self.running.pop(point.name, None)
            self.status[point.name] = status
            if status == "done":
                self.walls.append(wall)
            if self.keep_table:
                collect(self.out, self.sweep)
            self.progress(point, status, wall, summary, stamp["error"])
        return status

    def progress(self, point, status, wall, summary, error):
        st = list(self.status.values())
        n, done, failed, running = len(self.sweep.points), st.count("done"), st.count("failed"), st.count("running")
        left = n - done - failed - running
        eta = ""
        if self.walls and (left or running) and self.keep_table:  # (not in a one-point array task)
            mean = sum(self.walls) / len(self.walls)
            eta = f", about {_duration(mean * (left + running / 2) / self.parallel)} left"
        what = {"done": f"done in {wall:.1f} s (peak {summary.get('peak_stress_Pa', 0) / 1e6:.3g} MPa, "
                        f"{summary.get('cracked_interfaces', 0)} cracks)",
                "stopped": f"stopped with a checkpoint after {wall:.1f} s (resumes on the next pdem sweep)",
                "failed": f"FAILED after {wall:.1f} s: {error}"}.get(status, status)
        self.log(f"[sweep] {point.name}: {what} | {done}/{n} done, {running} running, {failed} failed{eta}")

    # ------------------------------------------------------------ all points
    def _signal(self, signum, frame):
        with self.lock:
            first = not self.stop
            self.stop = True
            procs = list(self.running.values())
        for p in procs:
            try:
                p.send_signal(signal.SIGUSR1)
            except OSError:
                pass
        if first:
            self.log(f"[sweep] {signal.Signals(signum).name}: the running points checkpoint and stop; "
                     "no new point starts (run the same pdem sweep again to go on)")

    def wait_for_previous(self, points, timeout: float = 300.0):
        """Points left 'running' by a sweep that was killed: wait until their processes
        (which got SIGUSR1 and write a checkpoint) are gone."""
        t0 = time.perf_counter()
        for p in points:
            pid = read_json(os.path.join(self.out, p.name, STAMP)).get("pid")
            told = False
            while pid and _alive(pid):
                if not told:
                    self.log(f"[sweep] {p.name}: waiting for its earlier process (pid {pid}) to stop")
                    told = True
                if time.perf_counter() - t0 > timeout:
                    raise InputError(f"{os.path.join(self.out, p.name)}: still being run by process {pid} "
                                     "(another pdem sweep into the same folder?)")
                time.sleep(0.2)

    def run(self, only=None) -> SweepTable:
        os.makedirs(self.out, exist_ok=True)
        points = self.sweep.points if only is None else [self.sweep.points[only]]
        self.wait_for_previous(points)
        self.keep_table = only is None
        todo = []
        for p in self.sweep.points:
            state = point_state(self.out, p)
            self.status[p.name] = "done" if state == "done" else "pending"
            if p in points and state != "done":
                todo.append((p, state))
        if self.keep_table:
            collect(self.out, self.sweep)
        skipped = sum(1 for p in points if self.status[p.name] == "done")
        resumed = sum(1 for _, s in todo if s == "resume")
        self.log(f"[sweep] {len(self.sweep.points)} points into {self.out}: {len(todo)} to run "
                 f"({resumed} from a checkpoint), {skipped} already done; {self.parallel} at a time on "
                 f"{self.ranks} rank{'s' if self.ranks > 1 else ''} each")
        old = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGUSR1, signal.SIGINT):
                old[sig] = signal.signal(sig, self._signal)
        try:
            with ThreadPoolExecutor(max_workers=self.parallel) as pool:
                futs = [pool.submit(self.run_point, p, s) for p, s in todo]
                while not all(f.done() for f in futs):
                    time.sleep(0.2)  # the main thread stays free for the signal handler
                for f in futs:
                    f.result()
        finally:
            for sig, h in old.items():
                signal.signal(sig, h)
        if not self.keep_table:
            return SweepTable(self.out, self.sweep.keys, [{"name": p.name, "status": self.status[p.name]}
                                                          for p in points])
        table = collect(self.out, self.sweep)
        st = table.column("status")
        self.log(f"[sweep] {st.count('done')}/{len(st)} done, {st.count('failed')} failed, "
                 f"{len(st) - st.count('done') - st.count('failed')} not finished; "
                 f"{_duration(time.perf_counter() - self.t0)}; table in {os.path.join(self.out, 'sweep.csv')}")
        return table


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a zombie (an exited child of a still-running parent) counts as gone
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[-1].split()[0] != "Z"
    except OSError:
        return True


def _duration(s: float) -> str:
    return f"{s:.0f} s" if s < 120 else f"{s / 60:.0f} min"


def dry_run(sweep: Sweep, out: str, ranks: int, mpirun: str, log=print) -> int:
    """Print every point, what it needs and its command; run nothing, write nothing."""
    for p in sweep.points:
        state = point_state(out, p) if os.path.isdir(out) else "run"
        cmd = point_command(out, p, state, ranks, mpirun) if state != "done" else []
        log(f"[sweep] {p.index:3d} {p.name}: {state}" + (f": {shlex.join(cmd)}" if cmd else ""))
    return len(sweep.points)
