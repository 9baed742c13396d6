"""Single-core speed of pdem: bonded-regime throughput and the paper job's wall time.

    python -m scaling.bench [--blocks 40000] [--steps 300] [--repeats 5] [--paper-repeats 3]
        [--laws brittle yield softening] [--friction velocity spring] [--contact-blocks 50000]

Bonded regime: a prism of the paper's proportions and block size, scaled to --blocks
blocks, compressed at the paper job's strain rate (pre-peak: no spring has failed);
the figure is the median over --repeats runs of --steps steps (JIT compiled beforehand).
Paper job: `jobs/paper-compression-lubricated.toml` from the first step to complete
failure (the run's own stop criterion), median of --paper-repeats runs, numba cache warm.
Both also in CPU time (of this process, of the `pdem run` process), which other jobs on a
shared machine disturb less than wall time.
History sample: `Simulation.sample` after a tallied step of the --blocks specimen (its exact
sums), median of --repeats calls.
Memory: peak resident set size of a process that builds and steps the --blocks specimen,
divided by the block count, and the bytes of the state arrays per block.
Interface laws (--laws): the bonded specimen once per material.interface_law (softening with
G_I = 100 and G_II = 1000 J/m^2), the laws' runs of --steps steps taken in turn, --repeats
rounds, so that the machine's drift falls on all alike; each law's median time per step and
the median over the rounds of its ratio to the first law's, in wall time and in the process's
CPU time (which a busy machine disturbs less).
Friction models (--friction): the same in the contact regime (`scaling.steps`: every
interface cracked first) of a --contact-blocks specimen, once per contact.friction_model.
Results are printed and written to scaling/results/bench.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAPER_JOB = os.path.join(ROOT, "jobs", "paper-compression-lubricated.toml")


def bonded_job(n_blocks: int, sets=()):
    from pdem.config import load_job
    area = 0.15 * 0.30 * n_blocks / 626.0  # keep the paper's block size
    width = (area / 2.0) ** 0.5
    return load_job(PAPER_JOB, overrides=[f"specimen.n_blocks={n_blocks}", f"specimen.width={width}",
                                          f"specimen.height={2 * width}", "output.history_every=1000000",
                                          "solver.max_steps=100000000", *sets])


def bench_bonded(n_blocks: int, steps: int, repeats: int) -> dict:
    from pdem.run.simulation import Simulation
    t0 = time.perf_counter()
    sim = Simulation(bonded_job(n_blocks))
    setup = time.perf_counter() - t0
    for _ in range(3):
        sim.step(tally=False)
    rates, cpu_rates, phases = [], [], []
    for _ in range(repeats):
        sim.timers.clear()
        t, c = time.perf_counter(), time.process_time()
        for _ in range(steps):
            sim.step(tally=False)  # as `Simulation.run` steps between history samples
        dt, dc = time.perf_counter() - t, time.process_time() - c
        rates.append(n_blocks * steps / dt)
        cpu_rates.append(n_blocks * steps / dc)
        phases.append({k: v / steps for k, v in sim.timers.items()})
    failed = int(sim.model.ifaces.failed.any())
    mem = sim.memory()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / n_blocks
    # then one history sample (a tallied step, then `Simulation.sample`: the exact sums), as
    # `run` takes every output.history_every steps
    sim.step(tally=True)
    samples = []
    for _ in range(repeats):
        t = time.perf_counter()
        sim.sample()
        samples.append(time.perf_counter() - t)
    med = statistics.median(rates)
    mid = phases[rates.index(sorted(rates)[len(rates) // 2])]
    return {"n_blocks": n_blocks, "n_interfaces": int(sim.model.ifaces.n), "steps_per_run": steps,
            "repeats": repeats, "block_steps_per_s_median": med, "block_steps_per_s_all": rates,
            "block_steps_per_cpu_s_median": statistics.median(cpu_rates), "block_steps_per_cpu_s_all": cpu_rates,
            "time_per_step_s_by_phase": mid, "sample_s_median": statistics.median(samples),
            "sample_s_all": samples, "setup_s": setup, "any_spring_failed": bool(failed),
            "array_bytes_per_block": sum(mem.values()) / n_blocks,
            "array_bytes_per_block_by_part": {k: v / n_blocks for k, v in mem.items()},
            "peak_rss_bytes_per_block": rss}


# the cases of --laws and --friction: their job overrides
LAW_SETS = {"brittle": [], "yield": ["material.interface_law='yield'"],
            "softening": ["material.interface_law='softening'", "material.fracture_energy=100",
                          "material.shear_fracture_energy=1000"]}
FRICTION_SETS = {"velocity": ["contact.friction_model='velocity'"], "spring": ["contact.friction_model='spring'"]}


def bench_in_turn(n_blocks: int, steps: int, repeats: int, cases: dict, regime: str = "bonded") -> dict:
    """Time per step of the bonded (or contact) specimen under each case's overrides, the
    cases' runs of ``steps`` steps taken in turn (in reverse order every other round),
    ``repeats`` rounds."""
    from pdem.run.simulation import Simulation
    from scaling.steps import crack_everything
    sims = {}
    for name, sets in cases.items():
        job = bonded_job(n_blocks, sets)
        sims[name] = Simulation(job)
        if regime == "contact":
            crack_everything(sims[name])
        for _ in range(3):
            sims[name].step(tally=False)
    times = {name: [] for name in cases}
    cpu = {name: [] for name in cases}
    order = list(sims.items())
    for r in range(repeats):
        for name, sim in (order if r % 2 == 0 else order[::-1]):  # alternating order: no case always first
            t, c = time.perf_counter(), time.process_time()
            for _ in range(steps):
                sim.step(tally=False)
            times[name].append((time.perf_counter() - t) / steps)
            cpu[name].append((time.process_time() - c) / steps)
    first = next(iter(cases))
    out = {"n_blocks": n_blocks, "regime": regime, "steps_per_run": steps, "repeats": repeats, "cases": {}}
    for name, sim in sims.items():
        f = sim.model.ifaces
        t = statistics.median(times[name])
        ratios = [x / y for x, y in zip(times[name], times[first])]
        cpu_ratios = [x / y for x, y in zip(cpu[name], cpu[first])]
        mem = sim.memory()
        out["cases"][name] = {
            "set": cases[name], "time_per_step_s_median": t, "time_per_step_s_all": times[name],
            "block_steps_per_s_median": n_blocks / t, f"ratio_to_{first}_median": statistics.median(ratios),
            f"ratio_to_{first}_all": ratios, "cpu_s_per_step_median": statistics.median(cpu[name]),
            "cpu_s_per_step_all": cpu[name], f"cpu_ratio_to_{first}_median": statistics.median(cpu_ratios),
            "block_steps_per_cpu_s_median": n_blocks / statistics.median(cpu[name]), "any_spring_failed": bool(f.failed[f.breakable == 1].any()
                                                                      if regime == "bonded" else False),
            "any_spring_yielded": bool(f.yielded.any()), "array_bytes_per_block": sum(mem.values()) / n_blocks}
    return out


def bench_paper(repeats: int) -> dict:
    walls, cpus, summaries = [], [], []
    for r in range(repeats + 1):  # the first run warms the numba cache and is not counted
        out = os.path.join(ROOT, "scaling", "runs", "paper")
        t = time.perf_counter()
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run([sys.executable, "-m", "pdem.cli", "run", PAPER_JOB, "--out", out, "--overwrite",
                        "--quiet"], check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
        s = json.load(open(os.path.join(out, "summary.json")))
        if r:
            walls.append(wall)
            cpus.append(cpu)
            summaries.append(s)
    s = summaries[-1]
    return {"process_wall_s_median": statistics.median(walls), "process_wall_s_all": walls,
            "process_cpu_s_median": statistics.median(cpus), "process_cpu_s_all": cpus,
            "run_wall_s_median": statistics.median(x["wall_s"] for x in summaries), "steps": s["steps"],
            "stop_reason": s["stop_reason"], "peak_stress_Pa": s["peak_stress_Pa"],
            "cracked_interfaces": s["cracked_interfaces"], "block_steps_per_s": s["block_steps_per_s"]}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--blocks", type=int, default=40000)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--paper-repeats", type=int, default=3)
    p.add_argument("--laws", nargs="+", choices=tuple(LAW_SETS),
                   help="also time the bonded specimen under these interface laws, in turn (the first is the reference)")
    p.add_argument("--friction", nargs="+", choices=tuple(FRICTION_SETS),
                   help="also time the contact regime under these friction models, in turn")
    p.add_argument("--contact-blocks", type=int, default=50000, help="blocks of the --friction specimen")
    p.add_argument("--no-bonded", action="store_true", help="skip the plain bonded-regime run")
    p.add_argument("--out", default=os.path.join(ROOT, "scaling", "results", "bench.json"))
    a = p.parse_args(argv)
    res = {"machine": {"platform": platform.platform(), "processor": platform.processor(),
                       "cpus": os.cpu_count(), "python": platform.python_version()},
           "date": time.strftime("%Y-%m-%d %H:%M:%S")}
    if not a.no_bonded:
        res["bonded"] = bench_bonded(a.blocks, a.steps, a.repeats)
        b = res["bonded"]
        print(f"bonded regime, {b['n_blocks']} blocks: {b['block_steps_per_s_median'] / 1e6:.2f} M block-steps/s "
              f"(median of {a.repeats}), {b['peak_rss_bytes_per_block']:.0f} B peak RSS per block, "
              f"{b['array_bytes_per_block']:.0f} B of arrays per block; "
              f"a history sample {b['sample_s_median'] * 1e3:.2f} ms")
    for key, names, table, blocks, regime in (("laws", a.laws, LAW_SETS, a.blocks, "bonded"),
                                              ("friction", a.friction, FRICTION_SETS, a.contact_blocks, "contact")):
        if not names:
            continue
        res[key] = r = bench_in_turn(blocks, a.steps, a.repeats, {n: table[n] for n in names}, regime)
        for name, c in r["cases"].items():
            ratio = c[f"ratio_to_{names[0]}_median"]
            print(f"{regime} regime, {blocks} blocks, {name}: {c['time_per_step_s_median'] * 1e3:.2f} ms/step, "
                  f"{c['block_steps_per_s_median'] / 1e6:.2f} M block-steps/s, {ratio:.3f} x {names[0]}; CPU time "
                  f"{c['cpu_s_per_step_median'] * 1e3:.2f} ms/step, {c[f'cpu_ratio_to_{names[0]}_median']:.3f} x "
                  f"(medians of {a.repeats} rounds); {c['array_bytes_per_block']:.0f} B of arrays per block")
    if a.paper_repeats:
        res["paper"] = bench_paper(a.paper_repeats)
        q = res["paper"]
        print(f"paper job: {q['process_wall_s_median']:.1f} s per run (median of {a.paper_repeats}, whole process), "
              f"{q['steps']} steps, stop: {q['stop_reason']}, peak {q['peak_stress_Pa'] / 1e6:.2f} MPa")
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w") as fh:
        json.dump(res, fh, indent=2)


if __name__ == "__main__":
    main()
