"""``pdem plot``: its arguments, and the figures it draws of run folders or sweep folders.
"""

from __future__ import annotations

import os
import re

from ..errors import InputError
from ..study.sweep import is_sweep_dir
from .data import Run, parse_list, select_frames, unique_labels
from .results import (figure_cracks, figure_displacement, figure_events, figure_load_cmod, figure_load_deflection,
                      figure_post_peak, figure_stress_strain)
from .style import save
from .sweep import plot_sweep


FIGURES = ("stress-strain", "post-peak", "load-deflection", "load-cmod", "cracks", "displacement", "events")


FORMATS = ("png", "pdf", "svg")
# the overlays of platen tests and of group-loaded tests: each drawn from the runs that have its data
PLATEN_FIGURES, LOAD_FIGURES = ("stress-strain", "post-peak"), ("load-deflection", "load-cmod")


def add_parser(subparsers):
    """Register ``pdem plot`` on an argparse subparsers object."""
    p = subparsers.add_parser("plot", help="figures (PNG, PDF) of one or more output folders, or of a sweep")
    p.add_argument("dirs", nargs="+", metavar="DIR", help="output folders holding results.h5, or sweep folders "
                   "(sweep.json: the curves coloured by the swept value and the peak against each swept key)")
    p.add_argument("--out", metavar="FOLDER",
                   help="write every figure here (default: DIR/plots/ per run, overlays in the first DIR's plots/)")
    p.add_argument("--format", default="png,pdf", metavar="png,pdf", help="file formats (png, pdf, svg)")
    p.add_argument("--which", default=",".join(FIGURES), metavar="NAMES",
                   help=f"figures to draw (default all: {','.join(FIGURES)})")
    p.add_argument("--frames", metavar="K,K,...", help="frames of the maps, negative from the end "
                   "(default: the frame just past the peak and the last frame)")
    p.add_argument("--at-strain", metavar="E,E,...", help="maps at the frames nearest these strains")
    p.add_argument("--labels", metavar="A,B,...", help="legend labels, one per DIR (default: folder names)")
    p.add_argument("--dpi", type=int, default=150, help="resolution of PNGs and of the rasterised maps of "
                   "large runs in PDF/SVG [dots per inch] (default 150)")
    return p


_CURVE_NEEDS = {"stress-strain": "platens (a loading.test other than 'none')",
                "post-peak": "platens (a loading.test other than 'none')",
                "load-deflection": "a load group (loading.load_group)", "load-cmod": "a CMOD gauge (output.cmod_points)"}


def _has_curve(run, name) -> bool:
    """Whether ``run`` has the data of overlay ``name``: stress curves for platen tests, load
    curves for group-loaded tests (load-CMOD also needs the gauge)."""
    if name in PLATEN_FIGURES:
        return not run.group_loaded
    return run.group_loaded and (name != "load-cmod" or run.cmod is not None)


def main(args) -> int:
    """Run ``pdem plot`` on parsed arguments; raises `InputError` (exit 2) for bad input."""
    which = parse_list(args.which, str, "--which")
    bad = [w for w in which if w not in FIGURES]
    if bad:
        raise InputError(f"--which {args.which}: unknown figure {bad[0]!r} (choose from {', '.join(FIGURES)})")
    formats = [f.lower() for f in parse_list(args.format, str, "--format")]
    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise InputError(f"--format {args.format}: expected some of {', '.join(FORMATS)}")
    sweeps = [d for d in args.dirs if is_sweep_dir(d)]
    if sweeps:  # sweep folders (pdem/plot/sweep.py)
        if len(sweeps) < len(args.dirs):
            raise InputError(f"{sweeps[0]}: a sweep folder; plot sweep folders and run folders separately")
        try:
            for d in sweeps:
                plot_sweep(d, args.out, formats, args.dpi, save)
        except OSError as exc:
            raise InputError(f"{exc.filename or ''}: cannot write the figure: {exc.strerror}") from None
        return 0
    frames = parse_list(args.frames, int, "--frames")
    at_strain = parse_list(args.at_strain, float, "--at-strain")
    runs = [Run(d) for d in args.dirs]
    labels = unique_labels(runs, parse_list(args.labels, str, "--labels"))
    chosen = {}  # frames of the maps, checked for every run before anything is drawn
    for run in runs:
        try:
            chosen[run.dir] = select_frames(run.frame_steps, run.frame_strains, run.peak_step, frames, at_strain)
        except InputError as exc:
            raise InputError(f"{run.dir}: {exc}") from None
    written = []
    try:
        overlay_dir = args.out or os.path.join(args.dirs[0], "plots")
        draw = {"stress-strain": figure_stress_strain, "post-peak": figure_post_peak,
                "load-deflection": figure_load_deflection, "load-cmod": figure_load_cmod}
        for name in PLATEN_FIGURES + LOAD_FIGURES:
            if name not in which:
                continue
            have = [i for i, r in enumerate(runs) if _has_curve(r, name)]
            if have:
                written += save(draw[name]([runs[i] for i in have], [labels[i] for i in have]), overlay_dir, name,
                                 formats, args.dpi)
            elif args.which != ",".join(FIGURES):  # asked for by name: say why it is not drawn
                print(f"pdem: {name}: no run has {_CURVE_NEEDS[name]}; not drawn", flush=True)
        for run, label in zip(runs, labels):
            folder = args.out or os.path.join(run.dir, "plots")
            prefix = re.sub(r"[^\w.+-]+", "_", label).strip("_") + "-" if args.out else ""
            maps = [m for m in ("cracks", "displacement") if m in which]
            if maps:
                for k in chosen[run.dir]:
                    for m in maps:
                        fig = figure_cracks(run, label, k) if m == "cracks" else figure_displacement(run, label, k)
                        written += save(fig, folder, f"{prefix}{m}-{k:05d}", formats, args.dpi)
            if "events" in which:
                written += save(figure_events(run, label), folder, f"{prefix}events", formats, args.dpi)
    except OSError as exc:
        raise InputError(f"{exc.filename or ''}: cannot write the figure: {exc.strerror}") from None
    if not written:
        print("pdem: no figures asked for (--which)")
    return 0
