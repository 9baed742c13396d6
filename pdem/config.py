"""Job files: TOML -> frozen, validated dataclasses.

The schema below is the single source of truth for every job key: its type, default,
unit, allowed range and one-line description. `docs/jobs.md` is generated from it
(`python -m pdem.config --markdown`), validation reads it, and the effective
configuration (defaults filled in) is written back as TOML into every output.

Errors are collected, not raised one by one: `load_job` reports every problem of a job
file at once, each on one line naming the file, the key, the value and what was expected.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import re
try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib
from dataclasses import dataclass, field
from typing import Any

from .checks import cross_key_errors
from .errors import InputError


@dataclass(frozen=True)
class Key:
    """One job-file key: type, default, unit, constraints and doc."""

    name: str
    kind: str  # float | int | str | bool | vec2 | vec4 | points | float-or-auto
    default: Any
    unit: str = "-"
    doc: str = ""
    choices: tuple = ()
    lo: float | None = None  # inclusive lower bound unless lo_open
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False


SCHEMA: dict[str, tuple[Key, ...]] = {
    "specimen": (
        Key("width", "float", 0.15, "m", "specimen width (x)", lo=0.0, lo_open=True),
        Key("height", "float", 0.30, "m", "specimen height (y, the loading axis)", lo=0.0, lo_open=True),
        Key("thickness", "float", 1.0, "m", "out-of-plane thickness t; masses, stiffnesses and forces scale with it", lo=0.0, lo_open=True),
        Key("n_blocks", "int", 626, "-", "number of blocks (seed points)", lo=2),
        Key("mean_block_size", "float", 0.0, "m", "if > 0, sets n_blocks = round(width*height / mean_block_size**2)", lo=0.0),
        Key("tessellation", "str", "voronoi", "-", "how seeds become polygons", choices=("voronoi", "delaunay-dual")),
        Key("seeding", "str", "poisson-disk", "-", "seed point distribution", choices=("poisson-disk", "uniform")),
        Key("aggregate_fraction", "float", 0.75, "-", "area fraction of the rigid aggregate core in each cell", lo=0.0, hi=1.0, lo_open=True, hi_open=True),
        Key("seed", "int", 1, "-", "random seed of the specimen generator", lo=0),
        Key("file", "str", "", "-", "meshio-readable polygon assembly (polygon/triangle/quad cells, optional integer cell data `fixed`); path relative to the job file; replaces the generator"),
        Key("outline", "str", "rectangle", "-", "specimen outline: width x height rectangle, disc of `diameter`, rectangle with a notch at mid-span from the bottom, or the convex polygon `outline_points` (voronoi only)", choices=("rectangle", "disc", "notched-beam", "polygon")),
        Key("diameter", "float", 0.0, "m", "disc diameter (0: width)", lo=0.0),
        Key("outline_segments", "int", 64, "-", "sides of the regular polygon that approximates a disc (even: flat edges at top and bottom)", lo=8, hi=4096),
        Key("notch_width", "float", 0.0, "m", "width of the notch of a notched beam, centred at x = width/2", lo=0.0),
        Key("notch_depth", "float", 0.0, "m", "depth of that notch from the bottom face y = 0", lo=0.0),
        Key("outline_points", "points", [], "m", "vertices [[x, y], ...] of a convex polygon outline (outline = 'polygon')"),
    ),
    "material": (
        Key("density", "float", 2400.0, "kg/m^3", "density of the block (aggregate + paste)", lo=0.0, lo_open=True),
        Key("young_modulus", "float", 20.7e9, "Pa", "Young's modulus E of the cement paste (Eq. 1)", lo=0.0, lo_open=True),
        Key("poisson_ratio", "float", 0.25, "-", "Poisson's ratio; G = E / (2 (1 + nu))", lo=-1.0, hi=0.5, lo_open=True, hi_open=True),
        Key("tensile_strength", "float", 6.9e6, "Pa", "tension cut-off sigma_t of a spring", lo=0.0, lo_open=True),
        Key("cohesion", "float", 13.8e6, "Pa", "cohesion C_s of the Mohr-Coulomb criterion (Eq. 3)", lo=0.0, lo_open=True),
        Key("friction", "float", 0.3, "-", "internal friction coefficient mu of a bond (Eq. 3)", lo=0.0),
        Key("springs_per_interface", "int", 4, "-", "spring pairs N per interface", lo=1, hi=16),
    ),
    "contact": (
        Key("a1", "float", 20.7e9, "Pa", "linear coefficient of the loading law F = t (a1 A / l0 + a2 A^2 / l0^3) (Eq. 11)", lo=0.0),
        Key("a2", "float", 20.7e12, "Pa", "quadratic coefficient of the loading law (Eq. 11)", lo=0.0),
        Key("reference_length", "float", 0.0254, "m", "l0 of the loading law; 0.0254 m (one inch) reproduces the paper's numbers in its own unit system", lo=0.0, lo_open=True),
        Key("unloading_factor", "float", 2.5, "-", "K of the unloading law (Eq. 12)", lo=1.0),
        Key("friction", "float", 0.3, "-", "dynamic friction coefficient mu_k between blocks (Eqs. 9, 13)", lo=0.0),
        Key("skin", "float", 0.1, "-", "Verlet skin of the candidate-pair list, as a fraction of the mean block size", lo=0.0, lo_open=True, hi=1.0),
    ),
    "loading": (
        Key("test", "str", "compression", "-", "loading protocol", choices=("compression", "tension", "none")),
        Key("platens", "str", "lubricated", "-", "end condition: contact with mu = 0, contact with platen_friction, or bonded to the platens (fixed = held laterally; glued = same, used for tension)", choices=("lubricated", "frictional", "fixed", "glued")),
        Key("platen_friction", "float", 0.3, "-", "friction coefficient between blocks and frictional platens", lo=0.0),
        Key("strain_rate", "float", 0.2, "1/s", "nominal strain rate; the two platens each move at strain_rate*height/2", lo=0.0, lo_open=True),
        Key("platen_velocity", "float", 0.0, "m/s", "if > 0, relative platen speed (overrides strain_rate)", lo=0.0),
        Key("ramp_time", "float", 2e-4, "s", "the platen speed ramps up linearly over this time", lo=0.0),
        Key("max_strain", "float", 0.01, "-", "stop when the nominal strain reaches this value", lo=0.0, lo_open=True),
        Key("stop_fraction", "float", 0.2, "-", "after the peak, stop when the stress falls below this fraction of the peak (0 disables)", lo=0.0, hi=1.0, hi_open=True),
        Key("control", "str", "constant", "-", "platen speed: constant (strain_rate or platen_velocity, after the ramp), or adaptive: after the ramp, every control_every steps the speed is multiplied by sqrt(target_ratio / R), R = kinetic / elastic energy, bounded by speed_growth and speed_cut and kept in [min_speed, max_speed] (docs/model.md, 'Speed control')", choices=("constant", "adaptive")),
        Key("target_ratio", "float", 1e-3, "-", "adaptive control: the kinetic-to-elastic energy ratio R the controller holds", lo=0.0, lo_open=True, hi=1.0),
        Key("control_every", "int", 50, "steps", "adaptive control: steps between speed updates", lo=1),
        Key("speed_growth", "float", 1.1, "-", "adaptive control: largest speed factor per update", lo=1.0, lo_open=True),
        Key("speed_cut", "float", 0.5, "-", "adaptive control: smallest speed factor per update", lo=0.0, hi=1.0, lo_open=True, hi_open=True),
        Key("min_speed", "float", 0.0, "m/s", "adaptive control: lowest relative platen speed (0: the constant protocol's speed, strain_rate*height or platen_velocity)", lo=0.0),
        Key("max_speed", "float", 0.0, "m/s", "adaptive control: highest relative platen speed (0: 20 times the constant protocol's speed)", lo=0.0),
    ),
    "solver": (
        Key("damping", "float-or-auto", "auto", "1/s", "mass-proportional damping alpha (C = alpha M, D = alpha I); 'auto' = 2 damping_ratio omega_1 with omega_1 = pi c / (2 height)", lo=0.0),
        Key("damping_ratio", "float", 0.5, "-", "damping ratio of the lowest axial mode used by damping = 'auto'", lo=0.0),
        Key("time_step", "float-or-auto", "auto", "s", "time step; 'auto' = safety_factor times the stable step of the stiffest block; a number must not exceed that stable step", lo=0.0, lo_open=True),
        Key("safety_factor", "float", 0.3, "-", "fraction of the critical time step used by time_step = 'auto'", lo=0.0, hi=1.0, lo_open=True),
        Key("max_steps", "int", 2_000_000, "-", "hard limit on the number of steps", lo=1),
        Key("gravity", "vec2", [0.0, 0.0], "m/s^2", "gravitational acceleration [gx, gy]"),
        Key("domain_margin", "float", 1.0, "-", "stop with an error when a block's centroid leaves the specimen's bounding box enlarged by this many specimen sizes on every side", lo=0.0, lo_open=True),
        Key("max_overlap", "float", 0.25, "-", "stop with an error when a contact overlap exceeds this fraction of the smaller block's area", lo=0.0, lo_open=True),
    ),
    "parallel": (
        Key("axis", "str", "auto", "-", "axis along which the specimen is cut into strips ('auto': the longest dimension)", choices=("auto", "x", "y")),
        Key("rebalance_threshold", "float", 1.2, "-", "re-cut the strips at the next rebuild when max/mean of the ranks' compute time exceeds this (0 disables)", lo=0.0),
        Key("rebalance_interval", "int", 2000, "steps", "measure the load imbalance over this many steps", lo=1),
    ),
    "output": (
        Key("history_every", "int", 50, "steps", "history sampling interval", lo=1),
        Key("frame_strain", "float", 0.0005, "-", "write a frame every time the nominal strain grows by this much (0 disables)", lo=0.0),
        Key("frame_every", "int", 0, "steps", "also write a frame every this many steps (0 disables)", lo=0),
        Key("frames", "bool", True, "-", "write /frames (first and last frame always, when true)"),
        Key("events", "bool", True, "-", "write the /events crack catalogue"),
        Key("checkpoint_every", "int", 0, "steps", "write checkpoint.h5 every this many steps (0: only at the end and on SIGTERM/SIGUSR1)", lo=0),
        Key("checkpoint_minutes", "float", 0.0, "min", "also write checkpoint.h5 every this many minutes of wall time (0 disables)", lo=0.0),
        Key("writer", "str", "auto", "-", "results.h5 writer: 'mpio' (collective, h5py built with MPI), 'serial' (gathered to rank 0), or 'auto' (mpio when available on several ranks)", choices=("auto", "mpio", "serial")),
    ),
}


# [[groups]]: blocks with a prescribed condition (docs/jobs.md, "Boundary conditions and outlines")
GROUP_KEYS: tuple[Key, ...] = (
    Key("name", "str", "", "-", "group name (letters, digits, '_', '-'); its history columns are group_<name>_fx, _fy, _ux, _uy"),
    Key("region", "vec4", [], "m", "select the blocks whose centroid lies in [xmin, ymin, xmax, ymax]"),
    Key("near", "vec2", [], "m", "select the `count` blocks whose centroids are nearest to [x, y]"),
    Key("count", "int", 1, "-", "number of blocks selected by `near`", lo=1),
    Key("cell_data", "str", "", "-", "select the blocks whose cell-data field of this name (in an imported specimen.file mesh) equals `value`"),
    Key("value", "float", 1.0, "-", "the cell-data value that `cell_data` selects"),
    Key("fixed", "bool", False, "-", "condition: the blocks do not move"),
    Key("velocity", "vec2", [], "m/s", "condition: the blocks move rigidly at [vx, vy] (ramped up over loading.ramp_time), rotation held"),
    Key("force", "vec2", [], "N", "condition: a constant external force [fx, fy] on the group, spread over its blocks by mass"),
    Key("components", "str", "xy", "-", "velocity components a fixed or velocity condition holds; the others stay free ('y' with fixed = true: a roller); rotation is held with 'xy' only", choices=("xy", "x", "y")),
)


@dataclass(frozen=True)
class Group:
    """One [[groups]] table: a selection of blocks and its condition (``kind``)."""

    name: str
    kind: str  # fixed | velocity | force
    region: tuple = ()
    near: tuple = ()
    count: int = 1
    cell_data: str = ""
    value: float = 1.0
    fixed: bool = False
    velocity: tuple = ()
    force: tuple = ()
    components: str = "xy"

    def as_dict(self) -> dict:
        d = {"name": self.name}
        d.update({"region": self.region} if self.region else
                 {"cell_data": self.cell_data, "value": self.value} if self.cell_data else
                 {"near": self.near, "count": self.count})
        d.update({"fixed": True} if self.kind == "fixed" else {self.kind: getattr(self, self.kind)})
        if self.components != "xy":
            d["components"] = self.components
        return d


def _groups(raw, source: str, errors: list) -> tuple:
    """Validate the [[groups]] array of tables; problems go to ``errors`` as groups[i].key lines."""
    if not isinstance(raw, list) or any(not isinstance(g, dict) for g in raw):
        errors.append(f"{source}: groups = {_describe(raw)}: expected [[groups]] tables (an array of tables)")
        return ()
    out, names = [], {}
    known = {k.name: k for k in GROUP_KEYS}
    for i, given in enumerate(raw):
        at = f"{source}: groups[{i}]"
        vals, ok = {}, True
        for k in given:
            if k not in known:
                close = difflib.get_close_matches(k, list(known), n=1)
                errors.append(f"{at}.{k}: unknown key{'; did you mean ' + repr(close[0]) + '?' if close else ''} "
                              f"(known keys: {', '.join(sorted(known))})")
                ok = False
        for key in GROUP_KEYS:
            if key.name in given:
                v, err = _check_value(key, given[key.name], f"{at}.{key.name}")
                if err:
                    errors.append(err)
                    ok = False
                    continue
                vals[key.name] = v
        name = vals.get("name", "")
        if "name" not in given:
            errors.append(f"{at}: no name; expected name = \"...\" (letters, digits, '_', '-')")
            ok = False
        elif "name" in vals and not re.fullmatch(r"[A-Za-z0-9_-]+", name):
            errors.append(f"{at}.name = {name!r}: expected letters, digits, '_' or '-' (it names history columns)")
            ok = False
        elif name in names:
            errors.append(f"{at}.name = {name!r}: already the name of groups[{names[name]}]")
            ok = False
        names.setdefault(name, i)
        selectors = [k for k in ("region", "near", "cell_data") if k in given]
        if len(selectors) != 1:
            errors.append(f"{at}: {'both ' + ' and '.join(selectors) if selectors else 'no selection'}; expected "
                          "exactly one of region = [xmin, ymin, xmax, ymax], near = [x, y] (with count = n) or "
                          "cell_data = \"field\" (with value = v)")
            ok = False
        if "value" in given and "cell_data" not in given:
            errors.append(f"{at}.value = {_describe(given['value'])}: value goes with cell_data = \"field\"")
            ok = False
        if "cell_data" in vals and not vals["cell_data"]:
            errors.append(f"{at}.cell_data = \"\": expected the name of a cell-data field of the mesh")
            ok = False
        if "count" in given and "near" not in given:
            errors.append(f"{at}.count = {_describe(given['count'])}: count goes with near = [x, y]")
            ok = False
        r = vals.get("region")
        if r and (r[0] >= r[2] or r[1] >= r[3]):
            errors.append(f"{at}.region = {list(r)}: expected [xmin, ymin, xmax, ymax] with xmin < xmax and ymin < ymax")
            ok = False
        conds = [k for k in ("fixed", "velocity", "force") if k in given and not (k == "fixed" and given[k] is False)]
        if len(conds) != 1:
            errors.append(f"{at}: {'both ' + ' and '.join(conds) if conds else 'no condition'}; expected exactly one "
                          "of fixed = true, velocity = [vx, vy] or force = [fx, fy]")
            ok = False
        if "components" in given and "force" in given:
            errors.append(f"{at}.components = {_describe(given['components'])}: goes with fixed or velocity, "
                          "not with force")
            ok = False
        if ok:
            out.append(Group(kind=conds[0], **vals))
    return tuple(out)


def _section_class(name: str, keys: tuple[Key, ...]):
    fields = []
    for k in keys:
        default = k.default
        if isinstance(default, list):
            fields.append((k.name, tuple, field(default=tuple(default))))
        else:
            fields.append((k.name, type(default), field(default=default)))
    return dataclasses.make_dataclass(name.capitalize() + "Config", fields, frozen=True)


SECTION_CLASSES = {name: _section_class(name, keys) for name, keys in SCHEMA.items()}


@dataclass(frozen=True)
class Job:
    """A validated job: one frozen dataclass per section, plus where it came from."""

    specimen: Any
    material: Any
    contact: Any
    loading: Any
    solver: Any
    parallel: Any
    output: Any
    source: str = "<defaults>"
    base_dir: str = "."
    groups: tuple = ()  # of Group

    def as_dict(self) -> dict:
        d = {name: dataclasses.asdict(getattr(self, name)) for name in SCHEMA}
        if self.groups:
            d["groups"] = [g.as_dict() for g in self.groups]
        return d

    def to_toml(self) -> str:
        return dump_toml(self.as_dict())

    @property
    def specimen_file(self) -> str:
        f = self.specimen.file
        if not f:
            return ""
        return f if os.path.isabs(f) else os.path.normpath(os.path.join(self.base_dir, f))


def _describe(value) -> str:
    return repr(value) if isinstance(value, str) else str(value).lower() if isinstance(value, bool) else str(value)


def _check_value(key: Key, value, where: str) -> tuple[Any, str | None]:
    """Return (coerced value, error message or None)."""
    shown = f"{where} = {_describe(value)}"
    kind = key.kind
    if kind == "float-or-auto":
        if value == "auto":
            return "auto", None
        kind = "float"
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return value, f"{shown}: expected a number or 'auto'"
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return value, f"{shown}: expected a number"
        value = float(value)
        if not math.isfinite(value):
            return value, f"{shown}: expected a finite number"
    elif kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                return value, f"{shown}: expected an integer"
    elif kind == "str":
        if not isinstance(value, str):
            return value, f"{shown}: expected a string"
        if key.choices and value not in key.choices:
            return value, f"{shown}: expected one of {', '.join(repr(c) for c in key.choices)}"
    elif kind == "bool":
        if not isinstance(value, bool):
            return value, f"{shown}: expected true or false"
    elif kind == "points":
        if (not isinstance(value, (list, tuple))
                or any(not isinstance(p, (list, tuple)) or len(p) != 2
                       or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) for v in p)
                       for p in value)):
            return value, f"{shown}: expected a list of points [[x, y], ...]"
        return tuple(tuple(float(v) for v in p) for p in value), None
    elif kind == "vec4":
        if (not isinstance(value, (list, tuple)) or len(value) != 4
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)):
            return value, f"{shown}: expected a list of four numbers"
        return tuple(float(v) for v in value), None
    elif kind == "vec2":
        if (not isinstance(value, (list, tuple)) or len(value) != 2
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)):
            return value, f"{shown}: expected a list of two numbers [x, y]"
        return tuple(float(v) for v in value), None
    if kind in ("float", "int"):
        if key.lo is not None and (value < key.lo or (key.lo_open and value == key.lo)):
            rel = ">" if key.lo_open else ">="
            return value, f"{shown}: must be {rel} {key.lo:g}"
        if key.hi is not None and (value > key.hi or (key.hi_open and value == key.hi)):
            rel = "<" if key.hi_open else "<="
            return value, f"{shown}: must be {rel} {key.hi:g}"
    return value, None


def parse_override(text: str) -> tuple[str, str, Any]:
    """Parse a ``section.key=value`` override; the value is read as TOML, else as a string."""
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise InputError(f"--set {text}: expected section.key=value")
    lhs, rhs = text.split("=", 1)
    section, key = lhs.strip().split(".", 1)
    try:
        value = tomllib.loads(f"v = {rhs.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = rhs.strip()
    return section.strip(), key.strip(), value


def _did_you_mean(name: str, section: str | None) -> str:
    """'; did you mean ...?' for a misspelt key or section, or a key put in the wrong section."""
    if section is None:
        close = difflib.get_close_matches(name, list(SCHEMA), n=1)
        home = [s for s, keys in SCHEMA.items() if any(k.name == name for k in keys)]
        return f"; did you mean [{close[0]}]?" if close else (f"; did you mean [{home[0]}] {name}?" if home else "")
    home = [s for s, keys in SCHEMA.items() if s != section and any(k.name == name for k in keys)]
    if home:
        return f"; did you mean [{home[0]}] {name}?"
    close = difflib.get_close_matches(name, [k.name for k in SCHEMA[section]], n=1)
    return f"; did you mean {close[0]!r}?" if close else ""


def build_job(data: dict, source: str = "<dict>", base_dir: str = ".", overrides=(), check_files: bool = False) -> Job:
    """Validate a job dictionary (plus ``section.key=value`` overrides) into a `Job`.

    Raises `InputError` listing every problem: unknown sections and keys (with a
    suggestion), wrong types, values out of range, and the cross-key rules of
    `pdem.checks.cross_key_errors`. A key set by an override is reported as
    ``<source> (--set): [section] key ...``. ``check_files``: also check that a mesh file
    exists (`load_job` does; a dictionary may describe a job to be run elsewhere)."""
    errors: list[str] = []
    data = {s: dict(v) if isinstance(v, dict) else v for s, v in data.items()}
    from_set = set()
    for text in overrides:
        try:
            section, key, value = parse_override(text)
        except InputError as exc:
            errors += exc.messages
            continue
        data.setdefault(section, {})
        if isinstance(data[section], dict):
            data[section][key] = value
            from_set.add((section, key))

    def where(section, key=None):
        by_set = (section, key) in from_set if key is not None else any(s == section for s, _ in from_set)
        return f"{source}{' (--set)' if by_set else ''}: [{section}]" + (f" {key}" if key is not None else "")

    groups = ()
    if "groups" in data:
        raw = data.pop("groups")
        if any(s == "groups" for s, _ in from_set):
            errors.append(f"{source} (--set): groups: [[groups]] tables are set in the job file, not with --set")
        else:
            groups = _groups(raw, source, errors)
    for section in data:
        if section not in SCHEMA:
            if isinstance(data[section], dict):
                errors.append(f"{where(section)}: unknown section{_did_you_mean(section, None)} "
                              f"(expected one of {', '.join(SCHEMA)})")
            else:
                errors.append(f"{source}: {section} = {_describe(data[section])}: a key outside any section"
                              f"{_did_you_mean(section, None)} (sections: {', '.join(SCHEMA)})")
        elif not isinstance(data[section], dict):
            errors.append(f"{source}: {section} = {_describe(data[section])}: expected a [{section}] table")
    sections = {}
    bad = set()
    for name, keys in SCHEMA.items():
        given = data.get(name, {})
        if not isinstance(given, dict):
            given = {}
        known = {k.name for k in keys}
        for k in given:
            if k not in known:
                errors.append(f"{where(name, k)}: unknown key{_did_you_mean(k, name)} "
                              f"(known keys: {', '.join(sorted(known))})")
        values = {}
        for key in keys:
            if key.name in given:
                v, err = _check_value(key, given[key.name], where(name, key.name))
                if err:
                    errors.append(err)
                    bad.add((name, key.name))
                    v = key.default
            else:
                v = key.default
            if isinstance(v, list):
                v = tuple(v)
            values[key.name] = v
        sections[name] = values
    given_keys = frozenset((s, k) for s, v in data.items() if isinstance(v, dict) for k in v)
    errors += cross_key_errors(sections, where, given_keys, base_dir if check_files else None, bad)
    if errors:
        raise InputError(errors)
    built = {name: SECTION_CLASSES[name](**vals) for name, vals in sections.items()}
    return Job(**built, source=source, base_dir=base_dir, groups=groups)


def load_job(path: str, overrides=()) -> Job:
    """Read and validate a TOML job file. Raises `InputError` listing every problem."""
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(f"{path}: no such job file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, expected a TOML job file") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(_toml_error(path, str(exc))) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not valid TOML: not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror}") from None
    return build_job(data, source=path, base_dir=os.path.dirname(os.path.abspath(path)), overrides=overrides,
                     check_files=True)


def _toml_error(path: str, text: str) -> str:
    """'path: line L, column C: not valid TOML: what' from tomllib's '<what> (at line L, column C)'."""
    m = re.fullmatch(r"(.*) \(at line (\d+), column (\d+)\)", text, re.S)
    if m is None:
        return f"{path}: not valid TOML: {text}"
    return f"{path}: line {m.group(2)}, column {m.group(3)}: not valid TOML: {m.group(1)}"


