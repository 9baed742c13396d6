"""checkpoint.h5: the whole state of a run, keyed by global id, to restart on any rank count.

Written collectively (rank 0 writes what the others send) to ``checkpoint.h5.part`` and
renamed, so a kill at any moment leaves the previous checkpoint readable. It holds every
persistent block and interface array (`state.BLOCK_ARRAYS`, `state.IFACE_ARRAYS`), the
history of touching contacts, the platens, step, time, the run's peak so far, the history
and the crack events, and the effective configuration.
"""

from __future__ import annotations

import os

import numpy as np

from .. import __version__
from ..errors import InputError
from ..state import BLOCK_ARRAYS, IFACE_ARRAYS, take_blocks, take_ifaces

FORMAT = 1
SCALARS = ("step_count", "time", "peak_stress", "strain_at_peak", "step_at_peak", "e0", "next_frame_strain",
           "framed_first_crack", "framed_peak_step")
SAME_SECTIONS = ("specimen", "material", "contact")


def write_checkpoint(sim, path: str):
    """Write the state of ``sim`` (collective)."""
    b, f = sim.model.blocks, sim.model.ifaces
    no = b.n_owned
    blocks = take_blocks(b, np.arange(no))
    ifaces = take_ifaces(f, np.nonzero(sim.canonical)[0])
    own = (sim.cand_amax > 0) & (sim.ca < no)
    contacts = (sim.cand_key[own], sim.cand_amax[own], sim.cand_fnmax[own])
    events, _ = sim.gathered_events(0, root_only=True)
    parts = (blocks, ifaces, contacts)
    allp = [parts] if sim.comm is None else sim.comm.gather(parts, root=0)
    if sim.rank == 0:
        import h5py
        tmp = path + ".part"
        with h5py.File(tmp, "w") as h5:
            h5.attrs["format"] = FORMAT
            h5.attrs["pdem_version"] = __version__
            h5.attrs["config"] = sim.job.to_toml()
            h5.attrs["n_ranks"] = sim.size
            for key in SCALARS:
                val = getattr(sim, key)
                h5.attrs[key] = 0.0 if val is None else val
            h5.attrs["e0_set"] = sim.e0 is not None
            g = h5.create_group("blocks")
            for key in BLOCK_ARRAYS + ("shape_count", "shape_xy"):
                g[key] = np.concatenate([p[0][key] for p in allp])
            g = h5.create_group("interfaces")
            for key in IFACE_ARRAYS:
                g[key] = np.concatenate([p[1][key] for p in allp])
            g = h5.create_group("contacts")
            for j, key in enumerate(("key", "amax", "fnmax")):
                g[key] = np.concatenate([p[2][j] for p in allp])
            g = h5.create_group("platens")
            g["level"] = sim.model.platens.level
            g["velocity"] = sim.model.platens.velocity
            g = h5.create_group("history")
            for key, vals in sim.history.items():
                g[key] = np.asarray(vals, dtype=float)
            g = h5.create_group("events")
            for key, vals in events.items():
                g[key] = vals
        os.replace(tmp, path)
    if sim.comm is not None:
        sim.comm.Barrier()


def read_checkpoint(path: str) -> dict:
    """The content of a checkpoint as plain arrays; refuses unreadable or foreign files."""
    import h5py
    try:
        h5 = h5py.File(path, "r")
    except FileNotFoundError:
        raise InputError(f"{path}: no such checkpoint") from None
    except OSError as exc:
        raise InputError(f"{path}: not a readable checkpoint ({exc})") from None
    with h5:
        if h5.attrs.get("format") != FORMAT:
            raise InputError(f"{path}: not a pdem checkpoint of format {FORMAT}")
        if h5.attrs.get("pdem_version") != __version__:
            raise InputError(f"{path}: written by pdem {h5.attrs.get('pdem_version')}, this is pdem {__version__}")
        ck = {"attrs": dict(h5.attrs)}
        for group in ("blocks", "interfaces", "contacts", "platens", "history", "events"):
            ck[group] = {k: v[()] for k, v in h5[group].items()}
    return ck


def check_compatible(ck: dict, job, path: str):
    """The specimen, material and contact sections must be those the checkpoint was run with."""
    from ..config import tomllib
    saved = tomllib.loads(ck["attrs"]["config"])
    now = job.as_dict()
    for section in SAME_SECTIONS:
        a = {k: list(v) if isinstance(v, tuple) else v for k, v in now[section].items()}
        if saved.get(section) != a:
            diff = [k for k in a if saved.get(section, {}).get(k) != a[k]]
            raise InputError(f"{path}: the job's [{section}] differs from the checkpoint's "
                             f"({', '.join(diff)}); a restart continues the same specimen")
