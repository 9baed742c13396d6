"""One table of the state's fields, and the codes stored in them.

Each persistent per-block and per-interface array is a `Field`: its name (the same in the
state, the kernels' arguments, checkpoint.h5 and, where it is written, results.h5), dtype,
trailing shape, unit and meaning, and where results.h5 holds it (``static``: once, under
/blocks or /interfaces; ``frame``: in every frame). The arrays that migrate with a block,
the checkpoint's datasets, the writer's dataset names and docs/output.md's field tables
come from here, and so do the codes stored in some of them (interface modes, platens,
block conditions, event kinds). Derived and scratch arrays (Verlet references, force
slots, tallies) are not fields: they are rebuilt locally.

This module imports nothing of pdem, so every layer may use it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# interface states (field `interface_mode`)
INTACT, DAMAGED, CRACKED_TENSION, CRACKED_SHEAR = 0, 1, 2, 3
CRACKED = CRACKED_TENSION  # interface_mode >= CRACKED: the interface is a crack
MODE_NAMES = {INTACT: "intact", DAMAGED: "partly failed", CRACKED_TENSION: "cracked in tension",
              CRACKED_SHEAR: "cracked in shear"}
# platen indices (an interface's block_b is -1 - platen for a platen bond)
BOTTOM, TOP = 0, 1
# block conditions (field `prescribed`, bits): x velocity held, y velocity held (both also
# hold the rotation), an external force
FREE, PRESCRIBED_X, PRESCRIBED_Y, PRESCRIBED_VELOCITY, EXTERNAL_FORCE = 0, 1, 2, 3, 4
# crack events: `kind` and `mode` columns
EVENT_SPRING, EVENT_CRACK = 0, 1
EVENT_TENSION, EVENT_SHEAR = 0, 1
# the lateral gauge (field `gauge`): a block of the left face, of the right face, in the band
# around mid-height (docs/model.md, "Platens")
GAUGE_LEFT, GAUGE_RIGHT = -1, 1


# What a job uses beyond the defaults (brittle springs, no strength spread, velocity
# friction), `job_features`: the fields that only such a job needs have a trailing dimension
# `FeatureDim(feature, size)`, of ``size`` when the job uses the feature and 0 when it does not,
# so that they take no memory and no time unless used, while every field keeps one row per
# block or interface (records, migration and checkpoints stay aligned)
PLASTIC = "plastic"  # material.interface_law = 'yield' or 'softening'
SPREAD = "spread"  # material.strength_spread > 0
STICK = "stick"  # contact.friction_model = 'spring'
SPRINGS = "springs"  # as a FeatureDim's size: springs_per_interface


@dataclass(frozen=True)
class FeatureDim:
    """A trailing dimension of ``size`` (an int, or SPRINGS: the job's springs per interface)
    where the job uses ``feature`` (PLASTIC, SPREAD, STICK), of 0 where it does not."""
    feature: str
    size: object = 1


@dataclass(frozen=True)
class Field:
    name: str
    dtype: type
    shape: tuple  # trailing dimensions: () for (n,), (2,) for (n, 2)
    unit: str
    meaning: str
    static: bool = False  # written once to results.h5 under /blocks or /interfaces
    frame: bool = False  # written to every frame
    dataset: str = ""  # its name in results.h5 where it differs from `name`

    @property
    def h5_name(self) -> str:
        return self.dataset or self.name


F8, I8, I32, I64 = np.float64, np.int8, np.int32, np.int64

BLOCK_FIELDS = (
    Field("block_id", I64, (), "", "global id, 0 .. n-1, fixed for the whole run", static=True, frame=True),
    Field("position", F8, (2,), "m", "centroid", frame=True),
    Field("angle", F8, (), "rad", "rotation from the initial orientation", frame=True),
    Field("rot", F8, (2,), "", "(cos, sin) of angle, as the integrator computed it"),
    Field("velocity", F8, (2,), "m/s", "centroid velocity at the last half step", frame=True),
    Field("angular_velocity", F8, (), "rad/s", "at the last half step", frame=True),
    Field("mass", F8, (), "kg", "of the whole cell (aggregate and paste)", static=True),
    Field("inertia", F8, (), "kg m^2", "polar moment about the centroid", static=True),
    Field("radius", F8, (), "m", "bounding circle about the centroid"),
    Field("area", F8, (), "m^2", "cell area", static=True),
    Field("fixed", I8, (), "", "1: held in place (also the blocks of a fixed = true group)", static=True),
    Field("damping_energy", F8, (), "J", "energy lost to damping so far"),
    Field("gravity_work", F8, (), "J", "work of gravity so far"),
    Field("contact_work", F8, (), "J", "work of the contact forces on the block so far"),
    Field("platen_work", F8, (), "J", "work of the platens on the block so far (its contacts, or its bond)"),
    Field("platen_amax", F8, (2,), "m^2", "A_max of the contact with the bottom, top platen"),
    Field("platen_fnmax", F8, (2,), "N", "Fn_max of that contact"),
    Field("platen_ut", F8, (FeatureDim(STICK, 2),), "m", "tangential spring displacement (along x) of that contact "
          "(friction_model = 'spring'; (n, 0) otherwise)"),
    Field("group", I32, (), "", "index of the block's [[groups]] table, -1 for none"),
    Field("prescribed", I8, (), "", "bits: 1 x velocity, 2 y velocity prescribed, 4 external force"),
    Field("initial_position", F8, (2,), "m", "centroid at t = 0", static=True),
    Field("group_work", F8, (), "J", "work of the block's group condition so far"),
    Field("gauge", I8, (), "", "lateral gauge: -1 a block of the left face x = xmin, +1 of the right face x = xmax, "
          "with its initial centroid in the band loading.lateral_band around mid-height; 0 the others", static=True),
)

INTERFACE_FIELDS = (
    Field("interface_id", I64, (), "", "global id, fixed for the whole run", static=True),
    Field("block_a", I64, (), "", "block id of side A (the lower id)", static=True),
    Field("block_b", I64, (), "", "block id of side B, or -1 - platen (-1 bottom, -2 top)", static=True),
    Field("rho_a", F8, (2,), "m", "centre of the spring rectangle from A's centroid, A's frame at angle 0",
          static=True),
    Field("rho_b", F8, (2,), "m", "the same from B's centroid (or the platen's reference point)"),
    Field("tangent", F8, (2,), "", "shear direction in A's frame at angle 0; the normal is (-t_y, t_x)",
          static=True),
    Field("length", F8, (), "m", "L, the paste gap", static=True),
    Field("width", F8, (), "m", "W, the interface width", static=True),
    Field("kn", F8, (), "N/m", "normal stiffness per spring", static=True),
    Field("ks", F8, (), "N/m", "shear stiffness per spring", static=True),
    Field("breakable", I8, (), "", "0 for a platen bond, which never fails"),
    Field("failed", I32, (), "", "bit mask of the failed springs", frame=True, dataset="interface_failed"),
    Field("interface_mode", I8, (), "", "0 intact, 1 partly failed, 2 cracked in tension, 3 cracked in shear",
          frame=True),
    Field("fres", F8, (), "N", "F_res: compressive force carried over to the contact at cracking"),
    Field("fres_pending", I8, (), "", "1 until the first contact evaluation after cracking"),
    Field("contact_amax", F8, (), "m^2", "A_max of the crack contact"),
    Field("contact_fnmax", F8, (), "N", "Fn_max of the crack contact"),
    Field("contact_ut", F8, (FeatureDim(STICK),), "m", "tangential spring displacement of the crack contact "
          "(friction_model = 'spring'; (k, 0) otherwise)"),
    Field("fracture_energy", F8, (), "J", "energy dissipated by its springs: the elastic energy released by failed "
          "springs (brittle), the plastic and softening work (yield, softening)"),
    Field("strength_factor", F8, (FeatureDim(SPREAD),), "", "factor of the material's tensile strength and cohesion "
          "drawn for the interface (strength_spread > 0; (k, 0) otherwise: the material values)"),
    Field("yielded", I32, (FeatureDim(PLASTIC),), "", "bit mask of the springs that have yielded (yield) or fully "
          "softened (softening); (k, 0) under brittle"),
    Field("inelastic", I8, (FeatureDim(PLASTIC),), "", "1 once a spring of the interface has left the elastic "
          "state (a plastic offset, damage or slip): its per-spring state is read from then on (yield, softening; "
          "(k, 0) under brittle)"),
    # per-spring state of the yield and softening laws: (k, N) with N = springs_per_interface
    # under those laws, (k, 0) under brittle (no memory, never read)
    Field("plastic_normal", F8, (FeatureDim(PLASTIC, SPRINGS),), "m", "per spring: plastic normal offset (yield), "
          "largest inelastic opening w (softening)"),
    Field("plastic_shear", F8, (FeatureDim(PLASTIC, SPRINGS),), "m", "per spring: plastic shear offset"),
    Field("plastic_slip", F8, (FeatureDim(PLASTIC, SPRINGS),), "m", "per spring: accumulated plastic slip |ds_p| "
          "(softening)"),
)

EVENT_FIELDS = (
    Field("step", I64, (), "", "step of the event"),
    Field("time", F8, (), "s", "time of the event"),
    Field("interface", I64, (), "", "interface id"),
    Field("spring", I64, (), "", "spring index 0..N-1, or -1 for the crack of the whole interface"),
    Field("x", F8, (), "m", "world x of the spring (or of the interface centre)"),
    Field("y", F8, (), "m", "world y"),
    Field("mode", I8, (), "", "0 tension, 1 shear"),
    Field("kind", I8, (), "", "0 spring event (under brittle its failure, under yield its "
          "yield, under softening its full softening), 1 interface cracked"),
)

BLOCK_ARRAYS = tuple(f.name for f in BLOCK_FIELDS)
IFACE_ARRAYS = tuple(f.name for f in INTERFACE_FIELDS)
EVENT_KEYS = tuple(f.name for f in EVENT_FIELDS)
EVENT_TYPES = {f.name: f.dtype for f in EVENT_FIELDS}
# one event as a row: the fields above, little-endian and packed (50 bytes), the same bytes
# in memory, in messages and in checkpoint-events.bin
EVENT_RECORD = np.dtype([(f.name, np.dtype(f.dtype).newbyteorder("<")) for f in EVENT_FIELDS])
# the canonical order of the events (results.h5, checkpoint-events.bin), major key first
EVENT_ORDER = ("step", "interface", "kind", "spring")
# the fields that are zero in every fresh specimen (what a run accumulates: motion, work,
# failures, crack contacts, plastic state). A distributed set-up moves no rows of them: they
# are made where the rows land, as `pdem.memory.zeros` (pages the system gives only as a run
# writes them), so that the set-up holds no copy of them and sends none.
STARTS_ZERO = frozenset({"angle", "velocity", "angular_velocity", "damping_energy", "gravity_work", "contact_work",
                         "platen_work", "platen_amax", "platen_fnmax", "platen_ut", "group_work",
                         "failed", "interface_mode", "fres", "fres_pending", "contact_amax", "contact_fnmax",
                         "contact_ut", "fracture_energy", "yielded", "inelastic", "plastic_normal", "plastic_shear",
                         "plastic_slip"})
BLOCK_DTYPES = {f.name: f.dtype for f in BLOCK_FIELDS}
IFACE_DTYPES = {f.name: f.dtype for f in INTERFACE_FIELDS}
BLOCK_SHAPES = {f.name: f.shape for f in BLOCK_FIELDS}
IFACE_SHAPES = {f.name: f.shape for f in INTERFACE_FIELDS}
FIELDS = {f.name: f for f in BLOCK_FIELDS + INTERFACE_FIELDS}
# what results.h5 holds of them: once (/blocks, /interfaces) and in every frame (/frames/<k>)
BLOCK_STATIC = tuple(f for f in BLOCK_FIELDS if f.static)
IFACE_STATIC = tuple(f for f in INTERFACE_FIELDS if f.static)
BLOCK_FRAME = tuple(f for f in BLOCK_FIELDS if f.frame)
IFACE_FRAME = tuple(f for f in INTERFACE_FIELDS if f.frame)


def job_features(interface_law: str = "brittle", strength_spread: float = 0.0,
                 friction_model: str = "velocity", springs_per_interface: int = 0) -> dict:
    """The sizes of the `FeatureDim` dimensions of a job: {feature: used, SPRINGS: N}."""
    return {PLASTIC: interface_law != "brittle", SPREAD: strength_spread > 0.0, STICK: friction_model == "spring",
            SPRINGS: springs_per_interface}


def features_of(job) -> dict:
    """`job_features` of a job (its [material] and [contact])."""
    mat, con = job.material, job.contact
    return job_features(mat.interface_law, mat.strength_spread, con.friction_model, mat.springs_per_interface)


def trailing(field: Field, features: dict = None) -> tuple:
    """The trailing shape of ``field`` in a job of ``features`` (`job_features`; None: the
    defaults, every `FeatureDim` 0)."""
    return tuple(_size(d, features) for d in field.shape)


def _size(d, features) -> int:
    if not isinstance(d, FeatureDim):
        return d
    if not features or not features.get(d.feature):
        return 0
    return features[SPRINGS] if d.size == SPRINGS else d.size


def empty(fields, n: int = 0, features: dict = None) -> dict:
    """Zero-filled arrays of ``n`` rows for each field, shaped for a job of ``features``."""
    return {f.name: np.zeros((n,) + trailing(f, features), dtype=f.dtype) for f in fields}


def zeros(name: str, n: int, features: dict = None) -> np.ndarray:
    """A zero-filled array of ``n`` rows of the block or interface field ``name``."""
    return empty((FIELDS[name],), n, features)[name]


def concat_rows(parts: list) -> np.ndarray:
    """Row-wise concatenation of ``parts`` that skips empty ones (a rank with no blocks or
    interfaces may hold (0, 0) arrays of a `FeatureDim` beside another's (k, N)); the
    first part if all are empty."""
    full = [p for p in parts if len(p)]
    return np.concatenate(full) if full else parts[0]


# docs/output.md's tables of the results.h5 datasets: the rows between
# ``<!-- fields:<section> -->`` and ``<!-- /fields -->`` are `markdown_table(section)`
# (tests/unit/state/test_fields.py checks them)
DOC_SECTIONS = {
    "blocks": ("/blocks/", (("n", BLOCK_STATIC),)),
    "interfaces": ("/interfaces/", (("k", IFACE_STATIC),)),
    "frames": ("/frames/<k>/", (("n", BLOCK_FRAME), ("k", IFACE_FRAME))),
    "events": ("/events/", (("e", EVENT_FIELDS),)),
}


def markdown_table(section: str) -> str:
    """The rows of docs/output.md's table of the results.h5 datasets of ``section``
    (blocks, interfaces, frames, events): path, shape and type, meaning [unit]."""
    prefix, parts = DOC_SECTIONS[section]
    rows = []
    for n, fields in parts:
        for f in fields:
            shape = f"({n}" + "".join(f", {d}" for d in f.shape) + ("" if f.shape else ",") + ")"
            unit = f" [{f.unit}]" if f.unit else ""
            rows.append(f"| `{prefix}{f.h5_name}` | {shape} {np.dtype(f.dtype).name} | {f.meaning}{unit} |")
    return "\n".join(rows)
