"""``pdem plot``: matplotlib figures (PNG, PDF) from the results.h5 of one or more runs.

Figures: stress–strain curves of several runs overlaid, stress against the displacement
beyond the peak (overlaid), for group-loaded tests (a notched beam) load–deflection and
load–CMOD curves instead (overlaid), and per run the crack map and the displacement field
at chosen frames and the crack-event rate over strain (over deflection for a group-loaded
test). The data-selection helpers (peak,
post-peak branch, frame choice, event strains, world geometry) are plain functions of
arrays, tested on their own; the drawing functions take them and return a matplotlib
``Figure`` built without pyplot (no global state, no screen), so the Agg and PDF
back ends are picked by the file name. Matplotlib is imported only when drawing.
"""

from __future__ import annotations

import math
import os
import re

import numpy as np

from .errors import InputError
from .fields import (CRACKED_SHEAR, CRACKED_TENSION, DAMAGED, EVENT_CRACK, EVENT_SHEAR, EVENT_SPRING, EVENT_TENSION,
                     INTACT, MODE_NAMES)
from .io.reader import Results
from .specimen.polygons import rotate

FIGURES = ("stress-strain", "post-peak", "load-deflection", "load-cmod", "cracks", "displacement", "events")
# the overlays of platen tests and of group-loaded tests: each drawn from the runs that have its data
PLATEN_FIGURES, LOAD_FIGURES = ("stress-strain", "post-peak"), ("load-deflection", "load-cmod")
FORMATS = ("png", "pdf", "svg")

# interface modes in the frames (pdem/fields.py: interface_mode)
MODE_STYLE = {  # interface_mode: (label, colour)
    DAMAGED: (MODE_NAMES[DAMAGED], "#f2a93b"),
    CRACKED_TENSION: (MODE_NAMES[CRACKED_TENSION], "#d62728"),
    CRACKED_SHEAR: (MODE_NAMES[CRACKED_SHEAR], "#1f5fbf"),
}
BLOCK_FACE, BLOCK_EDGE = "#ececec", "#b4b4b4"


# ---------------------------------------------------------------- data selection

def peak_index(stress: np.ndarray) -> int:
    """Index of the peak of a stress history (the first sample of the maximum)."""
    stress = np.asarray(stress)
    if stress.size == 0:
        raise InputError("empty history: nothing to plot")
    return int(np.argmax(stress))


