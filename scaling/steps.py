"""Time steps of a generated specimen on the ranks it is started on (one point of a study).

    mpirun -n P python -m scaling.steps --blocks N [--steps S] [--chunks C] [--regime bonded|contact] [--aspect A]
        [--set SECTION.KEY=VALUE ...]

Builds the paper prism's block size scaled to N blocks (height = A x width, 2 by default), takes a few
warm-up steps, then times C chunks of S steps between barriers and prints one JSON line
(rank 0): the median time per step, block-steps per second per rank, the time per phase
summed over the ranks, halo bytes per step, the block counts per rank, and the bytes of
arrays per block, over all ranks (ghost copies included; `Simulation.memory`). Steps are
taken as `pdem run` takes them between history samples (``tally=False``).

Regimes: ``bonded`` is the pre-peak state (every interface intact, compression running);
``contact`` cracks every interface first (all springs failed, F_res = 0), so the blocks
meet only through the area contact law, as after the peak.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np


def make_job(n_blocks: int, extra=(), aspect: float = 2.0):
    """The paper prism's job with n_blocks blocks of the paper's size, height = aspect x width."""
    from pdem.config import load_job
    import os
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    area = 0.15 * 0.30 * n_blocks / 626.0
    width = (area / aspect) ** 0.5
    return load_job(os.path.join(root, "jobs", "paper-compression-lubricated.toml"),
                    overrides=[f"specimen.n_blocks={n_blocks}", f"specimen.width={width}",
                               f"specimen.height={aspect * width}", "output.history_every=100000000",
                               "solver.max_steps=100000000", *extra])


def crack_everything(sim):
    f = sim.model.ifaces
    breakable = f.breakable.astype(bool)
    f.failed[breakable] = (1 << sim.nsp) - 1
    f.interface_mode[breakable] = 2
    sim.localize()
    sim.rebuild_candidates()


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--blocks", type=int, required=True)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--chunks", type=int, default=5)
    p.add_argument("--warmup", type=int, default=150)
    p.add_argument("--regime", choices=("bonded", "contact"), default="bonded")
    p.add_argument("--aspect", type=float, default=2.0, help="height / width of the prism (the paper's: 2)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a job key (repeatable), e.g. contact.friction_model='spring'")
    p.add_argument("--rebalance", type=float, default=0.0,
                   help="parallel.rebalance_threshold during the warm-up (0: keep the initial cuts)")
    a = p.parse_args(argv)
    from mpi4py import MPI
    from pdem.run.simulation import Simulation
    comm = MPI.COMM_WORLD
    t0 = time.perf_counter()
    sim = Simulation(make_job(a.blocks, [f"parallel.rebalance_threshold={a.rebalance}",
                                         f"parallel.rebalance_interval={max(1, a.warmup // 3)}", *a.set],
                              a.aspect),
                     comm=comm)
    if a.regime == "contact":
        crack_everything(sim)
    setup = time.perf_counter() - t0
    for _ in range(a.warmup):  # includes up to three re-cuts of the strips from measured time
        sim.step(tally=False)
    object.__setattr__(sim.job.parallel, "rebalance_threshold", 0.0)  # fixed cuts while timing
    sim.timers.clear()
    per_step = []
    for _ in range(a.chunks):
        comm.Barrier()
        t = time.perf_counter()
        for _ in range(a.steps):
            sim.step(tally=False)
        comm.Barrier()
        per_step.append((time.perf_counter() - t) / a.steps)
    steps_timed = a.steps * a.chunks
    phases = {k: v / steps_timed for k, v in sim.timers.items()}
    allph = comm.gather(phases, root=0)
    counts = comm.gather(int(sim.model.blocks.n_owned), root=0)
    halo = comm.gather(int(sim.strips.bytes_per_step), root=0)
    failed = comm.allreduce(int(np.count_nonzero(sim.model.ifaces.failed[sim.canonical])), op=MPI.SUM)
    mem = comm.gather(sim.memory(), root=0)
    if comm.rank == 0:
        t = statistics.median(per_step)
        out = {"blocks": a.blocks, "ranks": comm.size, "regime": a.regime, "aspect": a.aspect, "set": a.set,
               "time_per_step_s": t,
               "time_per_step_all_s": per_step, "block_steps_per_s_per_rank": a.blocks / t / comm.size,
               "phases_per_rank_s": allph, "halo_bytes_per_step": sum(halo), "blocks_per_rank": counts,
               "failed_interfaces": failed, "setup_s": setup, "rebalances": sim.rebalances,
               "array_bytes_per_block": sum(sum(m.values()) for m in mem) / a.blocks,
               "array_bytes_per_block_by_part": {k: sum(m[k] for m in mem) / a.blocks for k in mem[0]}}
        print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
