"""Parameter studies: a sweep file, its points, running them, and the table of results.

A sweep file names the job it varies (``job = "paper-tension.toml"``, relative to the
sweep file) or holds the job's sections inline, and a ``[sweep]`` table of keys and value
lists, combined as a Cartesian product; the lists of a ``[sweep.zip]`` table vary
together (one axis of the product). Every point is validated before anything runs.

A point runs as a ``pdem run`` subprocess (through the user's MPI launcher when it has
more than one rank) into ``DIR/<point name>/``, from the point's job file
``DIR/<name>/job.toml``. ``DIR/<name>/sweep-point.json`` records the point's effective
job, status, error and wall time: a finished point whose effective job is unchanged is
skipped, a stopped or killed one resumes from its checkpoint (``pdem resume``). The table
(``DIR/sweep.csv``, ``DIR/sweep.json``) has one row per point: the swept values and the
numbers of its summary.json. See docs/sweeps.md.
"""

from __future__ import annotations

import csv
import itertools
import json
import os
import re
from dataclasses import dataclass, field

from ..config import build_job, tomllib
from ..config.schema import dump_toml
from ..errors import InputError
from .. import __version__
from ..io import outdir
from ..io.checkpoint import FORMAT

FINISHED = ("max_steps", "max_strain", "softened")  # stop reasons of a complete run
STAMP, LOG, JOB_FILE = "sweep-point.json", "sweep-point.log", "job.toml"
TABLE_CSV, TABLE_JSON = "sweep.csv", "sweep.json"
NUMBERS = ("peak_stress_Pa", "strain_at_peak", "final_stress_Pa", "final_strain", "peak_load_N",
           "deflection_at_peak_m", "cmod_at_peak_m", "specific_fracture_energy_J_per_m2", "cracked_interfaces",
           "energy_balance_error", "steps", "wall_s", "stop_reason", "state_sha256")


@dataclass
class Point:
    """One point of a sweep: its index, folder name, swept values and validated job."""
    index: int
    name: str
    values: dict            # "section.key" -> value
    data: dict              # the job's sections with the values applied (what job.toml holds)
    effective: str          # the effective job (defaults filled in) as TOML: unchanged -> not rerun


@dataclass
class Sweep:
    """A parsed, validated sweep file."""
    path: str
    keys: list              # the swept keys, in file order
    points: list = field(default_factory=list)


# ---------------------------------------------------------------- the sweep file

def _short(value) -> str:
    """A value as it reads in a folder name: 1e+07 -> 1e7, 'poisson-disk' -> poisson-disk."""
    if isinstance(value, float):
        text = f"{value:g}".replace("e+0", "e").replace("e+", "e").replace("e-0", "e-")
    else:
        text = str(value)
    return re.sub(r"[^\w.+-]+", "-", text).strip("-") or "x"


def point_names(keys: list, combos: list) -> list:
    """Readable folder names, ``cohesion=5e6_seed=1``: the key without its section unless two
    swept keys share that name; keys with a single value (constants of the sweep) are left
    out; ``p003-...`` when the names would clash or be too long."""
    varied = [j for j in range(len(keys)) if len({repr(c[j]) for c in combos}) > 1]  # one value: a constant
    tails = [keys[j].split(".", 1)[-1] for j in varied]
    labels = [t if tails.count(t) == 1 else keys[j].replace(".", "-") for j, t in zip(varied, tails)]
    names = ["_".join(f"{lab}={_short(c[j])}" for lab, j in zip(labels, varied)) for c in combos]
    if len(set(names)) < len(names) or any(len(n) > 120 for n in names):
        names = [f"p{i:03d}" + (f"-{n[:100]}" if n else "") for i, n in enumerate(names)]
    return [n or "base" for n in names]


