"""Cost of writing checkpoint.h5 and of restarting from it: wall time and peak memory per rank.

    python scaling/checkpoint.py --blocks 200000 --ranks 1 2 [--repeats 1] [--out FILE]
        [--pythonpath OTHER_CHECKOUT --label before]

For each rank count P, two `mpirun -n P` processes (the launcher of `scaling.study`):

- ``write``: builds the prism of `scaling.steps` with N blocks, takes a few steps, resets
  each rank's peak RSS (``/proc/self/clear_refs``), then times `write_checkpoint` between
  barriers; it reports the seconds, each rank's RSS before and its peak (VmHWM) during the
  write, and the file's size;
- ``restart``: restarts from that checkpoint as `pdem resume` does, up to the first step:
  reads what it needs, restores the state on P strips, builds the candidate list (no
  results.h5). It reports the seconds (from before the read to the Simulation ready, and
  of the read alone: for an older checkout, reading the file and building the specimen),
  each rank's RSS after the imports and its peak RSS (VmHWM) for the whole process.

The script also runs against an older checkout (``--pythonpath``: its pdem and scaling
packages are imported; the script itself is this file), whose restart reads the whole
checkpoint on every rank and builds the specimen again, so that before and after are
measured by the same code. One JSON object per rank count on stdout, and all of them in
``--out`` (scaling/results/checkpoint-<N>-<label>.json by default).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def status_kb(key: str) -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1])
    return 0


def reset_peak():
    """Reset VmHWM to the current RSS (Linux >= 4.0)."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
    except OSError:
        pass


def mb(kb: int) -> float:
    return round(kb / 1024.0, 1)


def phase_write(a):
    from mpi4py import MPI
    from scaling.steps import make_job
    from pdem.io.checkpoint_write import write_checkpoint
    from pdem.run.simulation import Simulation
    comm = MPI.COMM_WORLD
    sim = Simulation(make_job(a.blocks, ["parallel.rebalance_threshold=0"]), comm=comm)
    for _ in range(a.steps):
        sim.step(tally=False)
    path = os.path.join(a.dir, "checkpoint.h5")
    comm.Barrier()
    rss = status_kb("VmRSS")
    reset_peak()
    t0 = time.perf_counter()
    write_checkpoint(sim.snapshot(), path)
    comm.Barrier()
    dt = time.perf_counter() - t0
    peak = status_kb("VmHWM")
    rows = comm.gather((mb(rss), mb(peak)))
    if comm.rank == 0:
        print(json.dumps({"phase": "write", "seconds": dt, "rss_before_mb_per_rank": [r[0] for r in rows],
                          "peak_rss_mb_per_rank": [r[1] for r in rows], "file_bytes": os.path.getsize(path)}))


def phase_restart(a):
    from mpi4py import MPI
    from scaling.steps import make_job
    from pdem.io import checkpoint as ck_mod
    from pdem.run.simulation import Simulation
    comm = MPI.COMM_WORLD
    job = make_job(a.blocks, ["parallel.rebalance_threshold=0"])
    path = os.path.join(a.dir, "checkpoint.h5")
    comm.Barrier()
    base = status_kb("VmRSS")
    t0 = time.perf_counter()
    try:  # this checkout: every rank reads its slab, no specimen is built
        from pdem.io.restart import load_checkpoint
        from pdem.checks.model import time_step_errors
        ck = load_checkpoint(path, comm, job)
        assert not time_step_errors(job, ck.model)
        comm.Barrier()
        t1 = time.perf_counter()
        sim = Simulation(job, comm=comm, checkpoint=ck, model=ck.model)
        how = "slabs"
    except ImportError:  # an older one: as its api.run restarts
        from pdem.run.validate import check_model
        ck = ck_mod.read_checkpoint(path)
        ck_mod.check_compatible(ck, job, path)
        checked = check_model(job, ranks=comm.size, strips=False)
        comm.Barrier()
        t1 = time.perf_counter()
        sim = Simulation(job, comm=comm, checkpoint=ck, model=checked.model)
        how = "whole file on every rank, specimen built again"
    comm.Barrier()
    dt, read = time.perf_counter() - t0, t1 - t0
    rows = comm.gather((mb(base), mb(status_kb("VmHWM")), sim.model.blocks.n_owned))
    if comm.rank == 0:
        print(json.dumps({"phase": "restart", "seconds": dt, "read_seconds": read, "how": how,
                          "rss_after_imports_mb_per_rank": [r[0] for r in rows],
                          "peak_rss_mb_per_rank": [r[1] for r in rows], "blocks_per_rank": [r[2] for r in rows]}))


