"""checkpoint.h5: the whole state of a run, keyed by global id, to restart on any rank count.

Written collectively: rank 0 builds the file in memory from what the others send and
writes it with `pdem.io.outdir.write_atomically` (``checkpoint.h5.part`` in one plain
write, fsync'ed, then renamed), so a kill at any moment leaves the previous checkpoint
readable, and a write that fails (disk full) is an OSError that removes the ``.part`` file
and leaves the previous checkpoint as it was.

It holds every persistent block and interface array under its field name
(`pdem.fields.BLOCK_ARRAYS`, `pdem.fields.IFACE_ARRAYS`), the history of touching contacts, the platens, step, time, the
run's peak so far, the platen speed of adaptive control, the history and the crack
events, and the effective configuration.
The attribute ``sha256`` is a digest of all of that, made when it is written and checked
when it is read: a checkpoint whose content does not match it (a corrupted file) is
refused, as is one of another ``format`` or pdem version.

Test hook: with ``PDEM_TEST_PAUSE_IN_CHECKPOINT=<seconds>`` in the environment, rank 0
sleeps that long after ``checkpoint.h5.part`` is complete and before the rename, so a test
can kill the run inside a checkpoint write (tests/cli/test_faults.py). Unset, it costs
nothing.
"""

from __future__ import annotations

import hashlib
import os
import time

import numpy as np

from .. import __version__
from ..errors import InputError
from ..parallel import comm as mpi
from ..fields import BLOCK_ARRAYS, IFACE_ARRAYS, concat_rows
from ..state import take_blocks, take_ifaces
from .outdir import write_atomically

FORMAT = 7  # 2: with the sha256 digest of the content; 3: the scalars of `Simulation.scalars`, all of them;
# 4: the arrays under the names of pdem/fields.py (block_id, interface_id, block_a, ...); 5: the tangential
# springs' displacements (platen_ut, contact_ut, contacts/ut) and the interface laws' state (tensile_strength,
# cohesion, yielded, plastic_normal, plastic_shear, plastic_slip); 6: the fields of a `fields.FeatureDim`
# zero-width where the job does not use them (platen_ut, contact_ut, contacts/ut (m, 1) or (m, 0), yielded,
# inelastic), strength_factor in place of tensile_strength and cohesion
# 7: the lateral gauge (blocks/gauge) and the state of lateral control (control_gauge, control_time,
# control_error, control_updates)
CONTACT_KEYS = ("key", "amax", "fnmax", "ut")  # the history of the touching candidate pairs
SAME_SECTIONS = ("specimen", "material", "contact")
GROUPS = ("blocks", "interfaces", "contacts", "platens", "history", "events")


def write_checkpoint(sim, path: str):
    """Write the state of ``sim`` (collective)."""
    b, f = sim.model.blocks, sim.model.ifaces
    no = b.n_owned
    blocks = take_blocks(b, np.arange(no))
    ifaces = take_ifaces(f, np.nonzero(sim.canonical)[0])
    c = sim.contacts
    own = (c.amax > 0) & (c.ia < no)
    contacts = (c.key[own], c.amax[own], c.fnmax[own], c.ut[own])
    events, _ = sim.gathered_events(0, root_only=True)
    parts = (blocks, ifaces, contacts)
    allp = mpi.gather(sim.comm, parts)
    if sim.rank == 0:
        import h5py
        # built in memory, then written with one plain write: a full disk is an OSError here,
        # and never leaves HDF5 holding a half-written file
        ck = _content(sim, allp, events)
        ck["attrs"]["sha256"] = _digest(ck)
        with h5py.File(f"checkpoint-{id(sim)}", "w", driver="core", backing_store=False) as h5:
            for key, val in ck["attrs"].items():
                h5.attrs[key] = val
            for group in GROUPS:
                g = h5.create_group(group)
                for key, val in ck[group].items():
                    g[key] = val
            h5.flush()
            image = h5.id.get_file_image()
        write_atomically(path, image, before_rename=_test_pause)
    mpi.barrier(sim.comm)


def _test_pause():
    pause = float(os.environ.get("PDEM_TEST_PAUSE_IN_CHECKPOINT") or 0)
    if pause > 0:
        time.sleep(pause)


