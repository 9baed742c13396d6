"""Strong scaling study: one specimen size, several rank counts, repeated runs.

    python -m scaling.strong --blocks 100000 --ranks 1 2 --repeats 3 [--regime bonded]
    python -m scaling.strong --sizes 50000 100000 200000 --ranks 1 2

Each point is a separate `mpirun -n P python -m scaling.steps` process (median time per
step over its timed chunks); the study takes the median over --repeats processes, the
rank counts interleaved, and writes scaling/results/strong-<regime>-<blocks>.csv, .json
and .png: time per step (and its range over the repeats), block-steps per second per
rank, speed-up, parallel efficiency t1 / (P tP), and the share of the step spent in the
ghost exchange (waiting included). ``--sizes`` runs one such study per specimen size.
Set MPIRUN to choose the launcher.
"""

from __future__ import annotations

import argparse
import os

from .study import RESULTS, launcher, report, run_point, summarise, write_results  # noqa: F401 (re-exported)


def study(blocks: int, ranks: list[int], regime: str, repeats: int, steps: int, chunks: int,
          max_load: float | None = None) -> list[dict]:
    """Run and write one strong-scaling study; returns its rows (one per rank count)."""
    raw = {n: [] for n in ranks}
    for _ in range(repeats):  # rank counts interleaved: a shared machine's load drifts alike for all
        for n in ranks:
            raw[n].append(run_point(blocks, n, regime, steps, chunks, max_load))
    rows = [summarise(raw[n]) for n in ranks]
    one = next((r for r in rows if r["ranks"] == 1), None)
    for r in rows:
        t1 = one["time_per_step_s"] if one else None
        r["speedup"] = t1 / r["time_per_step_s"] if t1 else None
        r["efficiency"] = t1 / (r["ranks"] * r["time_per_step_s"]) if t1 else None
        q1, q = (one or {}).get("time_per_step_quiet_s"), r["time_per_step_quiet_s"]
        r["efficiency_quiet"] = q1 / (r["ranks"] * q) if q1 and q else None
        print(report(r), flush=True)
    meta = {"kind": "strong", "regime": regime, "blocks": blocks, "ranks": ranks, "repeats": repeats,
            "steps": steps, "chunks": chunks, "max_load": max_load, "efficiency": "t1 / (P tP)"}
    write_results(os.path.join(RESULTS, f"strong-{regime}-{blocks}"), rows, raw, meta,
                  f"strong scaling, {regime}, {blocks:,} blocks")
    return rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    size = p.add_mutually_exclusive_group()
    size.add_argument("--blocks", type=int, default=100000, help="specimen size [blocks]")
    size.add_argument("--sizes", type=int, nargs="+", help="several specimen sizes, one study each [blocks]")
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--regime", choices=("bonded", "contact"), default="bonded")
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--max-load", type=float, default=None,
                   help="before each point, wait until the 1-minute load average is below this (shared machines)")
    p.add_argument("--chunks", type=int, default=5)
    a = p.parse_args(argv)
    for blocks in a.sizes or [a.blocks]:
        study(blocks, a.ranks, a.regime, a.repeats, a.steps, a.chunks, a.max_load)


if __name__ == "__main__":
    main()