def run_phase(phase: str, ranks: int, a, folder: str) -> dict:
    sys.path.insert(0, ROOT)
    from scaling.study import launcher
    cmd = launcher() + ["-n", str(ranks)]
    if ranks > (os.cpu_count() or 1) and os.path.basename(cmd[0]).startswith(("mpirun", "mpiexec")):
        cmd.append("--oversubscribe")
    cmd += [sys.executable, os.path.abspath(__file__), phase, "--blocks", str(a.blocks), "--steps", str(a.steps),
            "--dir", folder]
    env = dict(os.environ, PYTHONPATH=os.path.abspath(a.pythonpath or ROOT))
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=a.pythonpath or ROOT)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: status {proc.returncode}\n{proc.stderr[-3000:]}")
    for line in proc.stdout.splitlines()[::-1]:
        if line.startswith('{"phase"'):
            return json.loads(line)
    raise RuntimeError(f"{' '.join(cmd)}: no result line\n{proc.stdout[-2000:]}")


def commit_of(path: str) -> str:
    r = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=path, capture_output=True, text=True)
    return r.stdout.strip() or "unknown"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("phase", nargs="?", choices=("write", "restart"), help=argparse.SUPPRESS)
    p.add_argument("--blocks", type=int, default=200_000)
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    p.add_argument("--steps", type=int, default=20, help="steps before the checkpoint")
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--pythonpath", help="measure another checkout (its pdem/ and scaling/)")
    p.add_argument("--label", default="after")
    p.add_argument("--commit", help="the measured code's commit, for the record (default: git of the checkout)")
    p.add_argument("--dir", help=argparse.SUPPRESS)
    p.add_argument("--out")
    a = p.parse_args(argv)
    if a.phase == "write":
        return phase_write(a)
    if a.phase == "restart":
        return phase_restart(a)
    results = []
    for ranks in a.ranks:
        for rep in range(a.repeats):
            folder = tempfile.mkdtemp(prefix="pdem-ckpt-bench-")
            try:
                load = os.getloadavg()[0]
                w = run_phase("write", ranks, a, folder)
                r = run_phase("restart", ranks, a, folder)
            finally:
                shutil.rmtree(folder, ignore_errors=True)
            row = {"blocks": a.blocks, "ranks": ranks, "repeat": rep, "label": a.label, "load_average_before": load,
                   "write_s": w["seconds"], "write_rss_before_mb_per_rank": w["rss_before_mb_per_rank"],
                   "write_peak_rss_mb_per_rank": w["peak_rss_mb_per_rank"], "file_bytes": w["file_bytes"],
                   "restart_s": r["seconds"], "restart_read_s": r["read_seconds"], "restart_how": r["how"],
                   "restart_rss_after_imports_mb_per_rank": r["rss_after_imports_mb_per_rank"],
                   "restart_peak_rss_mb_per_rank": r["peak_rss_mb_per_rank"],
                   "blocks_per_rank": r["blocks_per_rank"]}
            print(json.dumps(row), flush=True)
            results.append(row)
    out = a.out or os.path.join(ROOT, "scaling", "results", f"checkpoint-{a.blocks}-{a.label}.json")
    meta = {"command": " ".join([os.path.relpath(__file__, ROOT)] + (argv or sys.argv[1:])),
            "commit": a.commit or commit_of(a.pythonpath or ROOT), "machine": platform.node(),
            "python": platform.python_version(), "measured_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime())}
    with open(out, "w") as fh:
        json.dump({"meta": meta, "points": results}, fh, indent=1)


if __name__ == "__main__":
    main()
