"""Performance model of pdem's strip decomposition: the time of one step on P ranks.

    python -m scaling.model --blocks 1e7 --ranks 1024 [--alpha 2e-6 --beta 10e9]
    python -m scaling.model --check               # predicted vs measured (scaling/results)
    mpirun -n 2 python -m scaling.model --network # alpha, beta, allreduce on this machine

For the busiest rank (an interior strip with two neighbours), with s the mean block size
(square root of the mean block area), W the specimen's extent across the strips, L along
them, w = L / (P s) the strip width in blocks and H = 2 r_max + skin the halo width::

    t(P) = n (c_b + q_if c_if + q_c c_c)                 own blocks and their pairs
         + (nb / 2) (W / s) (x_if c_if + x_c c_c)         pairs across a cut, done on both sides
         + nb G (c_pack + c_unpack)                       packing / unpacking ghost buffers
         + nb alpha + nb G 72 B / beta                    the ghost messages (no overlap credit)
         + ceil(log2 P) alpha + t_call                    one allreduce (blow-up / rebuild flags)

with n = N / P, nb = min(2, P - 1) neighbours and G = g (W / s)(H / s) ghosts per
neighbour (9 float64 each). The c_* are calibrated on a measured one-rank run (so the model
reproduces it exactly), q_* and x_* are counts per block and per cut measured on generated
specimens, c_pack and c_unpack come from a micro-benchmark of pdem's own pack/unpack.
History sampling (every history_every steps: each rank's exact fixed-point sums of about
21 values per block, one MPI_Allreduce of 568 B per column, the rounding) is reported
separately. docs/performance.md explains the terms, calibration and check.
"""

from __future__ import annotations

import argparse
import glob
import json
import math
import os
import statistics

RESULTS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "scaling", "results")
GHOST_BYTES = 9 * 8

# Counts measured on generated paper-prism specimens of 5,000 to 1,000,000 blocks
# (`python -m scaling.model --geometry 5000 20000 100000 1000000`): pairs per block, pairs
# crossing a cut per (W / s), ghost fill g, and the largest block radius and the skin per
# s. r_max / s was 1.00-1.22 without a trend in N; the model takes the largest seen.
GEOMETRY = {"ifaces_per_block": 2.99, "candidates_per_block": 0.44, "cross_ifaces": 2.11,
            "cross_candidates": 0.42, "ghost_fill": 1.0, "rmax_over_s": 1.22, "skin_over_s": 0.1}
# pdem's pack and unpack of the halo buffers per ghost (the `kernels.halo` loops; 58 and
# 46 ns with numpy's fancy indexing before), and a history sample (the exact fixed-point
# accumulation per value, values per block, the allreduce's bytes for the 19 columns and
# their rounding), measured on this machine (`python -m scaling.model --pack`: medians over
# 500, 2,000 and 10,000 ghosts, and over columns of 50,000 values).
HOST = {"pack_s": 9e-9, "unpack_s": 9e-9, "sample_value_s": 6.5e-9, "sample_values_per_block": 21.0,
        "sample_bytes": 19 * 71 * 8, "sample_round_s": 7e-5}
# This machine's shared-memory Open MPI (`mpirun -n 2 python -m scaling.model --network`):
# ping-pong latency, 4 MB bandwidth, and the rest of a 3-double MPI_Allreduce (3.5 us).
LOCAL_NET = {"alpha": 0.7e-6, "beta": 3.0e9, "call": 2.8e-6}


def calibrate(point: dict, regime: str = "bonded") -> dict:
    """Per-item costs [s] from a one-rank `scaling.steps` point (or a list of repeats).

    c_b takes whatever is not interfaces or contacts (integration, gathering, the
    per-step Python), so the model gives the measured median time at P = 1 exactly."""
    pts = point if isinstance(point, list) else [point]
    n = pts[0]["blocks"]
    t = statistics.median(p["time_per_step_s"] for p in pts)
    ph = {k: statistics.median(p["phases_per_rank_s"][0].get(k, 0.0) for p in pts) for k in ("interfaces", "contacts")}
    q_if, q_c = pair_counts(regime)[:2]
    return {"blocks": n, "regime": regime, "t1": t, "c_if": ph["interfaces"] / (n * q_if),
            "c_c": ph["contacts"] / (n * q_c), "c_b": (t - ph["interfaces"] - ph["contacts"]) / n}