def default_job(overrides=()) -> Job:
    return build_job({}, overrides=overrides)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return str(v)


def dump_toml(d: dict) -> str:
    """Write a dict of flat sections as TOML (enough for job files)."""
    lines = []
    for section, values in d.items():
        if isinstance(values, list):  # an array of tables
            for table in values:
                lines.append(f"[[{section}]]")
                lines += [f"{k} = {_toml_value(v)}" for k, v in table.items()]
                lines.append("")
            continue
        lines.append(f"[{section}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in values.items()]
        lines.append("")
    return "\n".join(lines)


def schema_markdown() -> str:
    """The reference table of every job key, for docs/jobs.md."""
    out = []
    for name, keys in SCHEMA.items():
        out.append(f"### [{name}]\n\n| key | default | unit | meaning |\n|---|---|---|---|")
        for k in keys:
            default = _toml_value(k.default)
            doc = k.doc
            if k.choices:
                doc += " (" + " / ".join(f"`{c}`" for c in k.choices) + ")"
            rng = []
            if k.lo is not None:
                rng.append(("> " if k.lo_open else ">= ") + f"{k.lo:g}")
            if k.hi is not None:
                rng.append(("< " if k.hi_open else "<= ") + f"{k.hi:g}")
            if rng:
                doc += "; " + ", ".join(rng)
            out.append(f"| `{k.name}` | `{default}` | {k.unit} | {doc} |")
        out.append("")
    out.append("### [[groups]] (any number of tables; `name`, one selection and one condition each)\n\n"
               "| key | default | unit | meaning |\n|---|---|---|---|")
    for k in GROUP_KEYS:
        default = "(none)" if k.default in ([], "") else f"`{_toml_value(k.default)}`"
        rng = f"; >= {k.lo:g}" if k.lo is not None else ""
        out.append(f"| `{k.name}` | {default} | {k.unit} | {k.doc}{rng} |")
    out.append("")
    return "\n".join(out)


if __name__ == "__main__":  # pragma: no cover
    import sys
    if "--markdown" in sys.argv:
        print(schema_markdown())
