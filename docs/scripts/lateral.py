"""Lateral control against the constant platen speed (docs/validation.md §A.5, docs/model.md "Speed
control"): the paper job with the brittle law and with the softening law (G_I = 100, G_II = 1000
J/m^2), one run each, one line of post-peak figures per run, and the stress-strain figure.

    python docs/scripts/lateral.py [--rates auto 0.01] [--seeds 1] [--parallel 2] [--figure PATH]

The runs are one sweep of named points (`pdem.study.sweep`) into results/lateral/<seed>-<law>-<control>/:
finished runs are kept, a second call only prints. Columns: steps, wall time of the time loop,
peak stress, strain at the peak, the lowest stress after the peak, the largest kinetic_ratio R
after the peak, and how far the strain went back after the peak (snap-back; 0: it did not).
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
LAWS = {"brittle": {}, "softening": {"material.interface_law": "softening", "material.fracture_energy": 100.0,
                                     "material.shear_fracture_energy": 1000.0}}

ap = argparse.ArgumentParser()
ap.add_argument("--seeds", type=int, nargs="+", default=[1])
ap.add_argument("--rates", nargs="+", default=["auto"], help="loading.lateral_rate values [m/s] or auto")
ap.add_argument("--parallel", type=int, default=1, help="runs at once (1: the wall times are comparable)")
ap.add_argument("--out", default=os.path.join(ROOT, "results", "lateral"))
ap.add_argument("--figure", default="", help="write the stress-strain curves of seed 1 here (png)")
args = ap.parse_args()
points = {}
for seed in args.seeds:
    for law, keys in LAWS.items():
        base = {"specimen.seed": seed, "output.frames": False, **keys}
        points[f"{seed}-{law}-constant"] = (JOB, base)
        for rate in args.rates:
            rate_key = {} if rate == "auto" else {"loading.lateral_rate": float(rate)}
            points[f"{seed}-{law}-lateral-{rate}"] = (JOB, {**base, "loading.control": "lateral", **rate_key})
table = Runner(named_points(points, "docs/scripts/lateral.py"), args.out, args.parallel,
               log=lambda m: print(m, file=sys.stderr)).run()
print("seed | law | control | steps | loop wall [s] | peak [MPa] | strain at peak [1e-3] | lowest after [MPa] "
      "| max R after | strain back [1e-3]")
curves = {}
for row in table.rows:
    if row["status"] != "done":
        print(f"{row['name']}: {row['status']} {row['error']}")
        continue
    r = api.read_results(os.path.join(args.out, row["name"]))
    h = {k: np.asarray(v, dtype=float) for k, v in r.history.items()}
    s, e = h["stress"], h["strain"]
    ip = int(np.argmax(s))
    after = slice(ip + 1, None)
    seed, law, control = row["name"].split("-", 2)
    curves[(int(seed), law, control)] = (e, s)
    print(f"{seed} | {law} | {control} | {row['steps']} | {row['wall_s']:.0f} | {s[ip] / 1e6:.2f} | "
          f"{e[ip] * 1e3:.3f} | {s[after].min() / 1e6:.2f} | {h['kinetic_ratio'][after].max():.2e} | "
          f"{(e[ip] - e[after].min()) * 1e3:.3f}")
if args.figure:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, law in zip(axes, LAWS):
        for (seed, lw, control), (e, s) in sorted(curves.items()):
            if seed == args.seeds[0] and lw == law:
                ax.plot(e * 1e3, s / 1e6, label=control, lw=1)
        ax.set(title=f"{law} law", xlabel="nominal strain [1e-3]", ylabel="nominal stress [MPa]")
        ax.legend()
    fig.tight_layout()
    fig.savefig(args.figure, dpi=120)
