"""Measurements on a finished run, as the laboratory takes them (docs/validation.md).

The functions take plain arrays (a history, the block positions of two frames), so they
are tested on synthetic curves; `interior_curve` reads them from an output folder.

- The interior strain is an extensometer inside the specimen: the slope of the block
  displacements against position, fitted over the blocks whose centroid starts in the
  middle half of the height, so the platen contacts are left out.
- The onset of non-linearity is where the stress-strain curve first falls 5 % below the
  straight line fitted through its 10-40 % part (before the peak).
- The post-peak displacement to a fraction f is the platen displacement from the peak to
  the first sample after it whose stress is below f times the peak.
- The energy dissipated per ligament area is the interfaces' dissipated work over the
  specimen's cross-section (width x thickness): in direct tension, the measured G_F.
"""

from __future__ import annotations

import numpy as np

from ..io.reader import Results
from ..config import tomllib
from ..fields import CRACKED, CRACKED_SHEAR


def interior_strains(x0: np.ndarray, x: np.ndarray, band=(0.25, 0.75)) -> tuple[float, float]:
    """Axial (y) and lateral (x) strain of the blocks whose centroid starts within ``band``
    (fractions of the height) from their initial positions ``x0`` (n, 2) to ``x`` (n, 2)."""
    y0 = x0[:, 1] - x0[:, 1].min()
    h = y0.max()
    mid = (y0 > band[0] * h) & (y0 < band[1] * h)
    u = x - x0
    ey = float(np.polyfit(x0[mid, 1], u[mid, 1], 1)[0])
    ex = float(np.polyfit(x0[mid, 0], u[mid, 0], 1)[0])
    return ey, ex


def interior_curve(res: Results) -> dict:
    """The interior strains of every frame of a run (frame 0 the reference), in the loading
    sense (compression and tension both positive): step, stress [Pa], axial and lateral
    strain (lateral: positive for expansion in compression, for contraction in tension)."""
    x0 = res.frame(0, fields=("position",))["position"]
    rows = []
    for k in range(res.n_frames):
        fr = res.frame(k, fields=("position",))
        ey, ex = interior_strains(x0, fr["position"])
        rows.append((fr["step"], fr["stress"], ey, ex))
    a = np.array(rows, dtype=float).reshape(-1, 4)
    sign = -1.0 if test_of(res) == "compression" else 1.0
    return {"step": a[:, 0], "stress": a[:, 1], "axial": sign * a[:, 2], "lateral": -sign * a[:, 3]}


def test_of(res: Results) -> str:
    """The run's loading.test ("compression", "tension", "none", ...), from its configuration."""
    return str(tomllib.loads(str(res.attrs.get("config", ""))).get("loading", {}).get("test", ""))


def peak_index(stress: np.ndarray) -> int:
    """The first sample of the largest stress."""
    return int(np.argmax(np.asarray(stress)))


def linear_part(stress: np.ndarray, strain: np.ndarray, lo: float = 0.1, hi: float = 0.4) -> tuple[float, float]:
    """(slope, intercept) of the straight line through the pre-peak samples whose stress lies
    between ``lo`` and ``hi`` times the peak (least squares)."""
    s, e = np.asarray(stress, dtype=float), np.asarray(strain, dtype=float)
    i = peak_index(s)
    pick = np.flatnonzero((s[: i + 1] >= lo * s[i]) & (s[: i + 1] <= hi * s[i]))
    if pick.size < 2:
        raise ValueError(f"fewer than two samples between {lo:.0%} and {hi:.0%} of the peak")
    slope, icpt = np.polyfit(e[pick], s[pick], 1)
    return float(slope), float(icpt)


def onset_fraction(stress: np.ndarray, strain: np.ndarray, drop: float = 0.05, lo: float = 0.1,
                   hi: float = 0.4) -> float:
    """The stress, as a fraction of the peak, where the curve first falls ``drop`` below the
    line through its ``lo``-``hi`` part (1.0: linear to the peak)."""
    s, e = np.asarray(stress, dtype=float), np.asarray(strain, dtype=float)
    i = peak_index(s)
    slope, icpt = linear_part(s, e, lo, hi)
    line = slope * e[: i + 1] + icpt
    below = np.flatnonzero((s[: i + 1] > hi * s[i]) & (s[: i + 1] < (1.0 - drop) * line))
    return float(s[below[0]] / s[i]) if below.size else 1.0


