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


def run_point(blocks: int, ranks: int, regime: str, steps: int, chunks: int) -> dict:
    """One `mpirun -n ranks python -m scaling.steps` process; its JSON line as a dict."""
    cmd = launcher() + ["-n", str(ranks)]
    if ranks > (os.cpu_count() or 1) and os.path.basename(cmd[0]).startswith(("mpirun", "mpiexec")):
        cmd.append("--oversubscribe")  # Open MPI on one machine; srun places ranks itself
    cmd += [sys.executable, "-m", "scaling.steps", "--blocks", str(blocks), "--regime", regime,
            "--steps", str(steps), "--chunks", str(chunks)]
    load = os.getloadavg()[0]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT).stdout
    # rank 0's JSON object; libraries may print terminal resets around it at exit
    point = json.JSONDecoder().raw_decode(out[out.rindex('{"blocks"'):])[0]
    point["load_average_before"] = load  # 1-minute load average when the point started
    return point


def summarise(pts: list[dict]) -> dict:
    """Median time per step over repeated points, its range, and the ghost-exchange share.

    The ghost share is the slowest rank's exchange time (waiting included) over the step."""
    times = [x["time_per_step_s"] for x in pts]
    t = statistics.median(times)
    ghost = statistics.median(max(ph.get("ghosts", 0.0) for ph in x["phases_per_rank_s"]) for x in pts)
    n, ranks = pts[0]["blocks"], pts[0]["ranks"]
    return {"ranks": ranks, "blocks": n, "blocks_per_rank": n / ranks, "time_per_step_s": t,
            "time_per_step_min_s": min(times), "time_per_step_max_s": max(times),
            "block_steps_per_s_per_rank": n / t / ranks, "halo_share": ghost / t,
            "halo_bytes_per_step": pts[0]["halo_bytes_per_step"], "runs": times}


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
    """Time per step (median, min-max bar) and parallel efficiency against the rank count."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    p = [r["ranks"] for r in rows]
    t = [r["time_per_step_s"] * 1e3 for r in rows]
    err = [[(r["time_per_step_s"] - r["time_per_step_min_s"]) * 1e3 for r in rows],
           [(r["time_per_step_max_s"] - r["time_per_step_s"]) * 1e3 for r in rows]]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(8.0, 3.2), constrained_layout=True)
    a1.errorbar(p, t, yerr=err, marker="o", capsize=3)
    a1.set_xlabel("ranks")
    a1.set_ylabel("time per step [ms]")
    a1.set_xticks(p)
    a1.set_ylim(bottom=0)
    a2.plot(p, [100.0 * (r["efficiency"] or 0.0) for r in rows], marker="o")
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
    return (f"P={r['ranks']}: {r['blocks']} blocks, {r['time_per_step_s'] * 1e3:.2f} ms/step "
            f"({r['time_per_step_min_s'] * 1e3:.2f}-{r['time_per_step_max_s'] * 1e3:.2f}), "
            f"{r['block_steps_per_s_per_rank'] / 1e6:.2f} M block-steps/s/rank, efficiency "
            f"{(r['efficiency'] or 0) * 100:.1f} %, halo share {r['halo_share'] * 100:.1f} %, "
            f"{r['halo_bytes_per_step']} B halo/step")