def pair_counts(regime: str, geom: dict = GEOMETRY):
    """(pairs per block in the interface phase, in the contact phase, crossing per cut per
    W / s for both): after the peak every interface is also a crack contact."""
    q_if, q_c = geom["ifaces_per_block"], geom["candidates_per_block"]
    x_if, x_c = geom["cross_ifaces"], geom["cross_candidates"]
    if regime == "contact":
        q_c, x_c = q_c + q_if, x_c + x_if
    return q_if, q_c, x_if, x_c


def shape(blocks: float, aspect: float = 2.0):
    """(L / s, W / s): extents along and across the strips of a specimen with long side /
    short side = aspect (pdem cuts along the longest dimension)."""
    aspect = max(aspect, 1.0 / aspect)
    return math.sqrt(blocks * aspect), math.sqrt(blocks / aspect)


def halo_over_s(geom: dict = GEOMETRY) -> float:
    """H / s = 2 r_max / s + skin / s."""
    return 2.0 * geom["rmax_over_s"] + geom["skin_over_s"]


def max_ranks(blocks: float, aspect: float = 2.0, halo: float | None = None) -> int:
    """The largest P whose strips are at least the halo width wide (pdem refuses more)."""
    along, _ = shape(blocks, aspect)
    return max(1, int(along / (halo or halo_over_s())))


def predict(blocks: float, ranks: int, cal: dict, net: dict = LOCAL_NET, aspect: float = 2.0,
            halo: float | None = None, history_every: int = 0, geom: dict = GEOMETRY, host: dict = HOST,
            imbalance: float = 0.0) -> dict:
    """Time per step [s] on ``ranks`` ranks, term by term, for the busiest rank.

    ``net``: alpha [s], beta [B/s], call [s] (the per-collective software overhead).
    ``history_every`` > 0 adds the amortised history sampling; ``imbalance`` the busiest
    rank's extra share of the compute (P > 1). Strips narrower than the halo give
    ``feasible = False`` (the times are still computed)."""
    h = halo or halo_over_s(geom)
    along, across = shape(blocks, aspect)
    p = int(ranks)
    n = blocks / p
    nb = min(2, p - 1)
    q_if, q_c, x_if, x_c = pair_counts(cal["regime"], geom)
    ghosts = geom["ghost_fill"] * across * h if p > 1 else 0.0
    busy = 1.0 + (imbalance if p > 1 else 0.0)
    t = {"compute": n * (cal["c_b"] + q_if * cal["c_if"] + q_c * cal["c_c"]) * busy,
         "replicated": 0.5 * nb * across * (x_if * cal["c_if"] + x_c * cal["c_c"]),
         "pack": nb * ghosts * (host["pack_s"] + host["unpack_s"]),
         "messages": nb * net["alpha"] + nb * ghosts * GHOST_BYTES / net["beta"] if p > 1 else 0.0,
         "allreduce": math.ceil(math.log2(p)) * net["alpha"] + net["call"] if p > 1 else 0.0}
    t["step"] = sum(t.values())
    sample = 0.0
    if history_every:  # local sums, the allreduce (recursive doubling: log2 P rounds), the rounding
        per = n * host["sample_values_per_block"] * host["sample_value_s"] + host["sample_round_s"]
        if p > 1:
            per += math.ceil(math.log2(p)) * (net["alpha"] + host["sample_bytes"] / net["beta"]) + net["call"]
        sample = per / history_every
    t["sampling"] = sample
    t["step_with_sampling"] = t["step"] + sample
    return {"blocks": blocks, "ranks": p, "blocks_per_rank": n, "ghosts_per_neighbour": ghosts,
            "halo_bytes_per_step": 2 * (p - 1) * ghosts * GHOST_BYTES, "strip_width_blocks": along / p,
            "halo_blocks": h, "feasible": along / p >= h, "max_ranks": max_ranks(blocks, aspect, h),
            "times": t, "time_per_step_s": t["step"]}


