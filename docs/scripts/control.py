"""The quasi-static control comparison of docs/validation.md §8: the paper job at a constant
platen speed and under adaptive control, one run each, one line of numbers per run.

    python docs/scripts/control.py [--seeds 1 2 3] [--targets 5e-4 1e-3 3e-3 1e-2]

Columns: steps to complete failure (20 % of the peak), wall time of the time loop, peak
stress, step at the peak, and R = kinetic / elastic energy up to the peak (max and median
over the samples with stress above 10 % of the peak; below that, R is the start-up's).
"""
import argparse
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))
import numpy as np  # noqa: E402

from pdem import api  # noqa: E402

JOB = os.path.join(os.path.dirname(__file__), "..", "..", "jobs", "paper-compression-lubricated.toml")

ap = argparse.ArgumentParser()
ap.add_argument("--seeds", type=int, nargs="+", default=[1])
ap.add_argument("--targets", nargs="+", default=["5e-4", "1e-3", "3e-3", "1e-2"])
args = ap.parse_args()
print("seed | control | steps | loop wall [s] | peak [MPa] | step at peak | max R | median R")
for seed in args.seeds:
    runs = [("constant", [])] + [(f"adaptive {t}", ["loading.control='adaptive'", f"loading.target_ratio={t}"])
                                 for t in args.targets]
    for name, ov in runs:
        r = api.run(api.load_job(JOB, overrides=[f"specimen.seed={seed}"] + ov))
        h = {k: np.asarray(v, dtype=float) for k, v in r.history.items()}
        ip = int(np.argmax(h["stress"]))
        pre = (np.arange(len(h["stress"])) <= ip) & (h["stress"] > 0.1 * h["stress"][ip])
        R = h["kinetic_ratio"][pre]
        s = r.summary
        print(f"{seed} | {name} | {s['steps']} | {s['wall_s']:.2f} | {s['peak_stress_Pa'] / 1e6:.2f} | "
              f"{int(h['step'][ip])} | {R.max():.2e} | {np.median(R):.2e}")
