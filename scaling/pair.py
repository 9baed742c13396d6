"""Weak scaling 1 -> 2 ranks as ratios taken in one run: the same cores, the same minutes.

    mpirun -n 2 python -m scaling.pair --per-rank 50000 [--steps 100] [--rounds 9]

On a shared machine the scatter of single runs (±10 % here) is larger than the parallel
overhead of two strips, so separate processes (`scaling.weak`) cannot resolve it. This
script builds, in one pair of processes,

- ``solo``: the one-rank specimen of --per-rank blocks on rank 0 alone (rank 1 waits at a
  barrier): the weak study's t1;
- ``twin``: the same specimen on each rank at once, independently (no communication):
  t1 with the second core busy, as it is in a 2-rank run;
- ``strips``: the 2 x --per-rank prism on both ranks (the weak study's t2);

and times --steps steps of each in turn, round after round (warm-up first, taken as `pdem
run` takes steps between samples). It prints one JSON line: per round the time per step of
each, and the medians of the per-round ratios solo / strips (weak-scaling efficiency) and
twin / strips (the cost of the decomposition alone: halo, waiting, replicated pairs).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--per-rank", type=int, default=50000)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--rounds", type=int, default=9)
    p.add_argument("--warmup", type=int, default=150)
    p.add_argument("--out", default=None, help="also write the JSON to this file (rank 0)")
    a = p.parse_args(argv)
    from mpi4py import MPI
    from pdem.run.simulation import Simulation
    from scaling.steps import make_job
    comm = MPI.COMM_WORLD
    if comm.size != 2:
        raise SystemExit("scaling.pair: run it on 2 ranks (mpirun -n 2)")
    fixed = ["parallel.rebalance_threshold=0"]
    one = Simulation(make_job(a.per_rank, fixed))  # every rank its own copy
    two = Simulation(make_job(2 * a.per_rank, fixed), comm=comm)
    for _ in range(a.warmup):
        one.step(tally=False)
        two.step(tally=False)

    def timed(sim, ranks):
        comm.Barrier()
        t = time.perf_counter()
        if comm.rank in ranks:
            for _ in range(a.steps):
                sim.step(tally=False)
        dt = (time.perf_counter() - t) / a.steps
        comm.Barrier()
        return dt

    rounds = []
    for _ in range(a.rounds):
        solo = timed(one, (0,))
        twin = timed(one, (0, 1))
        strips = timed(two, (0, 1))
        got = comm.gather((solo, twin, strips), root=0)
        if comm.rank == 0:
            rounds.append({"solo_s": got[0][0], "twin_s": statistics.mean(g[1] for g in got),
                           "strips_s": max(g[2] for g in got)})
    if comm.rank == 0:
        med = lambda key: statistics.median(r[key] for r in rounds)  # noqa: E731
        out = {"per_rank": a.per_rank, "steps": a.steps, "rounds": rounds,
               "solo_s": med("solo_s"), "twin_s": med("twin_s"), "strips_s": med("strips_s"),
               "efficiency": statistics.median(r["solo_s"] / r["strips_s"] for r in rounds),
               "efficiency_vs_twin": statistics.median(r["twin_s"] / r["strips_s"] for r in rounds),
               "load_average_1_5_15": list(os.getloadavg()),
               "platform": platform.platform(), "date": time.strftime("%Y-%m-%d %H:%M:%S")}
        print(json.dumps(out), flush=True)
        if a.out:
            with open(a.out, "w") as fh:
                json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()