def efficiency_curve(blocks: float, cal: dict, net: dict, aspect: float = 2.0, ranks=None, **kw):
    """[(P, strong efficiency t1 / (P tP), prediction)] for P = 1, 2, 4, ... up to the
    largest usable rank count."""
    pmax = max_ranks(blocks, aspect, kw.get("halo"))
    ranks = ranks or sorted({2 ** k for k in range(int(math.log2(pmax)) + 1)} | {pmax})
    t1 = predict(blocks, 1, cal, net, aspect, **kw)["time_per_step_s"]
    preds = [(p, predict(blocks, p, cal, net, aspect, **kw)) for p in ranks]
    return [(p, t1 / (p * r["time_per_step_s"]), r) for p, r in preds]


def usable_ranks(blocks: float, cal: dict, net: dict, aspect: float = 2.0, levels=(0.9, 0.8, 0.5), **kw) -> dict:
    """{level: the largest P whose strong-scaling efficiency is at least level} (strips
    wider than the halo), and "max": (largest usable P, its efficiency)."""
    pmax = max_ranks(blocks, aspect, kw.get("halo"))
    t1 = predict(blocks, 1, cal, net, aspect, **kw)["time_per_step_s"]
    eff = {p: t1 / (p * predict(blocks, p, cal, net, aspect, **kw)["time_per_step_s"]) for p in range(1, pmax + 1)}
    out = {lv: max((p for p, e in eff.items() if e >= lv), default=1) for lv in levels}
    out["max"] = (pmax, eff[pmax])
    return out


def weak_curve(per_rank: float, cal: dict, net: dict, aspect: float = 2.0, max_p: int = 1 << 20, **kw):
    """[(P, weak efficiency t(n, 1) / t(P n, P), prediction)] for P = 1, 2, 4, ... while the
    strips of the P n-block specimen (same proportions) are wider than the halo."""
    t1 = predict(per_rank, 1, cal, net, aspect, **kw)["time_per_step_s"]
    out, p = [], 1
    while p <= max_p:
        r = predict(per_rank * p, p, cal, net, aspect, **kw)
        if not r["feasible"]:
            break
        out.append((p, t1 / r["time_per_step_s"], r))
        p *= 2
    return out


def load_studies(pattern: str = "*.json") -> dict:
    """{file name: {P: [raw `scaling.steps` points]}} of scaling/results/strong-* and weak-*."""
    out = {}
    for path in sorted(glob.glob(os.path.join(RESULTS, pattern))):
        name = os.path.basename(path)
        if name.startswith(("strong-", "weak-")):
            out[name] = {int(p): runs for p, runs in json.load(open(path)).get("raw", {}).items()}
    return out


def nearest_calibration(studies: dict, per_rank: float, regime: str, skip: str = "") -> dict | None:
    """Calibration from the one-rank point (of any study but ``skip``) whose block count is
    closest in log to the per-rank load (per-block costs depend on cache fit)."""
    ones = [(name, s[1]) for name, s in studies.items() if 1 in s and s[1][0]["regime"] == regime and name != skip]
    if not ones:
        return None
    name, runs = min(ones, key=lambda x: abs(math.log(x[1][0]["blocks"] / per_rank)))
    return dict(calibrate(runs, regime), source=name)


