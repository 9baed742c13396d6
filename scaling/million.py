"""A million blocks on one core: generate the specimen, time each phase, then step it.

    python -m scaling.million [--blocks 1000000] [--steps 1000] [--chunks 10] [--warmup 20]

The specimen is the `scaling.steps` prism (the paper's block size, height = 2 x width) with
--blocks blocks, built the way `pdem.specimen.make_assembly` builds it, one phase at a time:
seeds (Poisson-disk sampling and the Z-curve order), tessellation (Qhull's Voronoi diagram,
cells clipped and cleaned), assembly (cell areas, centroids, polar moments; pairs sorted),
interfaces (`build_interfaces`), blocks (`build_blocks`) and the rest of the simulation's
set-up (time step, strips, Verlet candidates). It then takes --warmup steps and times
--chunks chunks of --steps / --chunks steps in the bonded regime (compression, pre-peak:
every interface intact), serially. Prints the figures and writes scaling/results/million.json:
seconds per phase, peak RSS after generation and at the end, ms per step (median over the
chunks) and block-steps per second.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


def generate(job, phases: dict):
    """The job's assembly (rectangle, Voronoi), timing each phase into ``phases`` [s]."""
    from pdem.specimen.outlines import block_count
    from pdem.specimen.assembly import Assembly
    from pdem.specimen.seeds import SEEDINGS, spatial_order
    from pdem.specimen.tessellation import voronoi_cells
    spec = job.specimen
    assert spec.tessellation == "voronoi" and spec.outline == "rectangle" and not spec.file
    t = time.perf_counter()
    n = block_count(spec)
    seeds = SEEDINGS[spec.seeding](n, spec.width, spec.height, np.random.default_rng(spec.seed))
    seeds = seeds[spatial_order(seeds, spec.width, spec.height)]
    phases["seeds"] = time.perf_counter() - t
    t = time.perf_counter()
    cells = voronoi_cells(seeds, spec.width, spec.height)
    phases["tessellation"] = time.perf_counter() - t
    t = time.perf_counter()
    asm = Assembly.from_csr(*cells, seeds=seeds, bounds=(0.0, 0.0, spec.width, spec.height))
    phases["assembly"] = time.perf_counter() - t
    return asm


def timed(fn, phases: dict, key: str):
    def wrapper(*args, **kw):
        t = time.perf_counter()
        out = fn(*args, **kw)
        phases[key] = phases.get(key, 0.0) + time.perf_counter() - t
        return out
    return wrapper


def build(job, asm, phases: dict):
    """The simulation of ``asm``: interfaces, blocks and the rest of the set-up timed apart."""
    import pdem.state.model
    from pdem.run.simulation import Simulation
    saved = pdem.state.model.build_interfaces, pdem.state.model.build_blocks
    pdem.state.model.build_interfaces = timed(saved[0], phases, "interfaces")
    pdem.state.model.build_blocks = timed(saved[1], phases, "blocks")
    try:
        t = time.perf_counter()
        sim = Simulation(job, assembly=asm)
        total = time.perf_counter() - t
    finally:
        pdem.state.model.build_interfaces, pdem.state.model.build_blocks = saved
    phases["model"] = total - phases["interfaces"] - phases["blocks"]
    return sim


def git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):  # pragma: no cover
        return ""


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--blocks", type=int, default=1_000_000)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--chunks", type=int, default=10)
    p.add_argument("--warmup", type=int, default=20)
    p.add_argument("--out", default=os.path.join(ROOT, "scaling", "results", "million.json"))
    a = p.parse_args(argv)
    import numba
    from scaling.steps import make_job
    load_before = os.getloadavg()
    t_all = time.perf_counter()
    job = make_job(a.blocks)
    phases: dict = {}
    asm = generate(job, phases)
    sim = build(job, asm, phases)
    generation = sum(phases.values())
    rss_generated = peak_rss_mb()
    print(f"{a.blocks} blocks, {sim.model.ifaces.n} interfaces: generated in {generation:.1f} s ("
          + ", ".join(f"{k} {v:.2f}" for k, v in phases.items()) + f"), peak RSS {rss_generated:.0f} MB", flush=True)

    t = time.perf_counter()
    for _ in range(a.warmup):
        sim.step(tally=False)
    warmup = time.perf_counter() - t
    sim.timers.clear()
    per_chunk = max(1, a.steps // a.chunks)
    per_step = []
    for c in range(a.chunks):
        t = time.perf_counter()
        for _ in range(per_chunk):
            sim.step(tally=False)
        per_step.append((time.perf_counter() - t) / per_chunk)
        print(f"  chunk {c + 1}/{a.chunks}: {1e3 * per_step[-1]:.1f} ms/step", flush=True)
    steps_timed = per_chunk * a.chunks
    med = statistics.median(per_step)
    failed = int(np.count_nonzero(sim.model.ifaces.failed))
    out = {
        "blocks": a.blocks, "interfaces": int(sim.model.ifaces.n), "ranks": 1, "regime": "bonded",
        "generation_s": generation, "generation_phases_s": phases,
        "peak_rss_after_generation_mb": rss_generated, "peak_rss_mb": peak_rss_mb(),
        "warmup_steps": a.warmup, "warmup_s": warmup, "steps_timed": steps_timed,
        "time_per_step_s": med, "time_per_step_chunks_s": per_step, "block_steps_per_s": a.blocks / med,
        "step_phases_s": {k: v / steps_timed for k, v in sim.timers.items()},
        "failed_interfaces": failed, "rebuilds": int(sim.rebuilds), "wall_s": time.perf_counter() - t_all,
        "load_average_before": load_before, "load_average_after": os.getloadavg(),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
                    "numba": numba.__version__, "platform": platform.platform()},
        "pdem_commit": git_commit(),
    }
    print(f"{steps_timed} steps: {1e3 * med:.1f} ms/step (median of {a.chunks} chunks), "
          f"{a.blocks / med / 1e6:.2f} M block-steps/s; failed interfaces {failed}, "
          f"peak RSS {out['peak_rss_mb']:.0f} MB", flush=True)
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w") as fh:
        json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