def load_sweep(path: str) -> Sweep:
    """Read and validate a sweep file; raises `InputError` with one line per problem,
    naming the file, the point and the key."""
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(f"{path}: no such sweep file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, OSError) as exc:
        raise InputError(f"{path}: not a readable TOML sweep file: {exc}") from None
    base_dir = os.path.dirname(os.path.abspath(path))
    errors = []
    table = data.pop("sweep", None)
    job_ref = data.pop("job", None)
    if not isinstance(table, dict) or not table:
        raise InputError(f"{path}: expected a [sweep] table of keys and value lists, e.g. "
                         "\"material.cohesion\" = [5e6, 10e6]")
    if job_ref is not None:
        if not isinstance(job_ref, str):
            raise InputError(f"{path}: job = {job_ref!r}: expected the path of a job file (relative to the sweep file)")
        if data:
            errors.append(f"{path}: job = {job_ref!r} and inline sections ({', '.join(data)}): expected one of them")
        data, job_dir = read_job(job_ref if os.path.isabs(job_ref) else os.path.join(base_dir, job_ref),
                                 f"{path}: job = {job_ref!r}")
    else:
        job_dir = base_dir
        _absolute_mesh(data, job_dir)

    axes = []  # [(keys, [combo, ...])]: one axis per plain key, one for the zip table
    zipped = table.pop("zip", None)
    for key, values in table.items():
        if not isinstance(values, list) or not values:
            errors.append(f"{path}: [sweep] {key} = {values!r}: expected a non-empty list of values")
        elif key.count(".") != 1:
            errors.append(f"{path}: [sweep] {key}: expected section.key (e.g. \"material.cohesion\")")
        else:
            axes.append(([key], [(v,) for v in values]))
    if zipped is not None:
        lists = {k: v for k, v in zipped.items()} if isinstance(zipped, dict) else {}
        lengths = {k: len(v) for k, v in lists.items() if isinstance(v, list)}
        if not lists or len(lengths) < len(lists) or 0 in lengths.values():
            errors.append(f"{path}: [sweep.zip]: expected keys with non-empty lists of values")
        elif len(set(lengths.values())) > 1:
            errors.append(f"{path}: [sweep.zip]: the lists vary together and must have one length; got "
                          + ", ".join(f"{k} {n}" for k, n in lengths.items()))
        elif any(k.count(".") != 1 for k in lists):
            errors.append(f"{path}: [sweep.zip]: expected section.key names, got {', '.join(lists)}")
        else:
            axes.append((list(lists), list(zip(*lists.values()))))
    keys = [k for ks, _ in axes for k in ks]
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        errors.append(f"{path}: [sweep]: {', '.join(dup)} swept twice")
    if errors:
        raise InputError(errors)
    combos = [tuple(v for part in c for v in part) for c in itertools.product(*(vals for _, vals in axes))]
    names = point_names(keys, combos)
    return build_points(path, keys, [(n, data, job_dir, dict(zip(keys, c))) for n, c in zip(names, combos)])


def read_job(job_path: str, where: str) -> tuple[dict, str]:
    """A job file's sections (a relative mesh path made absolute) and its folder."""
    try:
        with open(job_path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(f"{where}: no such job file ({job_path})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, OSError) as exc:
        raise InputError(f"{where}: not a readable job file: {exc}") from None
    job_dir = os.path.dirname(os.path.abspath(job_path))
    _absolute_mesh(data, job_dir)
    return data, job_dir


def _absolute_mesh(data: dict, job_dir: str):
    spec = data.get("specimen")
    if isinstance(spec, dict) and isinstance(spec.get("file"), str) and spec["file"]:
        spec["file"] = os.path.normpath(os.path.join(job_dir, spec["file"]))  # job.toml lives elsewhere


def build_points(path: str, keys: list, specs: list) -> Sweep:
    """Validate the points ``specs`` = [(name, job sections, job folder, {"section.key": value})]
    into a `Sweep`; raises `InputError` with every problem, one line each, naming the point
    (a problem every point has is said once)."""
    errors = []
    sweep = Sweep(path=path, keys=keys)
    by_point = {}  # message with the point left out -> points
    for i, (name, data, job_dir, values) in enumerate(specs):
        point_data = {s: dict(v) if isinstance(v, dict) else v for s, v in data.items()}
        for key, v in values.items():
            section, k = key.split(".")
            if not isinstance(point_data.setdefault(section, {}), dict):
                errors.append(f"{path} [point {name}]: [sweep] {key}: {section} is not a section")
                continue
            point_data[section][k] = v
        where = f"{path} [point {name}]"
        try:
            job = build_job(point_data, source=where, base_dir=job_dir, check_files=True)
        except InputError as exc:
            for m in exc.messages:
                by_point.setdefault(m.replace(where, "\0", 1), []).append(where)
            continue
        sweep.points.append(Point(i, name, values, point_data, job.to_toml()))
    for m, wheres in by_point.items():
        errors += [m.replace("\0", f"{path} [every point]")] if len(wheres) == len(specs) > 1 else \
            [m.replace("\0", w) for w in wheres]
    if errors:
        raise InputError(errors)
    return sweep


def named_points(runs: dict, path: str = "<points>") -> Sweep:
    """A sweep of hand-named points, each its own job file and values, for studies that are
    not one Cartesian product (scripts/paper.py): ``{name: (job file, {"section.key": value})}``.
    The keys of the table are every key any point sets, in order of appearance."""
    keys, specs, cache = [], [], {}
    for name, (job_path, values) in runs.items():
        if job_path not in cache:
            cache[job_path] = read_job(job_path, f"{path} [point {name}]: job {job_path!r}")
        data, job_dir = cache[job_path]
        keys += [k for k in values if k not in keys]
        specs.append((name, data, job_dir, dict(values)))
    return build_points(path, keys, specs)


def job_text(point: Point) -> str:
    """The point's job file: the job's sections as given, with the swept values set."""
    return f"# point {point.name} of a pdem sweep\n" + dump_toml(point.data)


# ---------------------------------------------------------------- the state of a point

def read_json(path: str) -> dict:
    try:
        with open(path) as fh:
            return json.load(fh)
    except (OSError, ValueError):
        return {}


def write_json(path: str, data):
    tmp = outdir.part_name(path, os.getpid())  # array tasks of one sweep may write at once
    with open(tmp, "w") as fh:
        json.dump(data, fh, indent=1)
    os.replace(tmp, path)


def point_status(out: str, point: Point) -> tuple[str, dict, dict]:
    """(status, stamp, summary) of a point's folder. Status: 'done' (finished with this
    effective job), 'failed', 'stopped' (not finished, with a checkpoint), 'running' (in
    progress, or killed with the sweep), or 'pending' (nothing of this effective job)."""
    folder = os.path.join(out, point.name)
    stamp = read_json(os.path.join(folder, STAMP))
    if stamp.get("effective") != point.effective:
        return "pending", {}, {}
    summary = read_json(os.path.join(folder, outdir.SUMMARY))
    if summary.get("stop_reason") in FINISHED and stamp.get("status") in ("done", "running"):
        return "done", stamp, summary  # 'running': finished as the sweep was killed
    status = stamp.get("status", "pending")
    return ("stopped" if status == "done" else status), stamp, summary


def point_state(out: str, point: Point) -> str:
    """What a point needs: 'done' (nothing), 'resume' (from a checkpoint of this job) or 'run'."""
    status, _, _ = point_status(out, point)
    if status == "done":
        return "done"
    ckpt = os.path.join(out, point.name, outdir.CHECKPOINT)
    if status in ("stopped", "running") and os.path.exists(ckpt) and _resumable(ckpt):
        return "resume"
    return "run"


def _resumable(path: str) -> bool:
    """Whether this pdem can continue from the checkpoint at ``path``: one of its own format
    and version (a point stopped under an earlier pdem starts afresh instead of failing)."""
    import h5py

    try:
        with h5py.File(path, "r") as h5:
            return int(h5.attrs.get("format", -1)) == FORMAT and str(h5.attrs.get("pdem_version", "")) == __version__
    except (OSError, ValueError, TypeError):
        return False


# ---------------------------------------------------------------- the table

@dataclass
class SweepTable:
    """The results of a sweep: one row per point (name, status, error, swept values, the
    summary numbers `NUMBERS`), read from ``DIR/sweep.json`` or built from the folders."""
    out_dir: str
    keys: list
    rows: list

    def column(self, name: str) -> list:
        return [r.get(name) for r in self.rows]

    def dirs(self, status=("done",)) -> list:
        return [os.path.join(self.out_dir, r["name"]) for r in self.rows if r["status"] in status]


def collect(out: str, sweep: Sweep) -> SweepTable:
    """The table from the point folders (no run), written to DIR/sweep.csv and sweep.json."""
    rows = []
    for p in sweep.points:
        status, stamp, summary = point_status(out, p)
        row = {"name": p.name, "status": status, "error": stamp.get("error", "") if status == "failed" else ""}
        row.update(p.values)
        row.update({k: summary.get(k) for k in NUMBERS})
        rows.append(row)
    table = SweepTable(out, sweep.keys, rows)
    write_table(table, os.path.abspath(sweep.path))
    return table


def write_table(table: SweepTable, sweep_path: str = ""):
    cols = ["name", "status"] + table.keys + list(NUMBERS) + ["error"]
    tmp = outdir.part_name(os.path.join(table.out_dir, TABLE_CSV), os.getpid())
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in table.rows:
            w.writerow({k: "" if r.get(k) is None else r.get(k) for k in cols})
    os.replace(tmp, os.path.join(table.out_dir, TABLE_CSV))
    write_json(os.path.join(table.out_dir, TABLE_JSON), {"sweep": sweep_path, "keys": table.keys, "rows": table.rows})


def read_sweep(out: str) -> SweepTable:
    """A finished (or partly finished) sweep read back from DIR/sweep.json, without running."""
    path = os.path.join(out, TABLE_JSON)
    d = read_json(path)
    if not d or "rows" not in d:
        raise InputError(f"{out}: no readable {TABLE_JSON} here (not a pdem sweep folder?)")
    return SweepTable(out, list(d.get("keys", [])), list(d["rows"]))


def is_sweep_dir(path: str) -> bool:
    return os.path.isfile(os.path.join(path, TABLE_JSON)) and not os.path.isfile(os.path.join(path, outdir.RESULTS))
