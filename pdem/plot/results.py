"""The figures of runs (`pdem plot`, `pdem.plot.command`), each a matplotlib ``Figure``.

Figures: stress–strain curves of several runs overlaid, stress against the displacement
beyond the peak (overlaid), for group-loaded tests (a notched beam) load–deflection and
load–CMOD curves instead (overlaid), and per run the crack map and the displacement field
at chosen frames and the crack-event rate over strain (over deflection for a group-loaded
test). The data they draw come from `pdem.plot.data`; each figure is framed by
`pdem.plot.style`. Matplotlib is imported only when drawing.
"""

from __future__ import annotations

import math

import numpy as np

from ..fields import (CRACKED_SHEAR, CRACKED_TENSION, DAMAGED, EVENT_CRACK, EVENT_SHEAR, EVENT_SPRING, EVENT_TENSION,
                     INTACT, MODE_NAMES)
from .data import block_polygons, event_strains, interface_law, interface_segments, post_peak, thickness
from .style import curves_done, figure, style

# interface modes in the frames (pdem/fields.py: interface_mode)
MODE_STYLE = {  # interface_mode: (label, colour)
    DAMAGED: (MODE_NAMES[DAMAGED], "#f2a93b"),
    CRACKED_TENSION: (MODE_NAMES[CRACKED_TENSION], "#d62728"),
    CRACKED_SHEAR: (MODE_NAMES[CRACKED_SHEAR], "#1f5fbf"),
}
BLOCK_FACE, BLOCK_EDGE = "#ececec", "#b4b4b4"


# ---------------------------------------------------------------- data selection


# ---------------------------------------------------------------- one run


# ---------------------------------------------------------------- figures


def figure_stress_strain(runs, labels):
    """Stress [MPa] against strain [10^-3] of several runs, the peaks marked."""
    fig = figure()
    ax = fig.add_subplot()
    for run, label in zip(runs, labels):
        e, s = run.history["strain"] * 1e3, run.history["stress"] / 1e6
        i = run.peak
        (line,) = ax.plot(e, s, linewidth=1.6, label=f"{label} (peak {s[i]:.1f} MPa)")
        ax.plot(e[i], s[i], "o", color=line.get_color(), markersize=5)
    return curves_done(fig, ax, "strain [10$^{-3}$]", "stress–strain")


def figure_post_peak(runs, labels, styles=None):
    """Stress [MPa] against displacement beyond the peak [mm] of several runs; ``styles``: one
    dict of matplotlib line properties per run (e.g. a colour per group), or None."""
    fig = figure()
    ax = fig.add_subplot()
    for i, (run, label) in enumerate(zip(runs, labels)):
        d, s = post_peak(run.history["platen_displacement"], run.history["stress"])
        ax.plot(d, s / 1e6, **{"linewidth": 1.6, **(styles[i] if styles else {})}, label=label)
    return curves_done(fig, ax, "displacement beyond the peak [mm]", "post-peak response")


def figure_load_deflection(runs, labels):
    """Load P [kN] against the deflection [mm] of group-loaded runs, the peaks marked."""
    return _load_curves(runs, labels, "deflection", "deflection (load point) [mm]", "load–deflection")


def figure_load_cmod(runs, labels):
    """Load P [kN] against the crack-mouth opening CMOD [mm] of group-loaded runs, the peaks marked."""
    return _load_curves(runs, labels, "cmod", "CMOD [mm]", "load–CMOD")


def _load_curves(runs, labels, column, xlabel, title):
    fig = figure()
    ax = fig.add_subplot()
    thicknesses = set()
    for run, label in zip(runs, labels):
        x, p = run.history[column] * 1e3, run.load / 1e3
        i = run.peak
        (line,) = ax.plot(x, p, linewidth=1.6, label=f"{label} (peak {p[i]:.3g} kN)")
        ax.plot(x[i], p[i], "o", color=line.get_color(), markersize=5)
        thicknesses.add(thickness(run))
    t = f", thickness {thicknesses.pop():g} m" if len(thicknesses) == 1 and None not in thicknesses else ""
    return curves_done(fig, ax, xlabel, title, ylabel=f"load P [kN{t}]")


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
    fig = figure(w, h, layout=None)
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


def figure_events(run, label):
    """Interface cracks per strain bin (tension and shear stacked), spring events (failures, yields
    or full softenings, by the run's interface law) and the stress curve; for a group-loaded test
    per deflection bin, with the load curve."""
    fig = figure(7.0, 4.6)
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
    style(ax)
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


