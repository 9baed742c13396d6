"""Peak memory per rank, per phase, of whole `pdem run`s: weak and strong, whole or tiled set-up.

    python -m scaling.memory --per-rank 250000 --ranks 1 2 4 --generator tiled   # weak
    python -m scaling.memory --blocks 1000000 --ranks 1 2 4 --generator tiled    # strong
        [--steps 20] [--out FILE]

Each point is one ``mpirun -n P pdem run`` of the compression prism (lubricated platens,
1 x 2 in shape, the block count given) for ``--steps`` steps, with a frame and the final
checkpoint, into a temporary folder. Its summary.json gives, per rank, the peak RSS of
each phase (set-up, run, frame, checkpoint: `pdem.memory`, docs/output.md), the RSS at the
start of the run (the interpreter and its libraries) and the wall time of the set-up
(`time_per_phase_per_rank_s.setup`: building or reading the model and the Simulation).
The table printed, and written as JSON (scaling/results/memory-<weak|strong>-<N>-<generator>.json
by default), has per P and phase the median and largest rank's peak, the largest over
the median, and the peak above the start RSS per rank; for a weak study the ratio of each
to P = 1, for a strong one the fall of (peak - start) from the first P.

A strong study also runs, at each P, the same prism with ``--baseline`` blocks (default
4,000; 0: none): what a pdem process holds beyond the interpreter whatever the specimen
(numba's compiled kernels, MPI's and HDF5's buffers, about 70 MiB here). The table gives
each phase's largest peak above that baseline's largest in the same phase and P, and the
fall of that from the first P: the part of the peak that is the specimen's.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time

from .study import RESULTS, launcher, machine

PHASES = ("setup", "run", "frame", "checkpoint")

JOB = """\
[specimen]
generator = "{generator}"
width = {width}
height = {height}
n_blocks = {n}

[loading]
test = "compression"
platens = "lubricated"

[solver]
max_steps = {steps}

[output]
history_every = 10
frame_every = 10
checkpoint_every = 0

[parallel]
rebalance_threshold = 0
"""


def prism_job(n: int, generator: str, steps: int) -> str:
    """The job file's text: a 1 x 2 prism of the paper's block size with n blocks."""
    spacing = math.sqrt(0.15 * 0.30 / 626)
    width = round(math.sqrt(n / 2.0) * spacing, 6)
    return JOB.format(generator=generator, width=width, height=2 * width, n=n, steps=steps)


def run_point(n: int, ranks: int, generator: str, steps: int) -> dict:
    """One `pdem run` of n blocks on ``ranks`` ranks; its summary's memory and set-up time."""
    tmp = tempfile.mkdtemp(prefix="pdem-memory-")
    try:
        job = os.path.join(tmp, "job.toml")
        with open(job, "w") as fh:
            fh.write(prism_job(n, generator, steps))
        cmd = launcher() + (["--oversubscribe"] if ranks > (os.cpu_count() or 1) else []) + [
            "-n", str(ranks), sys.executable, "-m", "pdem.cli", "run", job, "--out", os.path.join(tmp, "out"),
            "--quiet"]
        t0 = time.perf_counter()
        p = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if p.returncode != 0:
            raise SystemExit(f"scaling.memory: {' '.join(cmd)} failed ({p.returncode}):\n{p.stderr[-2000:]}")
        with open(os.path.join(tmp, "out", "summary.json")) as fh:
            s = json.load(fh)
        m = s["memory"]
        return {"blocks": n, "ranks": ranks, "generator": generator, "steps": steps, "process_wall_s": wall,
                "setup_s_per_rank": [r["setup"] for r in s["time_per_phase_per_rank_s"]],
                "blocks_per_rank": s["blocks_per_rank"], "start_rss_bytes_per_rank": m["start_rss_bytes_per_rank"],
                "peak_rss_bytes_per_rank_by_phase": m["peak_rss_bytes_per_rank_by_phase"],
                "peak_rss_bytes_per_rank": m["peak_rss_bytes_per_rank"], "exact": m["rss_by_phase_exact"],
                "state_sha256": s["state_sha256"]}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def median(v):
    v = sorted(v)
    k = len(v)
    return v[k // 2] if k % 2 else 0.5 * (v[k // 2 - 1] + v[k // 2])


def table(points: list[dict], weak: bool, bases: list[dict] | None = None) -> list[dict]:
    rows = []
    for i, pt in enumerate(points):
        start = pt["start_rss_bytes_per_rank"]
        row = {"ranks": pt["ranks"], "blocks": pt["blocks"], "setup_s_max": max(pt["setup_s_per_rank"])}
        for ph in PHASES:
            peaks = pt["peak_rss_bytes_per_rank_by_phase"].get(ph)
            if not peaks:
                continue
            row[f"{ph}_median_MiB"] = median(peaks) / 2 ** 20
            row[f"{ph}_max_MiB"] = max(peaks) / 2 ** 20
            row[f"{ph}_max_over_median"] = max(peaks) / median(peaks)
            row[f"{ph}_above_start_max_MiB"] = max(p - s for p, s in zip(peaks, start)) / 2 ** 20
            if bases:
                base = max(bases[i]["peak_rss_bytes_per_rank_by_phase"][ph])
                row[f"{ph}_above_baseline_max_MiB"] = (max(peaks) - base) / 2 ** 20
        rows.append(row)
    first = rows[0]
    for row in rows:
        for ph in PHASES:
            if f"{ph}_max_MiB" not in row:
                continue
            if weak:
                row[f"{ph}_max_over_first"] = row[f"{ph}_max_MiB"] / first[f"{ph}_max_MiB"]
            else:
                row[f"{ph}_above_start_fall"] = first[f"{ph}_above_start_max_MiB"] / row[f"{ph}_above_start_max_MiB"]
                if bases:
                    row[f"{ph}_above_baseline_fall"] = (first[f"{ph}_above_baseline_max_MiB"]
                                                        / row[f"{ph}_above_baseline_max_MiB"])
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-rank", type=int, default=0, help="weak: blocks per rank")
    ap.add_argument("--blocks", type=int, default=0, help="strong: blocks in all")
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--generator", choices=("whole", "tiled"), default="tiled")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--baseline", type=int, default=4000,
                    help="strong: also run this many blocks at each P, the process's own memory (0: none)")
    ap.add_argument("--out", default="")
    a = ap.parse_args(argv)
    weak = a.per_rank > 0
    if weak == (a.blocks > 0):
        ap.error("give either --per-rank (weak) or --blocks (strong)")
    points = []
    for p in a.ranks:
        n = a.per_rank * p if weak else a.blocks
        pt = run_point(n, p, a.generator, a.steps)
        points.append(pt)
        print(json.dumps({k: pt[k] for k in ("blocks", "ranks", "setup_s_per_rank", "peak_rss_bytes_per_rank_by_phase")}),
              flush=True)
    bases = [run_point(a.baseline, p, a.generator, a.steps) for p in a.ranks] if a.baseline and not weak else None
    rows = table(points, weak, bases)
    kind = "weak" if weak else "strong"
    out = a.out or os.path.join(RESULTS, f"memory-{kind}-{a.per_rank if weak else a.blocks}-{a.generator}.json")
    with open(out, "w") as fh:
        json.dump({"study": kind, "generator": a.generator, "machine": machine(), "rows": rows, "points": points,
                   "baseline_points": bases}, fh, indent=1)
    for row in rows:
        print(" ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()))
    print(f"-> {out}")


if __name__ == "__main__":
    main()