def check(net: dict = LOCAL_NET, studies: dict | None = None) -> list[dict]:
    """Predicted vs measured median time per step for every measured point (printed).

    Each study's points are predicted from that study's own one-rank point (same machine
    state; the rank counts were interleaved), and from the one-rank point of another
    study nearest in size to the per-rank load (at P = 1 that tests c ~ N)."""
    studies = load_studies() if studies is None else studies
    rows = []
    for name, study in studies.items():
        if 1 not in study:
            continue
        regime = study[1][0]["regime"]
        own = dict(calibrate(study[1], regime), source=name)
        for p, runs in sorted(study.items()):
            n = runs[0]["blocks"]
            other = nearest_calibration(studies, n / p, regime, name)
            cals = [own] + ([other] if other else [])
            for cal in cals:
                pr = predict(n, p, cal, net, runs[0].get("aspect", 2.0))
                times = [x["time_per_step_s"] for x in runs]
                ghost = statistics.median(max(ph.get("ghosts", 0.0) for ph in x["phases_per_rank_s"]) for x in runs)
                rows.append({"study": name, "blocks": n, "ranks": p, "calibrated_on": cal["source"][:-5] + " P=1",
                             "measured_s": statistics.median(times), "measured_min_s": min(times),
                             "measured_max_s": max(times), "predicted_s": pr["time_per_step_s"],
                             "measured_ghosts_s": ghost,
                             "predicted_ghosts_s": pr["times"]["pack"] + pr["times"]["messages"],
                             "measured_halo_bytes": runs[0]["halo_bytes_per_step"],
                             "predicted_halo_bytes": pr["halo_bytes_per_step"]})
    print(f"{'study':<26} {'blocks':>7} {'P':>2} {'measured ms (range)':>22} {'predicted':>9} {'error':>7}  "
          f"{'ghosts ms meas/pred':>19} {'halo B meas/pred':>16}  calibrated on")
    for r in rows:
        err = r["predicted_s"] / r["measured_s"] - 1.0
        print(f"{r['study'][:-5]:<26} {r['blocks']:>7} {r['ranks']:>2} {r['measured_s'] * 1e3:>7.2f} "
              f"({r['measured_min_s'] * 1e3:.2f}-{r['measured_max_s'] * 1e3:.2f}) {r['predicted_s'] * 1e3:>9.2f} "
              f"{err * 100:>+6.1f}%  {r['measured_ghosts_s'] * 1e3:>9.3f}/{r['predicted_ghosts_s'] * 1e3:<9.3f} "
              f"{r['measured_halo_bytes']:>7}/{r['predicted_halo_bytes']:<8.0f} {r['calibrated_on']}")
    return rows


# Outside the step, per rank, with the tiled set-up (`specimen.generator = "tiled"`): measured
# on this machine, scaling/README.md "Memory per rank", "5 x 10^6 blocks" and "10^7 blocks"
# (results/memory-*-tiled.json, large-5000000.json, large-10000000.json,
# checkpoint-200000-after.json). Memory is per block of the rank above the interpreter's RSS
# at the start of the run: the largest rank of the 10^7-block run on 4 ranks (2.5 x 10^6
# blocks each; the restart: on 3 ranks).
OUTSIDE = {
    "interpreter_bytes": 0.13 * 2 ** 30,
    "setup_s_per_block": 27.5e-6,  # 6.9 s for 250,000 blocks on one rank, alone (median of 3)
    "checkpoint_write_s_per_block": 5.6e-6,  # 1.12 s for 200,000 blocks on one rank
    "restart_s_per_block": 17e-6,  # 3.4 s for 200,000 on one rank; 28 s for 1.67 x 10^6 on each of 3
    "checkpoint_file_bytes_per_block": 732.0,  # 3.41 GiB for 5 x 10^6 blocks, 6.82 GiB for 10^7
    "file_system_bytes_per_s": 10e9,  # an assumed share of a cluster's parallel file system (not measured)
    "bytes_per_block": {"setup": 1.03e3, "run": 1.12e3, "frame": 1.10e3, "checkpoint": 1.03e3, "restart": 1.12e3},
}


def outside_step(blocks: float, ranks: int, c: dict = OUTSIDE) -> dict:
    """Set-up, checkpoint and restart seconds per rank, the peak RSS per rank of each phase
    [bytes] and the checkpoint's size [bytes] of a tiled run of ``blocks`` on ``ranks`` ranks:
    the measured per-block coefficients ``c`` times the blocks per rank (all O(N/P)); a
    checkpoint's write and read take at least its size over the file system's bandwidth."""
    n = blocks / ranks
    size = c["checkpoint_file_bytes_per_block"] * blocks
    io = size / c["file_system_bytes_per_s"]
    return {"blocks_per_rank": n, "setup_s": c["setup_s_per_block"] * n,
            "checkpoint_write_s": max(c["checkpoint_write_s_per_block"] * n, io),
            "restart_s": max(c["restart_s_per_block"] * n, io), "checkpoint_bytes": size,
            "peak_bytes_per_rank": {k: c["interpreter_bytes"] + v * n for k, v in c["bytes_per_block"].items()}}


