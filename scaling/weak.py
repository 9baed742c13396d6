"""Weak scaling study: a fixed number of blocks per rank, several rank counts, repeated runs.

    python -m scaling.weak --per-rank 50000 --ranks 1 2 --repeats 3 [--regime bonded] [--shape prism|strips]
    python -m scaling.weak --sizes 25000 50000 --ranks 1 2

The point at P ranks is a specimen of P x --per-rank blocks, run as a separate
`mpirun -n P python -m scaling.steps` process (median time per step over its timed
chunks); the study takes the median over --repeats processes, the rank counts
interleaved (repeat 1 at every P, then repeat 2, ...). Two ways to grow the specimen:

- ``prism`` (default): it keeps the paper prism's block size and proportions (height =
  2 x width) at every size, so a strip grows wider with P (its halo grows as sqrt(P)):
  the figure includes that growth, as for a user who runs a bigger prism on more ranks;
- ``strips``: the width stays that of the one-rank prism and the height grows P times, so
  every rank's strip is the one-rank prism itself (same shape, same cut length): the
  classic weak-scaling set-up of a one-dimensional decomposition, which measures the
  parallel overhead alone.

Writes scaling/results/weak-<regime>-<per-rank>[-strips].csv, .json and .png: time per step (and its
range), block-steps per second per rank, the weak-scaling efficiency t1 / tP (1 is
perfect), the ghost-exchange share of the step and the halo bytes per step. ``--sizes``
runs one study per per-rank load. Set MPIRUN to choose the launcher.
"""

from __future__ import annotations

import argparse
import os

from .study import RESULTS, report, run_point, summarise, write_results


def study(per_rank: int, ranks: list[int], regime: str, repeats: int, steps: int, chunks: int,
          max_load: float | None = None, shape: str = "prism") -> list[dict]:
    """Run and write one weak-scaling study; returns its rows (one per rank count)."""
    raw = {n: [] for n in ranks}
    for _ in range(repeats):  # rank counts interleaved: a shared machine's load drifts alike for all
        for n in ranks:
            aspect = 2.0 * n if shape == "strips" else 2.0
            raw[n].append(run_point(per_rank * n, n, regime, steps, chunks, max_load, aspect))
    rows = [summarise(raw[n]) for n in ranks]
    one = next((r for r in rows if r["ranks"] == 1), None)
    for r in rows:
        r["efficiency"] = one["time_per_step_s"] / r["time_per_step_s"] if one else None
        q1, q = (one or {}).get("time_per_step_quiet_s"), r["time_per_step_quiet_s"]
        r["efficiency_quiet"] = q1 / q if q1 and q else None
        print(report(r), flush=True)
    meta = {"kind": "weak", "regime": regime, "blocks_per_rank": per_rank, "ranks": ranks, "repeats": repeats,
            "steps": steps, "chunks": chunks, "max_load": max_load, "efficiency": "t1 / tP at fixed blocks per rank",
            "shape": shape,
            "specimen": ("paper prism block size, P x blocks_per_rank blocks, "
                         + ("the one-rank prism's width, height P times its height (2 x width)" if shape == "strips"
                            else "height = 2 x width"))}
    suffix = "-strips" if shape == "strips" else ""
    write_results(os.path.join(RESULTS, f"weak-{regime}-{per_rank}{suffix}"), rows, raw, meta,
                  f"weak scaling, {regime}, {per_rank:,} blocks per rank" + (", strips of one shape" if suffix else ""))
    return rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    size = p.add_mutually_exclusive_group()
    size.add_argument("--per-rank", type=int, default=50000, help="blocks per rank")
    size.add_argument("--sizes", type=int, nargs="+", help="several per-rank loads, one study each [blocks]")
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--regime", choices=("bonded", "contact"), default="bonded")
    p.add_argument("--shape", choices=("prism", "strips"), default="prism",
                   help="grow the specimen as a prism of the paper's proportions, or along the strips only")
    p.add_argument("--steps", type=int, default=100, help="steps per timed chunk")
    p.add_argument("--max-load", type=float, default=None,
                   help="before each point, wait until the 1-minute load average is below this (shared machines)")
    p.add_argument("--chunks", type=int, default=5, help="timed chunks per process (their median is the point)")
    a = p.parse_args(argv)
    for per_rank in a.sizes or [a.per_rank]:
        study(per_rank, a.ranks, a.regime, a.repeats, a.steps, a.chunks, a.max_load, a.shape)


if __name__ == "__main__":
    main()
