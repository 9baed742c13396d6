"""Both checkouts' pdem in one process: the same jobs stepped in turn, chunk by chunk.

    python -m scaling.paired --base OTHER_CHECKOUT [--blocks 100000] [--chunk 20] [--rounds 20]
        [--paper-chunk 250] [--paper-steps 21050] [--out FILE]

Copies the two pdem packages into a folder of $TMPDIR as ``pdem_base`` and ``pdem_this`` (pdem
imports itself only relatively, so both load side by side, each with its own numba cache),
builds the bonded specimen of --blocks blocks (that of `scaling.bench`) with each, and steps
the two in turn: --chunk steps of one, then of the other (in reverse order every other
round), --rounds rounds. Then the paper job (jobs/paper-compression-lubricated.toml) in the
same way from its first step over --paper-steps steps (21,050: to complete failure), --paper-chunk
steps per turn, with a tallied step and a history sample every output.history_every steps as
`Simulation.run` takes them, and no output files. Both see the same machine at the same
moments, so the ratio of each turn's times (this / base) does not carry the drift between
runs that separate processes suffer on a shared machine (`scaling.compare` without --paired).
Reports each one's median time per step and the median of the per-turn ratios, in wall and
in CPU time, and whether the two end in the same state (bitwise).

    mpirun -n 2 python -m scaling.paired --base OTHER_CHECKOUT --two-ranks [--blocks 100000]
        [--chunk 20] [--rounds 30] [--out FILE]

compares the 2-rank strong-scaling efficiency instead: each checkout's bonded specimen is built
on both ranks (``two``) and on rank 0 alone (``solo``, rank 1 waiting at a barrier), with
``parallel.rebalance_threshold = 0`` (fixed strips), and the four are stepped in turn, --chunk
steps each, in reverse order every other round. Per round, each checkout's efficiency is
t_solo / (2 t_two) (the slower rank's time) and its block-steps per second per core N / (2
t_two); the report gives their medians and the median of the per-round ratios this / base, and
whether every run ends in its checkout's one-rank state (state_sha256) and the two checkouts'
one-rank runs in the same state (bitwise).
"""

from __future__ import annotations

import argparse
import glob
import hashlib
import importlib
import json
import os
import shutil
import statistics
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAPER_JOB = os.path.join(ROOT, "jobs", "paper-compression-lubricated.toml")
NAMES = ("base", "this")


def _digest(folder: str) -> str:
    h = hashlib.sha256()
    for path in sorted(glob.glob(os.path.join(folder, "**", "*.py"), recursive=True)):
        h.update(path[len(folder):].encode())
        with open(path, "rb") as fh:
            h.update(fh.read())
    return h.hexdigest()[:16]


def load(base: str) -> dict:
    """The two pdem packages, copied and imported: {name: (config, simulation)}. The copies stay
    in a folder named after their sources' digest, so that a second run finds their kernels in
    numba's cache (it keys them by the source's path)."""
    trees = dict(zip(NAMES, (base, ROOT)))
    key = "-".join(_digest(os.path.join(trees[name], "pdem")) for name in NAMES)
    folder = os.path.join(tempfile.gettempdir(), "pdem-paired", key)
    for name, tree in trees.items():
        dest = os.path.join(folder, f"pdem_{name}")
        if not os.path.isdir(dest):
            shutil.copytree(os.path.join(tree, "pdem"), dest + ".part", ignore=shutil.ignore_patterns("__pycache__"))
            os.replace(dest + ".part", dest)
    sys.path.insert(0, folder)
    return {name: (importlib.import_module(f"pdem_{name}.config"), _simulation_module(f"pdem_{name}"))
            for name in NAMES}


def _simulation_module(package: str):
    """The module of a checkout's `Simulation`: pdem/run/simulation.py, or pdem/simulation.py
    in a checkout from before the packages by role."""
    try:
        return importlib.import_module(f"{package}.run.simulation")
    except ModuleNotFoundError:
        return importlib.import_module(f"{package}.simulation")