def report(blocks: float, ranks: int, cal: dict, net: dict, aspect: float = 2.0, steps: float = 1e5,
           history_every: int = 0, **kw):
    """Print the prediction for one run, term by term, and the strong- and weak-scaling
    curves around it. ``kw``: halo, imbalance (see `predict`)."""
    r = predict(blocks, ranks, cal, net, aspect, history_every=history_every, **kw)
    t = r["times"]
    print(f"specimen: {blocks:.3g} blocks, aspect {aspect:g}; calibrated on the 1-rank {cal['regime']} run of "
          f"{cal['blocks']} blocks in {cal.get('source', '?')} ({cal['t1'] * 1e3:.2f} ms/step: c_b "
          f"{cal['c_b'] * 1e9:.0f} ns/block, c_if {cal['c_if'] * 1e9:.0f} ns/interface, "
          f"c_c {cal['c_c'] * 1e9:.0f} ns/pair)")
    print(f"network: alpha {net['alpha'] * 1e6:g} us, beta {net['beta'] / 1e9:g} GB/s, collective call "
          f"{net['call'] * 1e6:g} us; imbalance {kw.get('imbalance', 0.0):g}")
    print(f"P = {ranks}: {r['blocks_per_rank']:.0f} blocks per rank, strips {r['strip_width_blocks']:.2f} blocks wide "
          f"(halo {r['halo_blocks']:.2f}; usable up to P = {r['max_ranks']}), {r['ghosts_per_neighbour']:.0f} ghosts "
          f"per neighbour, {r['halo_bytes_per_step'] / 1e6:.3g} MB of halo per step in all"
          + ("" if r["feasible"] else "  ** strips narrower than the halo: pdem refuses this **"))
    print("time per step: " + ", ".join(f"{k} {v * 1e3:.3f} ms" for k, v in t.items()
                                         if k not in ("step", "step_with_sampling", "sampling")))
    ideal = predict(blocks, 1, cal, net, aspect, **kw)["time_per_step_s"] / ranks
    total = t["step_with_sampling"] if history_every else t["step"]
    print(f"  = {t['step'] * 1e3:.3f} ms/step (ideal {ideal * 1e3:.3f}: efficiency {ideal / t['step'] * 100:.0f} %)"
          + (f"; history every {history_every} steps adds {t['sampling'] * 1e3:.3f} ms: {total * 1e3:.3f} ms/step"
             if history_every else ""))
    print(f"{steps:.3g} steps: {total * steps:.0f} s = {total * steps / 3600:.2f} h wall, "
          f"{total * steps * ranks / 3600:.0f} core-hours")
    o = outside_step(blocks, ranks)
    print(f"outside the step (tiled set-up, this machine's measured costs per block): set-up {o['setup_s']:.3g} s, "
          f"a checkpoint of {o['checkpoint_bytes'] / 2 ** 30:.3g} GiB written in {o['checkpoint_write_s']:.3g} s "
          f"and read back by a restart in {o['restart_s']:.3g} s (at least its size over "
          f"{OUTSIDE['file_system_bytes_per_s'] / 1e9:g} GB/s of file system); peak RSS per rank "
          + ", ".join(f"{k} {v / 2 ** 30:.3g} GiB" for k, v in o["peak_bytes_per_rank"].items()))
    print("strong scaling of this specimen (no history sampling):")
    for p, e, q in efficiency_curve(blocks, cal, net, aspect, **kw):
        print(f"  P = {p:>6}: {q['time_per_step_s'] * 1e3:9.3f} ms/step, efficiency {e * 100:5.1f} %, "
              f"strip {q['strip_width_blocks']:.1f} blocks")
    u = usable_ranks(blocks, cal, net, aspect, **kw)
    print("  efficiency >= " + ", ".join(f"{lv * 100:.0f} % up to P = {u[lv]}" for lv in u if lv != "max")
          + f"; strips reach the halo at P = {u['max'][0]} ({u['max'][1] * 100:.0f} %)")
    n = blocks / ranks
    print(f"weak scaling at {n:.0f} blocks per rank (specimens of the same proportions):")
    for p, e, q in weak_curve(n, cal, net, aspect, max_p=max(ranks, 2) * 16, **kw):
        print(f"  P = {p:>6}: {q['blocks']:.3g} blocks, {q['time_per_step_s'] * 1e3:9.3f} ms/step, "
              f"efficiency {e * 100:5.1f} %, strip {q['strip_width_blocks']:.1f} blocks")


