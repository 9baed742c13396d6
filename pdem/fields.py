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


# a trailing dimension that is the job's per-spring width (`spring_slots`), not a constant
SPRINGS = "springs"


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
    Field("platen_ut", F8, (2,), "m", "tangential spring displacement (along x) of that contact (friction_model = "
          "'spring')"),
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
    Field("contact_ut", F8, (), "m", "tangential spring displacement of the crack contact (friction_model = 'spring')"),
    Field("fracture_energy", F8, (), "J", "energy dissipated by its springs: the elastic energy released by failed "
          "springs (brittle), the plastic and softening work (yield, softening)"),
    Field("tensile_strength", F8, (), "Pa", "sigma_t of its springs (the material's, or drawn with strength_spread)"),
    Field("cohesion", F8, (), "Pa", "C_s of its springs (the material's, or drawn with strength_spread)"),
    Field("yielded", I32, (), "", "bit mask of the springs that have yielded (yield) or fully softened (softening)"),
    # per-spring state of the yield and softening laws: (k, N) with N = springs_per_interface
    # under those laws, (k, 0) under brittle (no memory, never read)
    Field("plastic_normal", F8, (SPRINGS,), "m", "per spring: plastic normal offset (yield), largest inelastic "
          "opening w (softening)"),
    Field("plastic_shear", F8, (SPRINGS,), "m", "per spring: plastic shear offset"),
    Field("plastic_slip", F8, (SPRINGS,), "m", "per spring: accumulated plastic slip |ds_p| (softening)"),
)

EVENT_FIELDS = (
    Field("step", I64, (), "", "step of the failure"),
    Field("time", F8, (), "s", "time of the failure"),
    Field("interface", I64, (), "", "interface id"),
    Field("spring", I64, (), "", "spring index 0..N-1, or -1 for the crack of the whole interface"),
    Field("x", F8, (), "m", "world x of the spring (or of the interface centre)"),
    Field("y", F8, (), "m", "world y"),
    Field("mode", I8, (), "", "0 tension, 1 shear"),
    Field("kind", I8, (), "", "0 spring failure, 1 interface cracked"),
)

BLOCK_ARRAYS = tuple(f.name for f in BLOCK_FIELDS)
IFACE_ARRAYS = tuple(f.name for f in INTERFACE_FIELDS)
EVENT_KEYS = tuple(f.name for f in EVENT_FIELDS)
EVENT_TYPES = {f.name: f.dtype for f in EVENT_FIELDS}
BLOCK_DTYPES = {f.name: f.dtype for f in BLOCK_FIELDS}
IFACE_DTYPES = {f.name: f.dtype for f in INTERFACE_FIELDS}
BLOCK_SHAPES = {f.name: f.shape for f in BLOCK_FIELDS}
IFACE_SHAPES = {f.name: f.shape for f in INTERFACE_FIELDS}
# what results.h5 holds of them: once (/blocks, /interfaces) and in every frame (/frames/<k>)
BLOCK_STATIC = tuple(f for f in BLOCK_FIELDS if f.static)
IFACE_STATIC = tuple(f for f in INTERFACE_FIELDS if f.static)
BLOCK_FRAME = tuple(f for f in BLOCK_FIELDS if f.frame)
IFACE_FRAME = tuple(f for f in INTERFACE_FIELDS if f.frame)


def spring_slots(interface_law: str, springs_per_interface: int) -> int:
    """Width of the per-spring fields: N under the yield and softening laws, 0 under brittle."""
    return 0 if interface_law == "brittle" else springs_per_interface


def trailing(field: Field, springs: int = 0) -> tuple:
    """The trailing shape of ``field`` with its per-spring dimension set to ``springs``."""
    return tuple(springs if d == SPRINGS else d for d in field.shape)


def empty(fields, n: int = 0, springs: int = 0) -> dict:
    """Zero-filled arrays of ``n`` rows for each field (per-spring fields ``springs`` wide)."""
    return {f.name: np.zeros((n,) + trailing(f, springs), dtype=f.dtype) for f in fields}


def concat_rows(parts: list) -> np.ndarray:
    """Row-wise concatenation of ``parts`` that skips empty ones (a rank with no interfaces
    may hold (0, 0) per-spring arrays beside another's (k, N)); the first part if all are empty."""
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