def in_turn(sims: dict, chunk: int, rounds: int, history_every: int = 0) -> dict:
    """Step the simulations in turn, ``chunk`` steps each, ``rounds`` rounds; a tallied step and a
    sample every ``history_every`` steps (0: none). Returns the per-turn times."""
    wall = {name: [] for name in sims}
    cpu = {name: [] for name in sims}
    order = list(sims.items())
    for r in range(rounds):
        for name, sim in (order if r % 2 == 0 else order[::-1]):
            t, c = time.perf_counter(), time.process_time()
            for _ in range(chunk):
                tally = history_every > 0 and (sim.step_count + 1) % history_every == 0
                sim.step(tally=tally)
                if tally:
                    sim.sample()
            wall[name].append((time.perf_counter() - t) / chunk)
            cpu[name].append((time.process_time() - c) / chunk)
    out = {}
    for key, times in (("wall", wall), ("cpu", cpu)):
        out[f"{key}_s_per_step"] = {name: statistics.median(v) for name, v in times.items()}
        ratios = [x / y for x, y in zip(times["this"], times["base"])]
        out[f"{key}_ratio_median"] = statistics.median(ratios)
        out[f"{key}_ratio_all"] = ratios
    b, t = sims["base"].model.blocks, sims["this"].model.blocks
    out["same_state"] = bool(np.array_equal(b.position, t.position) and np.array_equal(b.angle, t.angle))
    out["steps"] = sims["this"].step_count
    return out


def save(res: dict, path: str | None) -> None:
    """Write the results as JSON to ``path`` (None: nowhere)."""
    if path:
        with open(path, "w") as fh:
            json.dump(res, fh, indent=2)


def bonded_overrides(blocks: int) -> list:
    """The bonded specimen of ``blocks`` blocks (that of `scaling.bench`): the paper's block size."""
    area = 0.15 * 0.30 * blocks / 626.0
    width = (area / 2.0) ** 0.5
    return [f"specimen.n_blocks={blocks}", f"specimen.width={width}", f"specimen.height={2 * width}",
            "output.history_every=1000000", "solver.max_steps=100000000"]


