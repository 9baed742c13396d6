"""The figures' common frame: a matplotlib ``Figure`` built without pyplot (no global
state, no screen, the back end picked by the file name), the axes' style, and saving.
"""

from __future__ import annotations

import os


def figure(w=6.4, h=4.6, layout="constrained"):
    from matplotlib.figure import Figure
    return Figure(figsize=(w, h), layout=layout)


def style(ax):
    ax.grid(True, color="#dddddd", linewidth=0.6)
    ax.set_axisbelow(True)


def curves_done(fig, ax, xlabel, title, ylabel="stress [MPa]"):
    """Labels, limits from zero, legend and style of a curve figure."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.set_title(title)
    ax.legend(frameon=False)
    style(ax)
    return fig


def save(fig, folder, stem, formats, dpi):
    os.makedirs(folder, exist_ok=True)
    paths = []
    for ext in formats:
        path = os.path.join(folder, f"{stem}.{ext}")
        fig.savefig(path, dpi=dpi, bbox_inches="tight", pad_inches=0.08)
        print(path, flush=True)
        paths.append(path)
    return paths
