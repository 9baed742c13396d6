"""What the scaling studies share: launching one `scaling.steps` point, medians, and the
CSV / JSON / PNG written to scaling/results/.

`scaling.strong` and `scaling.weak` differ only in which (blocks, ranks) points they run
and in how the efficiency is defined; everything else lives here.
"""

from __future__ import annotations

import csv
import json
import os
import platform
import shlex
import shutil
import statistics
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "scaling", "results")


def launcher() -> list[str]:
    """The MPI launcher: $MPIRUN if set, else the venv's mpiexec, else mpirun on PATH."""
    if os.environ.get("MPIRUN"):
        return shlex.split(os.environ["MPIRUN"])
    venv = os.path.join(os.path.dirname(sys.executable), "mpiexec")
    exe = venv if os.path.exists(venv) else (shutil.which("mpirun") or "mpirun")
    return [exe] + (["--allow-run-as-root"] if os.geteuid() == 0 else [])


def wait_for_quiet(max_load: float | None, patience: float = 1800.0) -> float:
    """Wait (up to ``patience`` seconds) until the 1-minute load average is below
    ``max_load``; returns the load average then. None: do not wait."""
    t0 = time.monotonic()
    load = os.getloadavg()[0]
    while max_load is not None and load >= max_load and time.monotonic() - t0 < patience:
        time.sleep(10.0)
        load = os.getloadavg()[0]
    return load


def busy_seconds() -> tuple[float, float]:
    """(CPU seconds the whole machine has been busy, CPU seconds of our waited-for children):
    their difference over a point is the work of other processes (0, 0 off Linux)."""
    import resource
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    try:
        with open("/proc/stat") as fh:
            f = [float(x) for x in fh.readline().split()[1:]]
    except (OSError, ValueError):
        return 0.0, 0.0
    hz = os.sysconf("SC_CLK_TCK")
    busy = sum(f[:8]) - f[3] - f[4]  # all but idle and iowait (guest time is inside user)
    return busy / hz, ru.ru_utime + ru.ru_stime


def run_point(blocks: int, ranks: int, regime: str, steps: int, chunks: int, max_load: float | None = None,
              aspect: float = 2.0) -> dict:
    """One `mpirun -n ranks python -m scaling.steps` process; its JSON line as a dict.

    ``max_load``: first wait until the machine's 1-minute load average is below it;
    ``aspect``: height / width of the prism."""
    cmd = launcher() + ["-n", str(ranks)]
    if ranks > (os.cpu_count() or 1) and os.path.basename(cmd[0]).startswith(("mpirun", "mpiexec")):
        cmd.append("--oversubscribe")  # Open MPI on one machine; srun places ranks itself
    cmd += [sys.executable, "-m", "scaling.steps", "--blocks", str(blocks), "--regime", regime,
            "--steps", str(steps), "--chunks", str(chunks), "--aspect", repr(float(aspect))]
    load = wait_for_quiet(max_load)
    busy0, ours0, t0 = *busy_seconds(), time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    busy1, ours1, t1 = *busy_seconds(), time.monotonic()
    if proc.returncode != 0:
        tail = "\n".join(proc.stderr.strip().splitlines()[-15:])
        raise RuntimeError(f"{' '.join(cmd)} exited with status {proc.returncode}:\n{tail}")
    # rank 0's JSON line (the last with a time per step); libraries may print terminal resets around it
    point = None
    for line in proc.stdout.splitlines():
        if '{"blocks"' in line:
            try:
                got = json.JSONDecoder().raw_decode(line[line.index('{"blocks"'):])[0]
            except json.JSONDecodeError:
                continue
            if "time_per_step_s" in got:
                point = got
    if point is None:
        raise RuntimeError(f"{' '.join(cmd)} printed no result line:\n{proc.stdout[-2000:]}")
    point["load_average_before"] = load  # 1-minute load average when the point started
    # cores kept busy by other processes while the point ran (set-up included)
    point["other_cores"] = max(0.0, ((busy1 - busy0) - (ours1 - ours0)) / max(t1 - t0, 1e-9))
    return point


QUIET_CORES = 0.25  # a point is "quiet" when other processes kept less than this busy


