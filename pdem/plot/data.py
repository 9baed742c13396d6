"""What the figures of `pdem plot` draw, as plain functions of arrays: the peak, the
post-peak branch, the frames chosen, the events' strains, the world geometry, and `Run` (one
run's results.h5 with what the figures need). Tested on their own; no matplotlib.
"""

from __future__ import annotations

import os

import numpy as np

from ..config import tomllib
from ..errors import InputError
from ..io.reader import Results
from ..specimen.polygons import rotate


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


def thickness(run):
    """specimen.thickness of a run's effective job (None if it cannot be read)."""
    try:
        return float(tomllib.loads(str(run.attrs.get("config", "")))["specimen"]["thickness"])
    except (KeyError, ValueError, tomllib.TOMLDecodeError):
        return None


def interface_law(run) -> str:
    """material.interface_law of a run's effective job (its default, brittle, if the job does not say)."""
    try:
        material = tomllib.loads(str(run.attrs.get("config", ""))).get("material", {})
    except tomllib.TOMLDecodeError:
        return "brittle"
    return str(material.get("interface_law", "brittle"))