def post_peak(displacement: np.ndarray, stress: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The post-peak branch of a history.

    Parameters
    ----------
    displacement : (s,) array
        Platen displacement [m].
    stress : (s,) array
        Stress [Pa].

    Returns
    -------
    delta : (p,) array
        Displacement beyond the peak's displacement [mm], from the peak sample on (starts at 0).
    stress : (p,) array
        The stress of those samples [Pa].
    """
    i = peak_index(stress)
    d = np.asarray(displacement, dtype=float)
    return (d[i:] - d[i]) * 1e3, np.asarray(stress, dtype=float)[i:]


def frame_after_peak(frame_steps: np.ndarray, peak_step: float) -> int:
    """Index of the first frame written after the peak step (the last frame if none is)."""
    later = np.flatnonzero(np.asarray(frame_steps) > peak_step)
    return int(later[0]) if later.size else len(frame_steps) - 1


def select_frames(frame_steps, frame_strains, peak_step, frames=None, at_strain=None) -> list[int]:
    """The frames to draw maps of, as indices into the run's frames, in order, without repeats.

    Parameters
    ----------
    frame_steps, frame_strains : (f,) arrays
        Step and strain of every frame.
    peak_step : float
        Step of the stress peak.
    frames : list of int, optional
        Frame indices, negative from the end.
    at_strain : list of float, optional
        Strains: the frame nearest to each is taken.

    Returns
    -------
    list of int
        By default the frame just past the peak and the last frame.
    """
    n = len(frame_steps)
    if n == 0:
        raise InputError("no frames in results.h5")
    chosen = []
    for k in frames or []:
        if not -n <= k < n:
            raise InputError(f"--frames {k}: out of range (the run has {n} frames, 0..{n - 1})")
        chosen.append(k % n)
    strains = np.asarray(frame_strains, dtype=float)
    for e in at_strain or []:
        chosen.append(int(np.argmin(np.abs(strains - e))))
    if not chosen:
        chosen = [frame_after_peak(frame_steps, peak_step), n - 1]
    return sorted(set(chosen))


def event_strains(event_step, history_step, history_strain) -> np.ndarray:
    """Strain at each event, interpolated in the history by step."""
    return np.interp(np.asarray(event_step, dtype=float), np.asarray(history_step, dtype=float),
                     np.asarray(history_strain, dtype=float))


def block_polygons(shape_ptr, shape_xy, position, angle) -> list[np.ndarray]:
    """World polygons of the blocks: a list of n arrays (count_i, 2) [m]."""
    counts = np.diff(shape_ptr)
    owner = np.repeat(np.arange(len(counts)), counts)
    verts = position[owner] + rotate(shape_xy, angle[owner])
    return np.split(verts, shape_ptr[1:-1])


def interface_segments(ifaces: dict, position, angle) -> np.ndarray:
    """World segments (k, 2, 2) [m] of the interfaces, along their spring line (block A's side)."""
    ga = ifaces["block_a"]
    half = 0.5 * ifaces["width"][:, None] * ifaces["tangent"]
    ends = np.stack([ifaces["rho_a"] - half, ifaces["rho_a"] + half], axis=1)
    return position[ga][:, None, :] + rotate(ends, angle[ga][:, None])


def parse_list(text: str | None, kind, option: str) -> list:
    """A comma-separated option value as a list of ``kind`` (InputError naming the option)."""
    if not text:
        return []
    try:
        return [kind(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"{option} {text}: expected comma-separated {kind.__name__} values") from None


# ---------------------------------------------------------------- one run

class Run(Results):
    """An output folder as the figures see it (`pdem.io.reader.Results`, plus its legend
    label, its job name and the peak); the history must not be empty."""

    def __init__(self, out_dir: str):
        super().__init__(out_dir)
        self.dir = out_dir
        self.job = os.path.splitext(os.path.basename(str(self.attrs.get("source", ""))))[0]
        self.label = os.path.basename(os.path.normpath(os.path.abspath(out_dir)))
        if len(self.history.get("stress", ())) == 0:
            raise InputError(f"{out_dir}: the history in results.h5 is empty")

    @property
    def peak(self) -> int:
        """Index of the peak sample: of the load for a group-loaded test, else of the stress."""
        return peak_index(self.load if self.group_loaded else self.history["stress"])

    @property
    def peak_step(self) -> float:
        return float(self.history["step"][self.peak])

    def static(self):
        """Blocks (shape_ptr, shape_xy) and interfaces (block_a, block_b, width, tangent, rho_a)."""
        return (self.blocks(("shape_ptr", "shape_xy")),
                self.interfaces(("block_a", "block_b", "width", "tangent", "rho_a")))

    def frame(self, k: int, fields=("position", "angle", "interface_mode")) -> dict:
        """Arrays of frame k (sorted by id) and its attributes step, time, strain, stress."""
        return super().frame(k, fields)


def unique_labels(runs: list[Run], labels: list[str] | None = None) -> list[str]:
    """Legend labels: the given ones, else the folder names, else (on a clash) the job names."""
    if labels:
        if len(labels) != len(runs):
            raise InputError(f"--labels: {len(labels)} labels for {len(runs)} runs")
        return labels
    names = [r.label for r in runs]
    if len(set(names)) < len(names):
        jobs = [r.job or r.label for r in runs]
        names = jobs if len(set(jobs)) == len(jobs) else [os.path.normpath(r.dir) for r in runs]
    return names


# ---------------------------------------------------------------- figures

def _figure(w=6.4, h=4.6, layout="constrained"):
    from matplotlib.figure import Figure
    return Figure(figsize=(w, h), layout=layout)


def _style(ax):
    ax.grid(True, color="#dddddd", linewidth=0.6)
    ax.set_axisbelow(True)


def figure_stress_strain(runs, labels):
    """Stress [MPa] against strain [10^-3] of several runs, the peaks marked."""
    fig = _figure()
    ax = fig.add_subplot()
    for run, label in zip(runs, labels):
        e, s = run.history["strain"] * 1e3, run.history["stress"] / 1e6
        i = run.peak
        (line,) = ax.plot(e, s, linewidth=1.6, label=f"{label} (peak {s[i]:.1f} MPa)")
        ax.plot(e[i], s[i], "o", color=line.get_color(), markersize=5)
    return _curves_done(fig, ax, "strain [10$^{-3}$]", "stress–strain")


def figure_post_peak(runs, labels, styles=None):
    """Stress [MPa] against displacement beyond the peak [mm] of several runs; ``styles``: one
    dict of matplotlib line properties per run (e.g. a colour per group), or None."""
    fig = _figure()
    ax = fig.add_subplot()
    for i, (run, label) in enumerate(zip(runs, labels)):
        d, s = post_peak(run.history["platen_displacement"], run.history["stress"])
        ax.plot(d, s / 1e6, **{"linewidth": 1.6, **(styles[i] if styles else {})}, label=label)
    return _curves_done(fig, ax, "displacement beyond the peak [mm]", "post-peak response")


def figure_load_deflection(runs, labels):
    """Load P [kN] against the deflection [mm] of group-loaded runs, the peaks marked."""
    return _load_curves(runs, labels, "deflection", "deflection (load point) [mm]", "load–deflection")


def figure_load_cmod(runs, labels):
    """Load P [kN] against the crack-mouth opening CMOD [mm] of group-loaded runs, the peaks marked."""
    return _load_curves(runs, labels, "cmod", "CMOD [mm]", "load–CMOD")


def _load_curves(runs, labels, column, xlabel, title):
    fig = _figure()
    ax = fig.add_subplot()
    thickness = set()
    for run, label in zip(runs, labels):
        x, p = run.history[column] * 1e3, run.load / 1e3
        i = run.peak
        (line,) = ax.plot(x, p, linewidth=1.6, label=f"{label} (peak {p[i]:.3g} kN)")
        ax.plot(x[i], p[i], "o", color=line.get_color(), markersize=5)
        thickness.add(_thickness(run))
    t = f", thickness {thickness.pop():g} m" if len(thickness) == 1 and None not in thickness else ""
    return _curves_done(fig, ax, xlabel, title, ylabel=f"load P [kN{t}]")


def _thickness(run):
    """specimen.thickness of a run's effective job (None if it cannot be read)."""
    from .config import tomllib
    try:
        return float(tomllib.loads(str(run.attrs.get("config", "")))["specimen"]["thickness"])
    except (KeyError, ValueError, tomllib.TOMLDecodeError):
        return None


def _curves_done(fig, ax, xlabel, title, ylabel="stress [MPa]"):
    """Labels, limits from zero, legend and style of a curve figure."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.set_title(title)
    ax.legend(frameon=False)
    _style(ax)
    return fig


def _map_axes(run, fr, title):
    """A figure shaped like the specimen (axes box = data box, equal aspect); returns fig, ax, polys.

    Fixed-aspect axes with an outside legend or colour bar defeat constrained layout, so the
    axes are placed by hand, with room on the right, and the tight bounding box at saving
    trims the margins.
    """
    b, _ = run.static()
    polys = [p * 1e3 for p in block_polygons(b["shape_ptr"], b["shape_xy"], fr["position"], fr["angle"])]
    xy = np.concatenate(polys) if polys else np.zeros((1, 2))
    pad = 0.02 * max(float(np.ptp(xy, axis=0).max()), 1e-9)
    lo, hi = xy.min(axis=0) - pad, xy.max(axis=0) + pad
    aspect = (hi[1] - lo[1]) / (hi[0] - lo[0])
    ah = 6.0                                           # axes height [in]
    aw = ah / aspect                                   # axes width [in]
    if aw > 11.0:                                      # a wide specimen (beam): limit the width
        aw, ah = 11.0, 11.0 * aspect
    elif aw < 1.5:                                     # a slender one: limit the height
        aw, ah = 1.5, min(1.5 * aspect, 9.0)
    left, bottom, right, top = 0.9, 0.6, 3.2, 0.5      # margins [in]
    w, h = left + aw + right, bottom + ah + top
    fig = _figure(w, h, layout=None)
    ax = fig.add_axes((left / w, bottom / h, aw / w, ah / h))
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_title(title, fontsize=10)
    return fig, ax, polys


def _frame_title(run, label, k, fr):
    if "load" in fr:
        return f"{label}: frame {k}, deflection {fr['deflection'] * 1e3:.4f} mm, load {fr['load'] / 1e3:.3g} kN"
    return (f"{label}: frame {k}, strain {fr['strain'] * 1e3:.3f}×10$^{{-3}}$, "
            f"stress {fr['stress'] / 1e6:.1f} MPa")


def _sizes(n_blocks):
    """Line widths (block edges, crack lines) that stay readable from 10^2 to 10^5 blocks."""
    scale = math.sqrt(600.0 / max(n_blocks, 1))
    return min(0.5, 0.5 * scale), float(np.clip(2.2 * scale, 0.25, 2.2))


def figure_cracks(run, label, k):
    """Crack map of frame k: blocks light, interfaces coloured by mode (intact not drawn)."""
    k %= len(run.frame_names)
    from matplotlib.collections import LineCollection, PolyCollection
    from matplotlib.lines import Line2D
    fr = run.frame(k)
    fig, ax, polys = _map_axes(run, fr, _frame_title(run, label, k, fr))
    n = len(polys)
    edge_lw, crack_lw = _sizes(n)
    big = n > 20000  # rasterise the collections in vector files: 10^5 polygons make a slow PDF
    ax.add_collection(PolyCollection(polys, facecolors=BLOCK_FACE, edgecolors=BLOCK_EDGE, linewidths=edge_lw,
                                     rasterized=big))
    _, ifaces = run.static()
    seg = interface_segments(ifaces, fr["position"], fr["angle"]) * 1e3
    mode = fr["interface_mode"]
    handles = []
    for m, (name, colour) in MODE_STYLE.items():
        sel = mode == m
        lw = crack_lw * (0.7 if m == DAMAGED else 1.0)
        ax.add_collection(LineCollection(seg[sel], colors=colour, linewidths=lw, capstyle="round",
                                         rasterized=big, zorder=2 + m))
        handles.append(Line2D([], [], color=colour, linewidth=2.0, label=f"{name} ({int(sel.sum())})"))
    n_intact = int((mode == INTACT).sum())
    handles.append(Line2D([], [], color="none", label=f"{MODE_NAMES[INTACT]} ({n_intact}, not drawn)"))
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False, fontsize=9,
              title="interfaces", title_fontsize=9, alignment="left", borderaxespad=0.0)
    return fig


def figure_displacement(run, label, k):
    """Blocks of frame k coloured by their displacement magnitude since frame 0 [mm]."""
    k %= len(run.frame_names)
    from matplotlib.collections import PolyCollection
    fr = run.frame(k, fields=("position", "angle"))
    x0 = run.frame(0, fields=("position",))["position"]
    u = np.hypot(*(fr["position"] - x0).T) * 1e3
    fig, ax, polys = _map_axes(run, fr, _frame_title(run, label, k, fr))
    edge_lw, _ = _sizes(len(polys))
    # a few loose blocks after the peak would squeeze everything else into one colour: clip at the 99.5th percentile
    top = float(np.percentile(u, 99.5)) if u.size else 1.0
    clipped = u.size and top < u.max()
    pc = PolyCollection(polys, array=u, cmap="viridis", edgecolors="face" if len(polys) > 20000 else "#ffffff40",
                        linewidths=edge_lw * 0.6, rasterized=len(polys) > 20000, antialiased=len(polys) <= 20000)
    pc.set_clim(0.0, top if top > 0 else 1.0)
    ax.add_collection(pc)
    box = ax.get_position()
    cax = fig.add_axes((box.x1 + 0.2 / fig.get_figwidth(), box.y0 + 0.1 * box.height,
                        0.18 / fig.get_figwidth(), 0.8 * box.height))
    fig.colorbar(pc, cax=cax, extend="max" if clipped else "neither",
                 label="displacement magnitude since frame 0 [mm]")
    return fig


def _nice_width(span, bins=60):
    """A round bin width (1, 2 or 5 x 10^k) giving about ``bins`` bins over ``span``."""
    raw = max(span, 1e-300) / bins
    p = 10 ** math.floor(math.log10(raw))
    return next(f * p for f in (1, 2, 5, 10) if f * p >= raw)


def _sci(x):
    p = math.floor(math.log10(x))
    m = x / 10 ** p
    return f"{m:g}×10$^{{{p}}}$" if round(m) != 1 else f"10$^{{{p}}}$"


# what a spring event (kind 0) is under each material.interface_law (docs/model.md, "Interface laws")
SPRING_EVENTS = {"brittle": "spring failures", "yield": "spring yields", "softening": "springs fully softened"}


def interface_law(run) -> str:
    """material.interface_law of a run's effective job (its default, brittle, if the job does not say)."""
    from .config import tomllib
    try:
        material = tomllib.loads(str(run.attrs.get("config", ""))).get("material", {})
    except tomllib.TOMLDecodeError:
        return "brittle"
    return str(material.get("interface_law", "brittle"))


def figure_events(run, label):
    """Interface cracks per strain bin (tension and shear stacked), spring events (failures, yields
    or full softenings, by the run's interface law) and the stress curve; for a group-loaded test
    per deflection bin, with the load curve."""
    fig = _figure(7.0, 4.6)
    ax = fig.add_subplot()
    h, ev = run.history, run.events
    if run.group_loaded:  # x in mm, the load in kN
        e_hist, curve = h["deflection"], run.load / 1e3
        x_name, unit, c_name = "deflection", "mm", "load [kN]"
    else:  # x in 10^-3, the stress in MPa
        e_hist, curve = h["strain"], h["stress"] / 1e6
        x_name, unit, c_name = "strain", "10$^{-3}$", "stress [MPa]"
    e_ev = event_strains(ev.get("step", np.zeros(0)), h["step"], e_hist)
    lo, hi = 0.0, max(float(e_hist.max()), 1e-12)
    width = _nice_width(hi - lo)
    edges = np.arange(lo, hi + width, width)
    kind, mode = ev.get("kind", np.zeros(0)), ev.get("mode", np.zeros(0))
    crack_t = np.histogram(e_ev[(kind == EVENT_CRACK) & (mode == EVENT_TENSION)], edges)[0]
    crack_s = np.histogram(e_ev[(kind == EVENT_CRACK) & (mode == EVENT_SHEAR)], edges)[0]
    springs = np.histogram(e_ev[kind == EVENT_SPRING], edges)[0]
    x, w = edges[:-1] * 1e3, width * 1e3
    ax.bar(x, crack_t, width=w, align="edge", color=MODE_STYLE[CRACKED_TENSION][1],
           label=f"cracks in tension ({crack_t.sum()})")
    ax.bar(x, crack_s, width=w, align="edge", bottom=crack_t, color=MODE_STYLE[CRACKED_SHEAR][1],
           label=f"cracks in shear ({crack_s.sum()})")
    what = SPRING_EVENTS.get(interface_law(run), "spring events")
    ax.stairs(springs, edges * 1e3, color="#555555", linewidth=1.0, label=f"{what} ({springs.sum()})")
    ax.set_xlabel(f"{x_name} [{unit}]")
    ax.set_ylabel(f"events per {x_name} interval of {_sci(width)}" + (" m" if run.group_loaded else ""))
    ax.set_xlim(lo, hi * 1e3)
    ax.set_ylim(bottom=0)
    ax.set_title(f"{label}: crack events")
    _style(ax)
    ax2 = ax.twinx()
    ax2.plot(e_hist * 1e3, curve, color="#2a9d4b", linewidth=1.2, label=c_name.split(" [")[0])
    ax2.set_ylabel(c_name, color="#2a9d4b")
    ax2.tick_params(axis="y", colors="#2a9d4b")
    ax2.set_ylim(bottom=0)
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="upper left", frameon=False, fontsize=9)
    return fig


# ---------------------------------------------------------------- command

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


def _save(fig, folder, stem, formats, dpi):
    os.makedirs(folder, exist_ok=True)
    paths = []
    for ext in formats:
        path = os.path.join(folder, f"{stem}.{ext}")
        fig.savefig(path, dpi=dpi, bbox_inches="tight", pad_inches=0.08)
        print(path, flush=True)
        paths.append(path)
    return paths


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
    from .sweep import is_sweep_dir
    sweeps = [d for d in args.dirs if is_sweep_dir(d)]
    if sweeps:  # sweep folders (pdem/plot_sweep.py)
        if len(sweeps) < len(args.dirs):
            raise InputError(f"{sweeps[0]}: a sweep folder; plot sweep folders and run folders separately")
        from .plot_sweep import plot_sweep
        try:
            for d in sweeps:
                plot_sweep(d, args.out, formats, args.dpi, _save)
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
                written += _save(draw[name]([runs[i] for i in have], [labels[i] for i in have]), overlay_dir, name,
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
                        written += _save(fig, folder, f"{prefix}{m}-{k:05d}", formats, args.dpi)
            if "events" in which:
                written += _save(figure_events(run, label), folder, f"{prefix}events", formats, args.dpi)
    except OSError as exc:
        raise InputError(f"{exc.filename or ''}: cannot write the figure: {exc.strerror}") from None
    if not written:
        print("pdem: no figures asked for (--which)")
    return 0