def summarise(pts: list[dict]) -> dict:
    """Median time per step over repeated points, its range, the median over the quiet
    points alone, and the ghost-exchange share (the slowest rank's exchange time, waiting
    included, over the step)."""
    times = [x["time_per_step_s"] for x in pts]
    t = statistics.median(times)
    ghost = statistics.median(max(ph.get("ghosts", 0.0) for ph in x["phases_per_rank_s"]) for x in pts)
    n, ranks = pts[0]["blocks"], pts[0]["ranks"]
    quiet = [x["time_per_step_s"] for x in pts if x.get("other_cores", 0.0) < QUIET_CORES]
    return {"ranks": ranks, "blocks": n, "blocks_per_rank": n / ranks, "time_per_step_s": t,
            "time_per_step_min_s": min(times), "time_per_step_max_s": max(times),
            "time_per_step_quiet_s": statistics.median(quiet) if quiet else None, "quiet_runs": len(quiet),
            "block_steps_per_s_per_rank": n / t / ranks, "halo_share": ghost / t,
            "halo_bytes_per_step": pts[0]["halo_bytes_per_step"],
            "array_bytes_per_block": pts[0].get("array_bytes_per_block"), "runs": times}


def machine() -> dict:
    """Where and when: platform, cores, Python, date, and the load average (other work on
    a shared machine shows up there)."""
    return {"platform": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version(),
            "date": time.strftime("%Y-%m-%d %H:%M:%S"), "load_average_1_5_15": list(os.getloadavg())}


def write_results(stem: str, rows: list[dict], raw: dict, meta: dict, title: str) -> list[str]:
    """Write <stem>.csv (one row per rank count), <stem>.json (rows, every raw point,
    machine and study parameters) and <stem>.png (time per step and efficiency vs ranks)."""
    os.makedirs(os.path.dirname(stem), exist_ok=True)
    with open(stem + ".csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=[k for k in rows[0] if k != "runs"])
        w.writeheader()
        for r in rows:
            w.writerow({k: v for k, v in r.items() if k != "runs"})
    with open(stem + ".json", "w") as fh:
        json.dump({"study": meta, "machine": machine(), "rows": rows, "raw": raw, "cpus": os.cpu_count()},
                  fh, indent=2)
    files = [stem + ".csv", stem + ".json"]
    try:
        files.append(plot(stem + ".png", rows, title))
    except ImportError:  # matplotlib is optional for the studies
        pass
    return files


def plot(path: str, rows: list[dict], title: str) -> str:
    """Time per step (median, min-max bar; quiet runs as squares) and parallel efficiency
    against the rank count."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    p = [r["ranks"] for r in rows]
    t = [r["time_per_step_s"] * 1e3 for r in rows]
    err = [[(r["time_per_step_s"] - r["time_per_step_min_s"]) * 1e3 for r in rows],
           [(r["time_per_step_max_s"] - r["time_per_step_s"]) * 1e3 for r in rows]]
    quiet = [(r["ranks"], r["time_per_step_quiet_s"] * 1e3, r.get("efficiency_quiet")) for r in rows
             if r.get("time_per_step_quiet_s")]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(8.0, 3.2), constrained_layout=True)
    a1.errorbar(p, t, yerr=err, marker="o", capsize=3, label="median, range (all runs)")
    if quiet:
        a1.plot([q[0] for q in quiet], [q[1] for q in quiet], "s", mfc="none", label="median of quiet runs")
        a1.legend(fontsize=7)
    a1.set_xlabel("ranks")
    a1.set_ylabel("time per step [ms]")
    a1.set_xticks(p)
    a1.set_ylim(bottom=0)
    a2.plot(p, [100.0 * (r["efficiency"] or 0.0) for r in rows], marker="o", label="all runs")
    if quiet and all(q[2] for q in quiet):
        a2.plot([q[0] for q in quiet], [100.0 * q[2] for q in quiet], "s", mfc="none", label="quiet runs")
        a2.legend(fontsize=7)
    a2.axhline(100.0, color="0.6", lw=0.8)
    a2.set_xlabel("ranks")
    a2.set_ylabel("parallel efficiency [%]")
    a2.set_xticks(p)
    a2.set_ylim(0, 120)
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def report(r: dict) -> str:
    """One line per rank count for the terminal."""
    quiet = r.get("time_per_step_quiet_s")
    return (f"P={r['ranks']}: {r['blocks']} blocks, {r['time_per_step_s'] * 1e3:.2f} ms/step "
            f"({r['time_per_step_min_s'] * 1e3:.2f}-{r['time_per_step_max_s'] * 1e3:.2f}; "
            + (f"{quiet * 1e3:.2f} over {r['quiet_runs']} quiet runs), " if quiet else "no quiet run), ") +
            f"{r['block_steps_per_s_per_rank'] / 1e6:.2f} M block-steps/s/rank, efficiency "
            f"{(r['efficiency'] or 0) * 100:.1f} %, halo share {r['halo_share'] * 100:.1f} %, "
            f"{r['halo_bytes_per_step']} B halo/step"
            + (f", {r['array_bytes_per_block']:.0f} B of arrays per block" if r.get("array_bytes_per_block") else ""))
