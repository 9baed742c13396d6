"""checkpoint.h5: the whole state of a run, keyed by global id, to restart on any rank count.

Layout (format 8). Every table is stored in global-id order, so the file does not depend
on the rank count that wrote it:

- ``/blocks/<field>`` (n rows, by ``block_id``): every persistent block array
  (`pdem.fields.BLOCK_ARRAYS`), ``shape_count`` (n,) and ``shape_xy`` (the vertices of the
  blocks in that order);
- ``/interfaces/<field>`` (k rows, by ``interface_id``): `pdem.fields.IFACE_ARRAYS`;
- ``/contacts/key, amax, fnmax, ut`` (c rows, by key = block_a * n + block_b): the history
  of the touching candidate pairs (ut (c, 1) with friction_model = 'spring', else (c, 0));
- a field of a `pdem.fields.FeatureDim` that the job does not use is a zero-width dataset
  ((n, 0) or (k, 0)), which is neither routed nor read, only shaped;
- ``/platens/level, velocity``, ``/history/<column>``, ``/events/batch_end, batch_sha256``
  (the digests of checkpoint-events.bin, `pdem.io.events`, which holds the crack events);
- ``/digests/blocks`` (one SHA-256 per chunk of ``chunk_rows`` block rows, over their fields
  and vertices), ``/digests/interfaces`` (per chunk of interface rows), ``/digests/contacts``
  (over the contacts whose block A lies in each block chunk), ``/digests/vertex_count`` and
  ``/digests/contact_count`` (per block chunk: where a reader finds those rows);
- attributes: ``format``, ``pdem_version``, ``config`` (the effective job), the run's
  scalars (`Simulation.scalars`), the row counts, ``chunk_rows``, what a restart needs of
  the specimen instead of building it again (``bounds``, ``mean_size``, ``dt_critical``,
  ``groups``, ``cmod_gauge``), ``features`` (`pdem.fields.job_features`: the widths of the
  FeatureDim fields), ``events_count``, ``n_ranks`` and ``writer`` (for information only), and
  ``header_sha256``, a digest of every attribute but those two and of the small datasets.

Writing is collective: `pdem.io.checkpoint_write`.

Reading (`read_header`, `read_checkpoint`; a restart reads slabs, `pdem.io.restart`) checks
the header digest and the digest of every chunk it reads: a checkpoint whose content does
not match (a corrupted file) is refused with one line, as is one of another ``format`` or
pdem version.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np

from .. import __version__
from ..config import tomllib
from ..errors import InputError
from ..fields import BLOCK_FIELDS, INTERFACE_FIELDS, SPRINGS, STICK, trailing

FORMAT = 8  # 2: with the sha256 digest of the content; 3: the scalars of `Simulation.scalars`, all of them;
# 4: the arrays under the names of pdem/fields.py (block_id, interface_id, block_a, ...); 5: the tangential
# springs' displacements (platen_ut, contact_ut, contacts/ut) and the interface laws' state (tensile_strength,
# cohesion, yielded, plastic_normal, plastic_shear, plastic_slip); 6: the fields of a `fields.FeatureDim`
# zero-width where the job does not use them (platen_ut, contact_ut, contacts/ut (m, 1) or (m, 0), yielded,
# inelastic), strength_factor in place of tensile_strength and cohesion; 7: the lateral gauge (blocks/gauge)
# and the state of lateral control (control_gauge, control_time, control_error, control_updates); 8: written
# collectively, digests per chunk of rows (/digests), the crack events in checkpoint-events.bin, the
# specimen's constants (bounds, mean_size, dt_critical, groups, the CMOD gauge) so that a restart does not
# build the specimen again, and the job's features (the widths of the FeatureDim fields)
CHUNK_ROWS = 65536  # rows per digest chunk (and per unit of a rank's share of the rows), at most
MIN_CHUNK_ROWS = 1024  # ... and at least
MIN_CHUNKS = 64  # smaller chunks below MIN_CHUNKS x CHUNK_ROWS blocks (`chunk_rows_for`)
CONTACT_KEYS = ("key", "amax", "fnmax", "ut")  # the history of the touching candidate pairs
SAME_SECTIONS = ("specimen", "material", "contact")
INFO_ATTRS = ("n_ranks", "writer", "header_sha256")  # not in the header digest
DIGEST = (np.uint8, (32,))


def block_columns(features: dict) -> dict:
    """name -> (dtype, trailing shape) of the /blocks datasets but shape_xy, in a job of
    ``features`` (`fields.job_features`: a `fields.FeatureDim` field the job does not use is
    (n, 0))."""
    cols = {f.name: (np.dtype(f.dtype), trailing(f, features)) for f in BLOCK_FIELDS}
    cols["shape_count"] = (np.dtype(np.int64), ())
    return cols


def iface_columns(features: dict) -> dict:
    """name -> (dtype, trailing shape) of the /interfaces datasets."""
    return {f.name: (np.dtype(f.dtype), trailing(f, features)) for f in INTERFACE_FIELDS}


def contact_columns(features: dict) -> dict:
    """name -> (dtype, trailing shape) of the /contacts datasets (ut (c, 1) with friction_model
    = 'spring', else (c, 0))."""
    f8 = np.dtype(np.float64)
    return {"key": (np.dtype(np.int64), ()), "amax": (f8, ()), "fnmax": (f8, ()),
            "ut": (f8, (int(bool(features.get(STICK))),))}


def saved_features(attrs: dict) -> dict:
    """The `fields.job_features` a checkpoint was written with (its attribute ``features``)."""
    return {key: (int(val) if key == SPRINGS else bool(val)) for key, val in json.loads(attrs["features"]).items()}


def cmod_json(gauge) -> str:
    """The CMOD gauge of a model (`gauges.CmodGauge`: blocks, points and offsets, exactly:
    JSON keeps a float's shortest repr) as the attribute ``cmod_gauge``; "" for none."""
    if gauge is None:
        return ""
    return json.dumps({"block_id": [int(g) for g in gauge.block_id], "points": np.asarray(gauge.points).tolist(),
                       "offset": np.asarray(gauge.offset).tolist()})


def chunk_sha256(columns: dict, extra: np.ndarray | None = None) -> bytes:
    """SHA-256 of one chunk of rows: every column (name order), then ``extra`` (the chunk's
    vertices), each with its name, dtype and trailing shape."""
    h = hashlib.sha256()
    for name in sorted(columns):
        a = np.ascontiguousarray(columns[name])
        h.update(f"{name}:{a.dtype.str}{a.shape[1:]};".encode())
        h.update(a.tobytes())
    if extra is not None:
        a = np.ascontiguousarray(extra, dtype=np.float64)
        h.update(b"shape_xy;")
        h.update(a.tobytes())
    return h.digest()


def _plain(val):
    """An attribute as written (Python values) or as read back (NumPy scalars), for a digest."""
    if val is None or isinstance(val, (str, bytes)):
        return val
    a = np.asarray(val)
    return a.item() if a.ndim == 0 else a.tolist()


def header_sha256(attrs: dict, small: dict) -> str:
    """Digest of the attributes (but `INFO_ATTRS`) and of the small datasets ``small``
    (path -> array): platens, history, the events' batches and the contacts per chunk."""
    h = hashlib.sha256()
    for key in sorted(k for k in attrs if k not in INFO_ATTRS):
        h.update(f"{key}={_plain(attrs[key])!r};".encode())
    for path in sorted(small):
        a = np.ascontiguousarray(small[path])
        h.update(f"{path}:{a.dtype.str}{a.shape};".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def chunk_digests(lo: int, hi: int, chunk: int, columns: dict, cut=None, extra=None, extra_ptr=None):
    """(chunks, 32) digests of the rows lo..hi-1 (columns hold them) in chunks of ``chunk``;
    ``cut``: row limits per chunk when they are not lo + j chunk (contacts per block chunk)."""
    starts = np.arange(lo, hi, chunk)
    out = np.zeros((len(starts), 32), dtype=np.uint8)
    for j, a in enumerate(starts):
        b = min(a + chunk, hi)
        r0, r1 = (a - lo, b - lo) if cut is None else (cut[j], cut[j + 1])
        sel = {k: v[r0:r1] for k, v in columns.items()}
        xy = None if extra is None else extra[extra_ptr[r0]:extra_ptr[r1]]
        out[j] = np.frombuffer(chunk_sha256(sel, xy), dtype=np.uint8)
    return out

def chunk_rows_for(n: int) -> int:
    """Rows per digest chunk of a checkpoint of n blocks: `CHUNK_ROWS`, halved (down to
    `MIN_CHUNK_ROWS`) while there are fewer than `MIN_CHUNKS` chunks of blocks. A rank holds
    whole chunks while the file is written or read (ceil(chunks / P) of them at most, so
    N/P + one chunk): with one 65,536-row chunk, one rank would hold every row of a specimen
    of up to 65,536 blocks. The size depends on n alone, so the file does not depend on the
    rank count."""
    rows = CHUNK_ROWS
    while rows > MIN_CHUNK_ROWS and -(-n // rows) < MIN_CHUNKS:
        rows //= 2
    return rows


# ---------------------------------------------------------------------- reading


def _open(path: str):
    import h5py
    try:
        return h5py.File(path, "r")
    except FileNotFoundError:
        raise InputError(f"{path}: no such checkpoint") from None
    except OSError as exc:
        raise InputError(f"{path}: not a readable checkpoint ({exc})") from None


READ_ERRORS = (OSError, KeyError, ValueError, TypeError, RuntimeError)


def _header(h5, path: str) -> dict:
    fmt = h5.attrs.get("format")
    if fmt is None:
        raise InputError(f"{path}: not a pdem checkpoint (no format)")
    if fmt != FORMAT:
        raise InputError(f"{path}: format {fmt}, this pdem reads format {FORMAT}")
    if h5.attrs.get("pdem_version") != __version__:
        raise InputError(f"{path}: written by pdem {h5.attrs.get('pdem_version')}, this is pdem {__version__}")
    attrs = dict(h5.attrs)
    small = {}
    for group in ("platens", "history", "events"):
        for key, ds in h5[group].items():
            small[f"{group}/{key}"] = ds[()]
    for key in ("vertex_count", "contact_count"):
        small[f"digests/{key}"] = h5["digests"][key][()]
    if attrs.get("header_sha256") != header_sha256(attrs, small):
        raise InputError(f"{path}: corrupted checkpoint (its attributes or small datasets do not match the "
                         "header_sha256 written with them)")
    out = {"attrs": attrs, "platens": {}, "history": {}, "events": {}}
    for key, val in small.items():
        group, name = key.split("/")
        out.setdefault(group, {})[name] = val
    for key in ("vertex", "contact"):
        out[f"{key}_start"] = np.concatenate([[0], np.cumsum(small[f"digests/{key}_count"])]).astype(np.int64)
    return out


def read_header(path: str) -> dict:
    """The attributes and small datasets of a checkpoint ({"attrs", "platens", "history",
    "events", "digests", "vertex_start", "contact_start"}: the first vertex and contact row
    of each chunk of blocks), checked against ``header_sha256``; refuses (`InputError`,
    one line) a missing, unreadable or corrupted file and one of another format or version."""
    h5 = _open(path)
    try:
        with h5:
            return _header(h5, path)
    except READ_ERRORS as exc:
        raise InputError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from None


def _rows(ds, lo: int, hi: int) -> np.ndarray:
    """Rows lo..hi-1 of a dataset; a zero-width one ((n, 0): a field the job does not use)
    is not read, only shaped."""
    if hi <= lo or ds.size == 0:
        return np.zeros((max(int(hi) - int(lo), 0),) + ds.shape[1:], dtype=ds.dtype)
    return ds[lo:hi]


def read_slab(h5, head: dict, lo: int, hi: int, ilo: int, ihi: int, path: str):
    """The rows of block chunks lo..hi-1 (with their vertices and contacts) and interface
    chunks ilo..ihi-1 of an open checkpoint, each chunk checked against its digest.

    Returns (blocks, shape_xy, interfaces, contacts), dicts of arrays; raises `InputError`
    naming the first chunk that does not match."""
    a = head["attrs"]
    features, chunk = saved_features(a), int(a["chunk_rows"])
    blocks = {name: _rows(h5["blocks"][name], lo, hi) for name in block_columns(features)}
    counts = blocks["shape_count"]
    vptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    j0, j1 = lo // chunk, -(-hi // chunk)
    v0 = int(head["vertex_start"][j0])
    xy = h5["blocks"]["shape_xy"][v0:v0 + vptr[-1]]
    ifaces = {name: _rows(h5["interfaces"][name], ilo, ihi) for name in iface_columns(features)}
    cs = head["contact_start"]
    contacts = {name: _rows(h5["contacts"][name], cs[j0], cs[j1]) for name in CONTACT_KEYS}
    checks = (("blocks", lo, hi, blocks, None, xy, vptr), ("interfaces", ilo, ihi, ifaces, None, None, None),
              ("contacts", lo, hi, contacts, cs[j0:j1 + 1] - cs[j0], None, None))
    for name, r0, r1, cols, cut, extra, ptr in checks:
        if r1 <= r0:
            continue
        want = h5["digests"][name][r0 // chunk:-(-r1 // chunk)]
        got = chunk_digests(r0, r1, chunk, cols, cut=cut, extra=extra, extra_ptr=ptr)
        bad = np.nonzero(np.any(want != got, axis=1))[0]
        if len(bad):
            j = r0 // chunk + int(bad[0])
            what = "block" if name != "interfaces" else "interface"
            raise InputError(f"{path}: corrupted checkpoint (chunk {j} of /{name}, {what} rows {j * chunk} to "
                             f"{min((j + 1) * chunk, a['n_blocks' if name != 'interfaces' else 'n_interfaces']) - 1}, "
                             "does not match its sha256)")
    return blocks, xy, ifaces, contacts


def read_checkpoint(path: str) -> dict:
    """The whole content of a checkpoint as plain arrays (one process: tools and tests),
    every chunk checked: {"attrs", "blocks" (with shape_count, shape_xy), "interfaces",
    "contacts", "platens", "history", "events"}. Refuses (`InputError`, one line) a missing,
    unreadable, truncated or corrupted file and one of another format or pdem version."""
    h5 = _open(path)
    try:
        with h5:
            head = _header(h5, path)
            a = head["attrs"]
            blocks, xy, ifaces, contacts = read_slab(h5, head, 0, int(a["n_blocks"]), 0, int(a["n_interfaces"]),
                                                     path)
    except InputError:
        raise
    except READ_ERRORS as exc:
        raise InputError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from None
    blocks["shape_xy"] = xy
    return {**head, "blocks": blocks, "interfaces": ifaces, "contacts": contacts}


def _as_lists(v):
    """Tuples (nested, as in outline_points) as the lists TOML reads back."""
    return [_as_lists(x) for x in v] if isinstance(v, (tuple, list)) else v


def check_compatible(ck: dict, job, path: str):
    """The specimen, material and contact sections must be those the checkpoint was run with."""
    saved = tomllib.loads(ck["attrs"]["config"])
    now = job.as_dict()
    for section in SAME_SECTIONS:
        a = {k: _as_lists(v) for k, v in now[section].items()}
        if saved.get(section) != a:
            diff = [k for k in a if saved.get(section, {}).get(k) != a[k]]
            raise InputError(f"{path}: the job's [{section}] differs from the checkpoint's "
                             f"({', '.join(diff)}); a restart continues the same specimen")
