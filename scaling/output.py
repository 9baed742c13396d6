"""Cost of writing a frame of results.h5 against the cost of a time step.

    mpirun -n P python -m scaling.output --blocks N [--frames F] [--steps S] [--writer auto|mpio|serial]

Builds the generated prism of scaling.steps with N blocks, times S steps, then writes F
frames (each one collective over the ranks, with the XDMF points and cell fields) through
the chosen writer into a temporary folder, and prints one JSON line (rank 0): seconds
per step and per frame (medians), the frame cost in steps, bytes per frame, and the writer
path taken. The target is a frame costing less than 100 steps.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import tempfile
import time

from .steps import make_job


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--blocks", type=int, default=100_000)
    p.add_argument("--frames", type=int, default=5)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--writer", choices=("auto", "mpio", "serial"), default="auto")
    p.add_argument("--dir", default=None, help="folder for the file (default: a temporary folder)")
    a = p.parse_args(argv)
    from mpi4py import MPI
    from pdem.io.results import ResultsWriter
    from pdem.run.simulation import Simulation
    comm = MPI.COMM_WORLD
    base = a.dir or (tempfile.mkdtemp(prefix="pdem-output-") if comm.rank == 0 else None)
    base = comm.bcast(base, root=0)
    sim = Simulation(make_job(a.blocks, ["parallel.rebalance_threshold=0"]), comm=comm)
    writer = ResultsWriter(base, comm, a.writer)
    for _ in range(20):
        sim.step(tally=False)
    comm.Barrier()
    t0 = time.perf_counter()
    for i in range(a.steps):
        sim.step(tally=i == a.steps - 1)  # the frame below samples the last step
    comm.Barrier()
    t_step = (time.perf_counter() - t0) / a.steps
    sample = sim.sample()
    sim.sampled(sample)
    times = []
    for _ in range(a.frames):
        comm.Barrier()
        t0 = time.perf_counter()
        writer.frame(sim.snapshot(), sample)
        comm.Barrier()
        times.append(time.perf_counter() - t0)
    writer.close(sim.snapshot(), {"stop_reason": "benchmark"})
    size = os.path.getsize(os.path.join(base, "results.h5")) if comm.rank == 0 else 0
    if comm.rank == 0:
        t_frame = statistics.median(times[1:] if len(times) > 1 else times)  # the first one opens the file
        print(json.dumps({
            "blocks": a.blocks, "ranks": comm.size, "writer": writer.mode, "seconds_per_step": t_step,
            "seconds_per_frame": t_frame, "frame_in_steps": t_frame / t_step,
            "first_frame_s": times[0], "bytes_per_frame": writer.bytes_frames / max(writer.n_frames, 1),
            "file_bytes": size, "frames": a.frames}))
        if a.dir is None:
            shutil.rmtree(base, ignore_errors=True)


if __name__ == "__main__":
    main()
