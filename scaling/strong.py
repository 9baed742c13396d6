"""Strong scaling study: one specimen size, several rank counts, repeated runs.

    python -m scaling.strong --blocks 100000 --ranks 1 2 --repeats 3 [--regime bonded]

Each point is a separate `mpirun -n P python -m scaling.steps` process (median time per
step over its timed chunks); the study takes the median over --repeats processes and
writes scaling/results/strong-<regime>-<blocks>.csv and .json: time per step, block-steps
per second per rank, speed-up, parallel efficiency t1 / (P tP), and the share of the step
spent in the ghost exchange (waiting included). Set MPIRUN to choose the launcher.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shlex
import shutil
import statistics
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def launcher() -> list[str]:
    if os.environ.get("MPIRUN"):
        return shlex.split(os.environ["MPIRUN"])
    venv = os.path.join(os.path.dirname(sys.executable), "mpiexec")
    exe = venv if os.path.exists(venv) else (shutil.which("mpirun") or "mpirun")
    return [exe] + (["--allow-run-as-root"] if os.geteuid() == 0 else [])


def run_point(blocks: int, ranks: int, regime: str, steps: int, chunks: int) -> dict:
    cmd = launcher() + ["-n", str(ranks)]
    if ranks > (os.cpu_count() or 1):
        cmd.append("--oversubscribe")
    cmd += [sys.executable, "-m", "scaling.steps", "--blocks", str(blocks), "--regime", regime,
            "--steps", str(steps), "--chunks", str(chunks)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--blocks", type=int, default=100000)
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--regime", choices=("bonded", "contact"), default="bonded")
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--chunks", type=int, default=5)
    a = p.parse_args(argv)
    rows = []
    raw = {}
    for n in a.ranks:
        pts = [run_point(a.blocks, n, a.regime, a.steps, a.chunks) for _ in range(a.repeats)]
        raw[n] = pts
        t = statistics.median(x["time_per_step_s"] for x in pts)
        ghost = statistics.median(max(ph.get("ghosts", 0.0) for ph in x["phases_per_rank_s"]) for x in pts)
        rows.append({"ranks": n, "blocks": a.blocks, "time_per_step_s": t,
                     "block_steps_per_s_per_rank": a.blocks / t / n, "halo_share": ghost / t,
                     "halo_bytes_per_step": pts[0]["halo_bytes_per_step"],
                     "runs": [x["time_per_step_s"] for x in pts]})
    t1 = next((r["time_per_step_s"] for r in rows if r["ranks"] == 1), None)
    for r in rows:
        r["speedup"] = t1 / r["time_per_step_s"] if t1 else None
        r["efficiency"] = t1 / (r["ranks"] * r["time_per_step_s"]) if t1 else None
        print(f"P={r['ranks']}: {r['time_per_step_s'] * 1e3:.2f} ms/step, "
              f"{r['block_steps_per_s_per_rank'] / 1e6:.2f} M block-steps/s/rank, efficiency "
              f"{(r['efficiency'] or 0) * 100:.1f} %, halo share {r['halo_share'] * 100:.1f} %, "
              f"runs {', '.join(f'{x * 1e3:.2f}' for x in r['runs'])} ms")
    out = os.path.join(ROOT, "scaling", "results")
    os.makedirs(out, exist_ok=True)
    stem = os.path.join(out, f"strong-{a.regime}-{a.blocks}")
    with open(stem + ".csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=[k for k in rows[0] if k != "runs"])
        w.writeheader()
        for r in rows:
            w.writerow({k: v for k, v in r.items() if k != "runs"})
    with open(stem + ".json", "w") as fh:
        json.dump({"rows": rows, "raw": raw, "cpus": os.cpu_count()}, fh, indent=2)


if __name__ == "__main__":
    main()