def two_ranks(a) -> int:
    """The 2-rank efficiency of both checkouts, in turn, in one pair of processes (see the module's
    text)."""
    from mpi4py import MPI
    comm = MPI.COMM_WORLD
    if comm.size != 2:
        raise SystemExit("scaling.paired --two-ranks: run it on 2 ranks (mpirun -n 2)")
    res = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "base": os.path.abspath(a.base), "blocks": a.blocks,
           "ranks": 2, "chunk": a.chunk, "load_average_before": os.getloadavg()}
    if comm.rank == 0:
        load(os.path.abspath(a.base))  # copies the packages once
    comm.Barrier()
    mods = load(os.path.abspath(a.base))
    fixed = bonded_overrides(a.blocks) + ["parallel.rebalance_threshold=0"]
    jobs = {name: cfg.load_job(PAPER_JOB, overrides=fixed) for name, (cfg, _) in mods.items()}
    two = {name: sim.Simulation(jobs[name], comm=comm) for name, (_, sim) in mods.items()}
    solo = {name: sim.Simulation(jobs[name]) for name, (_, sim) in mods.items()} if comm.rank == 0 else {}
    runs = [(name, "two") for name in NAMES] + [(name, "solo") for name in NAMES]

    def turn(name, kind):
        sim = (two if kind == "two" else solo).get(name)
        comm.Barrier()
        t = time.perf_counter()
        if sim is not None:
            for _ in range(a.chunk):
                sim.step(tally=False)
        dt = (time.perf_counter() - t) / a.chunk
        return comm.allreduce(dt, op=MPI.MAX)

    for name, kind in runs:  # compile (or load) the kernels
        turn(name, kind)
    times = {f"{name}_{kind}": [] for name, kind in runs}
    for r in range(a.rounds):
        for name, kind in (runs if r % 2 == 0 else runs[::-1]):
            times[f"{name}_{kind}"].append(turn(name, kind))
    eff = {name: [s / (2.0 * t) for s, t in zip(times[f"{name}_solo"], times[f"{name}_two"])] for name in NAMES}
    rate = {name: [a.blocks / (2.0 * t) for t in times[f"{name}_two"]] for name in NAMES}
    digests = {name: two[name].state_sha256() for name in NAMES}
    if comm.rank == 0:
        same = {name: digests[name] == solo[name].state_sha256() for name in NAMES}
        b, t = solo["base"].model.blocks, solo["this"].model.blocks
        res.update({
            "s_per_step_median": {k: statistics.median(v) for k, v in times.items()},
            "efficiency_median": {name: statistics.median(v) for name, v in eff.items()},
            "block_steps_per_s_per_core_median": {name: statistics.median(v) for name, v in rate.items()},
            "efficiency_ratio_median": statistics.median(x / y for x, y in zip(eff["this"], eff["base"])),
            "rate_ratio_median": statistics.median(x / y for x, y in zip(rate["this"], rate["base"])),
            "times": times,
            "two_ranks_same_as_one": same,
            "same_state": bool(np.array_equal(b.position, t.position) and np.array_equal(b.angle, t.angle)),
            "steps": two["this"].step_count,
            "load_average_after": os.getloadavg(),
        })
        e, q = res["efficiency_median"], res["block_steps_per_s_per_core_median"]
        print(f"2-rank efficiency: base {e['base']:.3f}, this {e['this']:.3f} (this / base "
              f"{res['efficiency_ratio_median']:.3f}); block-steps/s per core: base {q['base']:.3g}, this "
              f"{q['this']:.3g} (this / base {res['rate_ratio_median']:.3f}); median of {a.rounds} rounds; "
              f"2 ranks end as 1: {same}; base and this the same state: {res['same_state']}", flush=True)
        save(res, a.out)
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--base", required=True, help="the other checkout (its root folder)")
    p.add_argument("--blocks", type=int, default=100000)
    p.add_argument("--chunk", type=int, default=20)
    p.add_argument("--rounds", type=int, default=20)
    p.add_argument("--paper-chunk", type=int, default=250)
    p.add_argument("--paper-steps", type=int, default=21050)
    p.add_argument("--two-ranks", action="store_true",
                   help="under mpirun -n 2: the 2-rank efficiency of both checkouts, in turn")
    p.add_argument("--out", help="write the results (JSON) to this file")
    a = p.parse_args(argv)
    if a.two_ranks:
        return two_ranks(a)
    bonded = bonded_overrides(a.blocks)
    res = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "base": os.path.abspath(a.base), "blocks": a.blocks,
           "load_average_before": os.getloadavg()}
    mods = load(os.path.abspath(a.base))
    sims = {name: sim.Simulation(cfg.load_job(PAPER_JOB, overrides=bonded)) for name, (cfg, sim) in mods.items()}
    for s in sims.values():  # compile (or load) the kernels
        s.step(tally=False)
    res["bonded"] = in_turn(sims, a.chunk, a.rounds)
    del sims
    jobs = {name: cfg.load_job(PAPER_JOB) for name, (cfg, _) in mods.items()}
    sims = {name: sim.Simulation(jobs[name]) for name, (_, sim) in mods.items()}
    every = jobs["this"].output.history_every
    res["paper"] = in_turn(sims, a.paper_chunk, max(1, a.paper_steps // a.paper_chunk), every)
    res["load_average_after"] = os.getloadavg()
    for key in ("bonded", "paper"):
        r = res[key]
        print(f"{key}: base {r['cpu_s_per_step']['base'] * 1e6:.1f}, this {r['cpu_s_per_step']['this'] * 1e6:.1f} "
              f"us CPU per step; this / base {r['wall_ratio_median']:.3f} (wall), {r['cpu_ratio_median']:.3f} (CPU), "
              f"median of {len(r['cpu_ratio_all'])} turns; the same state: {r['same_state']}", flush=True)
    save(res, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