def interior_modulus(curve: dict, lo: float = 0.1, hi: float = 0.4) -> tuple[float, float]:
    """(E [Pa], nu) from the frames of `interior_curve`: the slopes of stress and of lateral
    strain against axial strain over the ``lo``-``hi`` part before the peak."""
    s, ea, el = curve["stress"], curve["axial"], curve["lateral"]
    i = peak_index(s)
    pick = np.flatnonzero((s[: i + 1] >= lo * s[i]) & (s[: i + 1] <= hi * s[i]))
    if pick.size < 2:
        raise ValueError(f"fewer than two frames between {lo:.0%} and {hi:.0%} of the peak")
    return float(np.polyfit(ea[pick], s[pick], 1)[0]), float(np.polyfit(ea[pick], el[pick], 1)[0])


def strain_at_peak(curve: dict, peak_step: float) -> float:
    """The interior axial strain at ``peak_step``, interpolated between the frames around it."""
    return float(np.interp(peak_step, curve["step"], curve["axial"]))


def post_peak_displacement(displacement: np.ndarray, stress: np.ndarray, fraction: float) -> float | None:
    """Platen displacement [m] from the peak to the first later sample below ``fraction`` of
    the peak; None if the stress never falls that far."""
    s, d = np.asarray(stress, dtype=float), np.asarray(displacement, dtype=float)
    i = peak_index(s)
    j = np.flatnonzero((np.arange(len(s)) > i) & (s < fraction * s[i]))
    return float(abs(d[j[0]] - d[i])) if j.size else None


def lowest_after_peak(stress: np.ndarray) -> float:
    """The lowest stress after the peak, as a fraction of the peak."""
    s = np.asarray(stress, dtype=float)
    i = peak_index(s)
    return float(s[i:].min() / s[i])


def crack_zones(ifaces: dict, position0: np.ndarray, mode: np.ndarray, inclined=(30.0, 60.0)) -> dict:
    """Where and how the cracks of a frame lie, for the failure modes of the end conditions.

    ``ifaces``: the static interface arrays (block_a, block_b, tangent), ``position0`` the
    blocks' initial positions (by global id), ``mode`` the frame's interface_mode. A crack
    is put at the mid-point of its two blocks' initial centroids; its orientation is its
    tangent's angle to the horizontal (0: a horizontal crack, 90: a vertical, axial split).
    The specimen's height is cut into thirds: the end zones (the outer thirds) and the middle.
    Returns the counts of cracks in each, the share of inclined cracks (angle within
    ``inclined`` degrees) and of shear cracks (mode CRACKED_SHEAR) in each.
    """
    cracked = np.asarray(mode) >= CRACKED
    a, b = ifaces["block_a"][cracked], ifaces["block_b"][cracked]
    mid = 0.5 * (position0[a] + position0[b])
    y = position0[:, 1]
    lo, hi = y.min(), y.max()
    rel = (mid[:, 1] - lo) / (hi - lo)
    t = ifaces["tangent"][cracked]
    angle = np.degrees(np.arctan2(np.abs(t[:, 1]), np.abs(t[:, 0])))
    slant = (angle >= inclined[0]) & (angle <= inclined[1])
    shear = np.asarray(mode)[cracked] == CRACKED_SHEAR
    out = {}
    for zone, pick in (("ends", (rel < 1 / 3) | (rel > 2 / 3)), ("middle", (rel >= 1 / 3) & (rel <= 2 / 3))):
        n = int(pick.sum())
        out[zone] = {"cracks": n, "inclined_share": float(slant[pick].mean()) if n else 0.0,
                     "shear_share": float(shear[pick].mean()) if n else 0.0,
                     "mean_angle_deg": float(angle[pick].mean()) if n else float("nan")}
    return out