def _content(sim, allp, events) -> dict:
    """What a checkpoint holds, from the parts ``allp`` gathered on rank 0, in the form
    `read_checkpoint` gives back (attrs, then one dict of arrays per group)."""
    attrs = {"format": FORMAT, "pdem_version": __version__, "config": sim.job.to_toml(), "n_ranks": sim.size}
    attrs.update(sim.scalars())
    return {
        "attrs": attrs,
        "blocks": {key: concat_rows([p[0][key] for p in allp]) for key in BLOCK_ARRAYS + ("shape_count", "shape_xy")},
        "interfaces": {key: concat_rows([p[1][key] for p in allp]) for key in IFACE_ARRAYS},
        "contacts": {key: concat_rows([p[2][j] for p in allp]) for j, key in enumerate(CONTACT_KEYS)},
        "platens": {"level": np.asarray(sim.model.platens.level), "velocity": np.asarray(sim.model.platens.velocity)},
        "history": {key: np.asarray(vals, dtype=float) for key, vals in sim.history.items()},
        "events": {key: np.asarray(vals) for key, vals in events.items()},
    }


def _load(h5) -> dict:
    ck = {"attrs": dict(h5.attrs)}
    for group in GROUPS:
        ck[group] = {k: v[()] for k, v in h5[group].items()}
    return ck


def _digest(ck: dict) -> str:
    """SHA-256 of a checkpoint's content (every array, the scalars and the configuration)."""
    h = hashlib.sha256()
    attrs = ck["attrs"]
    head = ("format", "pdem_version", "config", "n_ranks")
    for key in head + tuple(sorted(k for k in attrs if k not in head and k != "sha256")):
        val = attrs.get(key)  # as written (Python values) or as read back (NumPy scalars)
        val = val if val is None or isinstance(val, str) else np.asarray(val).item()
        h.update(f"{key}={val!r};".encode())
    for group in GROUPS:
        for key in sorted(ck[group]):
            a = np.ascontiguousarray(ck[group][key])
            h.update(f"{group}/{key}:{a.dtype.str}{a.shape};".encode())
            h.update(a.tobytes())
    return h.hexdigest()


def read_checkpoint(path: str) -> dict:
    """The content of a checkpoint as plain arrays; refuses (`InputError`) a missing,
    unreadable, truncated or corrupted file and one of another format or pdem version."""
    import h5py
    try:
        h5 = h5py.File(path, "r")
    except FileNotFoundError:
        raise InputError(f"{path}: no such checkpoint") from None
    except OSError as exc:
        raise InputError(f"{path}: not a readable checkpoint ({exc})") from None
    try:
        with h5:
            fmt = h5.attrs.get("format")
            if fmt is None:
                raise InputError(f"{path}: not a pdem checkpoint (no format)")
            if fmt != FORMAT:
                raise InputError(f"{path}: format {fmt}, this pdem reads format {FORMAT}")
            if h5.attrs.get("pdem_version") != __version__:
                raise InputError(f"{path}: written by pdem {h5.attrs.get('pdem_version')}, "
                                 f"this is pdem {__version__}")
            ck = _load(h5)
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as exc:
        raise InputError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from None
    if ck["attrs"].get("sha256") != _digest(ck):
        raise InputError(f"{path}: corrupted checkpoint (its content does not match the sha256 written with it)")
    return ck


def _as_lists(v):
    """Tuples (nested, as in outline_points) as the lists TOML reads back."""
    return [_as_lists(x) for x in v] if isinstance(v, (tuple, list)) else v


def check_compatible(ck: dict, job, path: str):
    """The specimen, material and contact sections must be those the checkpoint was run with."""
    from ..config import tomllib
    saved = tomllib.loads(ck["attrs"]["config"])
    now = job.as_dict()
    for section in SAME_SECTIONS:
        a = {k: _as_lists(v) for k, v in now[section].items()}
        if saved.get(section) != a:
            diff = [k for k in a if saved.get(section, {}).get(k) != a[k]]
            raise InputError(f"{path}: the job's [{section}] differs from the checkpoint's "
                             f"({', '.join(diff)}); a restart continues the same specimen")
