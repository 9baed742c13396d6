"""``pdem plot DIR`` on a sweep folder (`pdem.study.sweep`): the stress–strain curves of every
finished point overlaid and coloured by the swept value, and the peak stress against each
swept key, averaged over the seeds (keys named ``*.seed``) with their spread (one standard
deviation) as error bars. Figures are built without pyplot, as in `pdem.plot.style`.
"""

from __future__ import annotations

import os

import numpy as np

from ..study.sweep import SweepTable, read_sweep
from .data import Run
from .style import curves_done, figure, style


def _varied(table: SweepTable) -> list:
    """The swept keys that take more than one value."""
    return [k for k in table.keys if len({repr(v) for v in table.column(k)}) > 1]


def _is_seed(key: str) -> bool:
    return key.rsplit(".", 1)[-1].endswith("seed")


def _numeric(values) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def colour_key(table: SweepTable) -> str | None:
    """The key the curves are coloured by: the first varied key that is not a seed."""
    keys = _varied(table)
    plain = [k for k in keys if not _is_seed(k)]
    return (plain or keys or [None])[0]


def peak_groups(table: SweepTable, key: str) -> dict:
    """{values of the other non-seed varied keys: (x values, mean peak [Pa], std [Pa], n)}
    for the finished points, x sorted; the spread is over the seeds (and any constant)."""
    others = [k for k in _varied(table) if k != key and not _is_seed(k)]
    groups: dict = {}
    for r in table.rows:
        if r["status"] != "done" or r.get("peak_stress_Pa") is None:
            continue
        g = tuple(r[k] for k in others)
        groups.setdefault(g, {}).setdefault(r[key], []).append(r["peak_stress_Pa"])
    out = {}
    for g, by_x in groups.items():
        xs = sorted(by_x, key=lambda v: (not isinstance(v, (int, float)), v))
        out[g] = (xs, np.array([np.mean(by_x[x]) for x in xs]), np.array([np.std(by_x[x]) for x in xs]),
                  [len(by_x[x]) for x in xs])
    return {"others": others, "groups": out}


def figure_curves(table: SweepTable, runs: dict):
    """Stress–strain of every finished point (``runs``: name -> `pdem.plot.data.Run`), coloured by
    `colour_key` (a colour bar for numbers, a legend otherwise)."""
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import LogNorm, Normalize

    fig = figure()
    ax = fig.add_subplot()
    key = colour_key(table)
    rows = [r for r in table.rows if r["name"] in runs]
    values = [r[key] for r in rows] if key else [0] * len(rows)
    cmap = colormaps["viridis"]
    if key and _numeric(values):
        lo, hi = min(values), max(values)
        norm = (LogNorm(lo, hi) if lo > 0 and hi > 10 * lo else Normalize(lo, hi if hi > lo else lo + 1))
        colour = lambda v: cmap(0.9 * norm(v))  # noqa: E731 - the top of viridis is too light
        fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=ax, label=key, shrink=0.8)
        label = lambda r: None  # noqa: E731
    else:
        levels = sorted({repr(v) for v in values})
        colour = lambda v: cmap(0.9 * levels.index(repr(v)) / max(1, len(levels) - 1))  # noqa: E731
        seen = set()

        def label(r):
            v = repr(r[key]) if key else ""
            if v in seen:
                return None
            seen.add(v)
            return f"{key} = {r[key]}" if key else r["name"]
    for r, v in zip(rows, values):
        h = runs[r["name"]].history
        ax.plot(h["strain"] * 1e3, h["stress"] / 1e6, color=colour(v), linewidth=1.2, label=label(r))
    has_labels = bool(ax.get_legend_handles_labels()[1])
    if not has_labels:
        ax.legend = lambda *a, **k: None  # a colour bar instead
    return curves_done(fig, ax, "strain [10$^{-3}$]", f"sweep: {len(rows)} points, coloured by {key}")


def figure_peak(table: SweepTable, key: str):
    """Peak stress [MPa] against ``key``: one line per combination of the other swept keys,
    error bars the spread over the seeds."""
    fig = figure(5.6, 4.2)
    ax = fig.add_subplot()
    pg = peak_groups(table, key)
    numeric = _numeric(table.column(key))
    for g, (xs, mean, std, n) in pg["groups"].items():
        x = np.asarray(xs, dtype=float) if numeric else np.arange(len(xs))
        label = ", ".join(f"{k} = {v}" for k, v in zip(pg["others"], g)) or None
        ax.errorbar(x, mean / 1e6, yerr=std / 1e6 if max(n) > 1 else None, marker="o", capsize=3, label=label)
        if not numeric:
            ax.set_xticks(x, [str(v) for v in xs])
    if numeric:
        vals = [v for v in table.column(key)]
        if min(vals) > 0 and max(vals) > 10 * min(vals):
            ax.set_xscale("log")
    ax.set_xlabel(key)
    ax.set_ylabel("peak stress [MPa]")
    ax.set_ylim(bottom=0)
    seeds = [k for k in _varied(table) if _is_seed(k)]
    ax.set_title(f"peak stress against {key}" + (f" (mean ± sd over {', '.join(seeds)})" if seeds else ""))
    if any(lab for lab in ax.get_legend_handles_labels()[1]):
        ax.legend(frameon=False, fontsize=8)
    style(ax)
    return fig


def plot_sweep(out: str, folder: str | None, formats, dpi, save) -> list:
    """Draw the figures of the sweep folder ``out`` into ``folder`` (default out/plots)."""
    table = read_sweep(out)
    folder = folder or os.path.join(out, "plots")
    runs = {r["name"]: Run(os.path.join(out, r["name"])) for r in table.rows if r["status"] == "done"}
    written = []
    if runs:
        written += save(figure_curves(table, runs), folder, "sweep-stress-strain", formats, dpi)
        for key in _varied(table):
            if not _is_seed(key):
                stem = "sweep-peak-" + key.replace(".", "-")
                written += save(figure_peak(table, key), folder, stem, formats, dpi)
    else:
        print(f"pdem: {out}: no finished point to plot")
    return written
