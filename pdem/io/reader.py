"""Reading an output folder back: results.h5 (layout in docs/output.md) and summary.json.

`Results` is the one reader: the Python API (`pdem.api.read_results`) and ``pdem plot``
(`pdem.plot.data.Run`, which adds what the figures need) use it. The history, the crack events,
the attributes of the file and of every frame are read when it is opened; the static
block and interface arrays and the frames are read on demand, one dataset at a time.
"""

from __future__ import annotations

import json
import os

import numpy as np

from ..errors import InputError
from . import outdir


class Results:
    """Read access to an output folder (results.h5 + summary.json).

    Raises `InputError` for a folder that does not exist, one without results.h5 and a
    results.h5 that cannot be read as one.

    Attributes
    ----------
    out_dir, path : str
        The folder and its results.h5.
    attrs : dict
        Attributes of results.h5 (pdem_version, config, source, n_ranks, writer, ...).
    history : dict of (s,) arrays
        The sampled history (time, strain, stress, energies, ...), by dataset name.
    events : dict of (e,) arrays
        The crack events (step, time, kind, mode, interface id, position, ...).
    summary : dict
        summary.json ({} if there is none).
    frame_names, frame_steps, frame_strains : (f,) lists / arrays
        Group name, step and strain of every frame, in order.
    interface_names : list of str
        The static interface datasets of the file (``/interfaces``).
    frame_deflections : (f,) array or None
        Deflection of every frame [m], for a group-loaded test (None otherwise).
    load, deflection, cmod : (s,) arrays or None
        A group-loaded test's load P [N, for the thickness t], deflection [m] and
        crack-mouth opening [m] (history columns ``load``, ``deflection``, ``cmod``; see
        docs/output.md, "Group-loaded tests"); None where the run has no such column.
    """

    def __init__(self, out_dir: str):
        self.out_dir = out_dir
        self.path = os.path.join(out_dir, outdir.RESULTS)
        if not os.path.isdir(out_dir):
            raise InputError(f"{out_dir}: no such folder")
        if not os.path.exists(self.path):
            raise InputError(f"{out_dir}: no results.h5 here")
        import h5py
        try:
            with h5py.File(self.path, "r") as h5:
                self.attrs = dict(h5.attrs)
                self.history = {k: v[()] for k, v in h5["history"].items()}
                self.events = {k: v[()] for k, v in h5["events"].items()}
                self.frame_names = sorted(h5["frames"].keys())
                self.interface_names = sorted(h5["interfaces"].keys())
                attrs = [h5["frames"][k].attrs for k in self.frame_names]
                self.frame_steps = np.array([a["step"] for a in attrs], dtype=float)
                self.frame_strains = np.array([a["strain"] for a in attrs], dtype=float)
                self.frame_deflections = (np.array([a["deflection"] for a in attrs], dtype=float)
                                          if attrs and all("deflection" in a for a in attrs) else None)
        except (OSError, KeyError) as exc:
            raise InputError(f"{self.path}: not a readable pdem results file ({exc})") from None
        sp = os.path.join(out_dir, outdir.SUMMARY)
        if os.path.exists(sp):
            with open(sp) as fh:
                self.summary = json.load(fh)
        else:
            self.summary = {}
        self._static = {}

    @property
    def n_frames(self) -> int:
        return len(self.frame_names)

    @property
    def group_loaded(self) -> bool:
        """Whether the run is a group-loaded test (it has a ``load`` history column)."""
        return "load" in self.history

    @property
    def load(self):
        return self.history.get("load")

    @property
    def deflection(self):
        return self.history.get("deflection")

    @property
    def cmod(self):
        return self.history.get("cmod")

    def _group(self, group: str, keys) -> dict:
        """Datasets ``keys`` (None: all) of a static group, read once and kept."""
        import h5py
        cache = self._static.setdefault(group, {})
        with h5py.File(self.path, "r") as h5:
            g = h5[group]
            for k in g.keys() if keys is None else keys:
                if k not in cache:
                    cache[k] = g[k][()]
            return {k: cache[k] for k in (g.keys() if keys is None else keys)}

    def blocks(self, keys=None) -> dict:
        """Static block arrays by global id (block_id, shape_ptr, shape_xy, mass, ...)."""
        return self._group("blocks", keys)

    def interfaces(self, keys=None) -> dict:
        """Static interface arrays by interface id (interface_id, block_a, block_b, width, ...)."""
        return self._group("interfaces", keys)

    def frame(self, k: int, fields=None) -> dict:
        """Arrays of frame ``k`` (negative from the end), sorted by id, and its attributes
        (step, time, strain, stress); ``fields``: the datasets to read (default: all)."""
        import h5py
        with h5py.File(self.path, "r") as h5:
            g = h5["frames"][self.frame_names[k]]
            if fields is None:
                out = {key: v[()] for key, v in g.items() if isinstance(v, h5py.Dataset)}
            else:
                out = {f: g[f][()] for f in fields}
            out.update(dict(g.attrs))
        return out


    def frame_ranks(self, k: int):
        """The rank that owned each block (by id) when frame ``k`` was written, or None for a
        frame without that record (the XDMF cell field ``rank``)."""
        import h5py
        with h5py.File(self.path, "r") as h5:
            g = h5["frames"][self.frame_names[k]]
            if "xdmf" not in g:
                return None
            n = len(g["position"])
            return g["xdmf"]["rank"][:n].astype(np.int64)


def read_results(out_dir: str) -> Results:
    """The `Results` of an output folder."""
    return Results(out_dir)