# ------------------------------------------------------------------ measuring the constants
def measure_network(reps: int = 2000):
    """Ping-pong latency and bandwidth between ranks 0 and 1, and a 3-double allreduce."""
    import time
    import numpy as np
    from mpi4py import MPI
    comm = MPI.COMM_WORLD
    peer = 1 - comm.rank

    def pingpong(nbytes, n):
        buf = np.zeros(max(1, nbytes // 8))
        comm.Barrier()
        t = time.perf_counter()
        for _ in range(n):
            if comm.rank == 0:
                comm.Send(buf, dest=peer)
                comm.Recv(buf, source=peer)
            elif comm.rank == 1:
                comm.Recv(buf, source=peer)
                comm.Send(buf, dest=peer)
        return (time.perf_counter() - t) / (2 * n)

    lat = min(pingpong(8, reps) for _ in range(3))
    big = 4 << 20
    bw = big / (min(pingpong(big, 50) for _ in range(3)) - lat)
    v, out = np.zeros(3), np.zeros(3)
    comm.Barrier()
    t = time.perf_counter()
    for _ in range(reps):
        comm.Allreduce(v, out, op=MPI.MAX)
    red = (time.perf_counter() - t) / reps
    if comm.rank == 0:
        print(json.dumps({"ranks": comm.size, "alpha_s": lat, "beta_B_per_s": bw, "allreduce_s": red}))


def measure_geometry(sizes):
    """GEOMETRY counts on generated specimens (one rank; builds each specimen)."""
    import numpy as np
    from pdem.run.simulation import Simulation
    from .steps import make_job
    for n in sizes:
        sim = Simulation(make_job(n))
        m = sim.model
        b, f, s = m.blocks, m.ifaces, m.mean_size
        pair = f.ib >= 0
        y = b.position[:, 1]
        cut = float(np.median(y))
        below = y < cut
        h = 2.0 * b.radius.max() + sim.skin
        across = m.width / s
        print(json.dumps({"blocks": n, "ifaces_per_block": pair.sum() / n, "candidates_per_block": sim.contacts.n / n,
                          "cross_ifaces": np.count_nonzero(pair & (below[f.ia] != below[np.maximum(f.ib, 0)])) / across,
                          "cross_candidates": np.count_nonzero(below[sim.contacts.ia] != below[sim.contacts.ib]) / across,
                          "ghost_fill": np.count_nonzero(np.abs(y - cut) < h) / (2 * across * h / s),
                          "rmax_over_s": b.radius.max() / s, "skin_over_s": sim.skin / s}), flush=True)


def measure_host(n: int = 100000):
    """HOST costs: pdem's ghost pack / unpack per ghost, and a history sample's exact
    accumulation per value and the rounding of its 19 columns."""
    import time
    import numpy as np
    from pdem.parallel.reduce import accumulate, local_sums, to_float, N_SLOTS
    from pdem.kernels.halo import pack_ghosts, unpack_ghosts
    from pdem.parallel.strips import GHOST_WIDTH
    rng = np.random.default_rng(1)
    arr = [rng.random((n, 2)), rng.random(n), rng.random((n, 2)), rng.random((n, 2)), rng.random(n), rng.random(n)]
    out = {}
    for g in (500, 2000, 10000):
        idx = np.sort(rng.choice(n, g, replace=False))
        buf = np.empty((g, GHOST_WIDTH))
        for name, fn in (("pack_s", pack_ghosts), ("unpack_s", unpack_ghosts)):
            best = math.inf
            for _ in range(5):
                t = time.perf_counter()
                for _ in range(50):
                    fn(buf, idx, *arr)
                best = min(best, (time.perf_counter() - t) / 50 / g)
            out.setdefault(name, []).append(best)

    def median_time(fn, reps=5):
        times = []
        for _ in range(reps):
            t = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t)
        return statistics.median(times)

    # a history column: energies of every block, with the zeros of the untouched ones
    col = rng.standard_normal(50000) * 10.0 ** rng.integers(-6, 0, 50000)
    col[rng.random(50000) < 0.5] = 0.0
    row = np.zeros(N_SLOTS, dtype=np.int64)
    accumulate(col, row)
    per_value = median_time(lambda: accumulate(col, row)) / len(col)
    rows = local_sums([col] * 19)
    rounding = median_time(lambda: [to_float(r) for r in rows])
    print(json.dumps({"pack_s": statistics.median(out["pack_s"]), "unpack_s": statistics.median(out["unpack_s"]),
                      "sample_value_s": per_value, "sample_bytes": rows.nbytes, "sample_round_s": rounding,
                      "ghost_counts": [500, 2000, 10000], "pack_all_s": out["pack_s"],
                      "unpack_all_s": out["unpack_s"]}))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--blocks", type=float, default=1e7)
    p.add_argument("--ranks", type=int, default=1024)
    p.add_argument("--aspect", type=float, default=2.0, help="long side / short side of the specimen")
    p.add_argument("--regime", choices=("bonded", "contact"), default="bonded")
    p.add_argument("--alpha", type=float, default=2e-6, help="message latency [s]")
    p.add_argument("--beta", type=float, default=10e9, help="bandwidth per rank [B/s]")
    p.add_argument("--call", type=float, default=LOCAL_NET["call"], help="software cost of a collective [s]")
    p.add_argument("--halo", type=float, default=None, help="halo width H / s (default from GEOMETRY)")
    p.add_argument("--imbalance", type=float, default=0.0,
                   help="extra compute of the busiest rank, e.g. 0.03 for a load_imbalance of 1.03")
    p.add_argument("--steps", type=float, default=1e5)
    p.add_argument("--history-every", type=int, default=50, help="history sampling interval (0: none)")
    p.add_argument("--calibrate-on", metavar="STUDY", help="calibrate on this study's 1-rank point, e.g. "
                   "strong-bonded-100000 (default: the 1-rank run nearest in size to blocks / ranks)")
    p.add_argument("--check", action="store_true", help="predicted vs measured for scaling/results")
    p.add_argument("--network", action="store_true", help="measure alpha, beta (run under mpirun -n 2)")
    p.add_argument("--geometry", type=int, nargs="*", help="measure the GEOMETRY counts on specimens of these sizes")
    p.add_argument("--pack", action="store_true", help="measure the HOST costs (pack/unpack, history sample)")
    a = p.parse_args(argv)
    if a.network:
        return measure_network()
    if a.geometry:
        return measure_geometry(a.geometry)
    if a.pack:
        return measure_host()
    if a.check:
        check(LOCAL_NET)
        return
    studies = load_studies()
    if a.calibrate_on:
        runs = studies.get(a.calibrate_on + ".json", {}).get(1)
        if not runs:
            raise SystemExit(f"{a.calibrate_on}: no such study with a 1-rank point in {RESULTS}")
        cal = dict(calibrate(runs, runs[0]["regime"]), source=a.calibrate_on + ".json")
    else:
        cal = nearest_calibration(studies, a.blocks / a.ranks, a.regime)
    if cal is None:
        raise SystemExit(f"no 1-rank {a.regime} run in {RESULTS}: run python -m scaling.weak first")
    report(a.blocks, a.ranks, cal, {"alpha": a.alpha, "beta": a.beta, "call": a.call}, a.aspect, a.steps,
           a.history_every, halo=a.halo, imbalance=a.imbalance)


if __name__ == "__main__":
    main()
