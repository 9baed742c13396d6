"""The quasi-static control comparison of docs/validation.md §C.8: the paper job at a constant
platen speed and under adaptive control, one run each, one line of numbers per run.

    python docs/scripts/control.py [--seeds 1 2 3] [--targets 5e-4 1e-3 3e-3 1e-2] [--parallel 2]

The runs are one sweep of named points (`pdem.study.sweep`) into results/control/<seed>-<control>/:
finished runs are kept, a second call only prints. Columns: steps to complete failure (20 %
of the peak), wall time of the time loop, peak stress, step at the peak, and R = kinetic /
elastic energy up to the peak (max and median over the samples with stress above 10 % of
the peak; below that, R is the start-up's).
"""
import argparse
import os
import sys

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
sys.path.insert(0, ROOT)
import numpy as np  # noqa: E402

from pdem import api  # noqa: E402
from pdem.study.sweep import named_points  # noqa: E402
from pdem.study.sweep_run import Runner  # noqa: E402

JOB = os.path.join(ROOT, "jobs", "paper-compression-lubricated.toml")

ap = argparse.ArgumentParser()
ap.add_argument("--seeds", type=int, nargs="+", default=[1])
ap.add_argument("--targets", nargs="+", default=["5e-4", "1e-3", "3e-3", "1e-2"])
ap.add_argument("--parallel", type=int, default=1, help="runs at once (1: the wall times are comparable)")
ap.add_argument("--out", default=os.path.join(ROOT, "results", "control"))
args = ap.parse_args()
points = {}
for seed in args.seeds:
    points[f"{seed}-constant"] = (JOB, {"specimen.seed": seed})
    for t in args.targets:
        points[f"{seed}-adaptive-{t}"] = (JOB, {"specimen.seed": seed, "loading.control": "adaptive",
                                                "loading.target_ratio": float(t)})
table = Runner(named_points(points, "docs/scripts/control.py"), args.out, args.parallel,
               log=lambda m: print(m, file=sys.stderr)).run()
print("seed | control | steps | loop wall [s] | peak [MPa] | step at peak | max R | median R")
for row in table.rows:
    if row["status"] != "done":
        print(f"{row['name']}: {row['status']} {row['error']}")
        continue
    r = api.read_results(os.path.join(args.out, row["name"]))
    h = {k: np.asarray(v, dtype=float) for k, v in r.history.items()}
    ip = int(np.argmax(h["stress"]))
    pre = (np.arange(len(h["stress"])) <= ip) & (h["stress"] > 0.1 * h["stress"][ip])
    R = h["kinetic_ratio"][pre]
    seed, control = row["name"].split("-", 1)
    print(f"{seed} | {control.replace('adaptive-', 'adaptive ', 1)} | {row['steps']} | {row['wall_s']:.2f} | "
          f"{row['peak_stress_Pa'] / 1e6:.2f} | {int(h['step'][ip])} | {R.max():.2e} | {np.median(R):.2e}")
