"""YADE's CPM curves beside pdem runs: one figure, compression and tension, normalised.

    python docs/scripts/peer_figure.py [RUN ...] [--out docs/figures/peer-yade.png] [--x relative|strain]

RUN: pdem output folders (results.h5 + summary.json); each goes to the panel of its
``loading.test`` ("compression" or "tension"; others are skipped with a note). The YADE
curves are read from docs/data/yade-cpm-{compression,tension}.csv (docs/data/README.md;
rerun with docs/scripts/yade_cpm.py). Every curve is normalised by its own peak: stress/fc
in the compression panel, stress/ft in the tension panel, against strain/strain_at_peak
(``--x relative``, the default) or strain (``--x strain``). The numbers of every curve
(peak, strain at the peak, post-peak strains at 0.5 and 0.1 of the peak, and fc/ft for
YADE and for each pdem compression/tension pair given) are printed as well.

Needs matplotlib (drawn with the Agg backend) and, for the runs, pdem (``pdem.api``).
"""
from __future__ import annotations

import argparse
import os
import sys
import tomllib

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.normpath(os.path.join(HERE, "..", ".."))
sys.path.insert(0, HERE)
sys.path.insert(0, ROOT)
import yade_cpm  # noqa: E402

TESTS = ("compression", "tension")


def run_curve(folder: str):
    """(test, strain, stress, label) of a pdem output folder."""
    from pdem import api
    res = api.read_results(folder)
    config = res.attrs.get("config", "")
    if isinstance(config, bytes):
        config = config.decode()
    test = tomllib.loads(config).get("loading", {}).get("test", "?") if config else "?"
    strain = np.asarray(res.history["strain"], dtype=float)
    stress = np.asarray(res.history["stress"], dtype=float)
    label = os.path.basename(os.path.normpath(folder))
    return test, strain, stress, label


def describe(strain, stress) -> dict:
    i = int(np.argmax(stress))
    b = yade_cpm.branch(strain, stress, (0.5, 0.1))
    return {"peak": float(stress[i]), "eps": float(strain[i]), "half": b[0.5], "tenth": b[0.1]}


def fmt(name: str, test: str, d: dict) -> str:
    def e(x):
        return "  (not reached)" if x is None else f"{x:.3e} ({x / d['eps']:.2f})"
    return (f"{name:28s} {test:11s} peak {d['peak'] / 1e6:7.3f} MPa at strain {d['eps']:.3e}; "
            f"post-peak 0.5 at {e(d['half'])}, 0.1 at {e(d['tenth'])}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 2)[2])
    ap.add_argument("runs", nargs="*", metavar="RUN", help="pdem output folders to overlay")
    ap.add_argument("--out", default=os.path.join(ROOT, "docs", "figures", "peer-yade.png"),
                    help="the PNG to write (default: docs/figures/peer-yade.png)")
    ap.add_argument("--x", choices=("relative", "strain"), default="relative",
                    help="abscissa: strain/strain_at_peak (default) or strain")
    ap.add_argument("--data-dir", default=yade_cpm.DATA, help="where the YADE csv files are (default: docs/data)")
    ap.add_argument("--xmax", type=float, nargs=2, metavar=("COMPRESSION", "TENSION"),
                    help="abscissa limits of the two panels (default: the curves' extent)")
    ap.add_argument("--dpi", type=int, default=130)
    args = ap.parse_args(argv)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    yade = {t: yade_cpm.read_csv(os.path.join(args.data_dir, f"yade-cpm-{t}.csv")) for t in TESTS}
    runs = {t: [] for t in TESTS}
    for folder in args.runs:
        test, strain, stress, label = run_curve(folder)
        if test not in runs:
            print(f"peer_figure: {folder}: loading.test = {test!r}, skipped", file=sys.stderr)
            continue
        runs[test].append((label, strain, stress))

    fig, axes = plt.subplots(1, 2, figsize=(10.5, 4.2), constrained_layout=True)
    sym = {"compression": ("f_c", "\\varepsilon_c"), "tension": ("f_t", "\\varepsilon_t")}
    for ax, test in zip(axes, TESTS):
        e, s = yade[test]
        d = describe(e, s)
        print(fmt("YADE CPM (uniax.py)", test, d))
        x = e / d["eps"] if args.x == "relative" else e
        ax.plot(x, s / d["peak"], color="k", lw=2.0,
                label=f"YADE CPM: {d['peak'] / 1e6:.2f} MPa at {d['eps']:.2e}")
        xmax = x.max()
        for label, re_, rs in runs[test]:
            dr = describe(re_, rs)
            print(fmt(label, test, dr))
            xr = re_ / dr["eps"] if args.x == "relative" else re_
            ax.plot(xr, rs / dr["peak"], lw=1.3, label=f"pdem {label}: {dr['peak'] / 1e6:.2f} MPa at {dr['eps']:.2e}")
            xmax = max(xmax, float(np.nanmax(xr)))
        f, eps = sym[test]
        ax.set_title(test)
        ax.set_xlabel(f"${eps}$ / ${eps}$ at peak" if args.x == "relative" else "strain")
        ax.set_ylabel(f"$\\sigma / {f}$")
        ax.set_xlim(0, args.xmax[TESTS.index(test)] if args.xmax else xmax * 1.02)
        ax.set_ylim(0, 1.08)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    ratio = describe(*yade["compression"])["peak"] / describe(*yade["tension"])["peak"]
    print(f"{'YADE CPM (uniax.py)':28s} fc/ft = {ratio:.2f}")
    for (lc, ec, sc), (lt, et, st) in zip(runs["compression"], runs["tension"]):
        print(f"{lc + ' / ' + lt:28s} fc/ft = {sc.max() / st.max():.2f}")
    fig.suptitle(f"Uniaxial compression and tension, normalised by the peak (YADE fc/ft = {ratio:.1f})", fontsize=10)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    fig.savefig(args.out, dpi=args.dpi)
    print(f"peer_figure: wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
