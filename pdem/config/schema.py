"""The job schema: every key's type, default, unit, allowed range and one-line description.

`SCHEMA` (the sections) and `GROUP_KEYS` (a [[groups]] table) are the single source of
truth: `pdem.config.load` validates against them, `schema_markdown` writes the reference of
docs/jobs.md from them, and `Job` (one frozen dataclass per section) is what the rest of
pdem reads. `dump_toml` writes a job back as TOML (the effective configuration stored in
every output).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from typing import Any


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
        Key("generator", "str", "auto", "-", "how a generated specimen is built: 'whole' on every rank (Qhull over all seeds), or 'tiled', each rank only its share, from fixed tiles with their own random streams (O(N/P) memory and time; another specimen than 'whole' for the same seed; rectangle, voronoi, no cmod_points; docs/parallel.md); 'auto': 'tiled' for a Voronoi rectangle of more than 1,000,000 blocks without cmod_points, else 'whole'", choices=("auto", "whole", "tiled")),
        Key("file", "str", "", "-", "meshio-readable polygon assembly (polygon/triangle/quad cells, optional integer cell data `fixed`), or a mesh converted by `pdem convert` (.h5, set up by every rank from its slab; docs/meshes.md); path relative to the job file; replaces the generator"),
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
        Key("interface_law", "str", "brittle", "-", "what a spring does at the Mohr-Coulomb surface: brittle: it fails at once (the interface cracks when its last spring fails); yield: it carries the force the surface allows (elastic-perfectly plastic), and the interface cracks when all N springs have yielded (the paper's literal reading); softening: tension and cohesion soften linearly with opening and slip to zero over the fracture energies, and the interface cracks when all N springs are fully softened (docs/model.md, 'Interface laws')", choices=("brittle", "yield", "softening")),
        Key("fracture_energy", "float", 0.0, "J/m^2", "G_I, mode-I fracture energy of a spring (softening; required > 0 there): tension softens linearly to zero at the opening w_c = 2 G_I / sigma_t", lo=0.0),
        Key("shear_fracture_energy", "float", 0.0, "J/m^2", "G_II, mode-II fracture energy (softening; required > 0 there): cohesion decays linearly to zero at the plastic slip s_c = 2 G_II / C_s", lo=0.0),
        Key("strength_spread", "float", 0.0, "-", "coefficient of variation of each interface's tensile strength and cohesion (Weibull, mean = the material value, one draw per interface from specimen.seed and its id); 0: every interface has the material values", lo=0.0, hi=1.0),
    ),
    "contact": (
        Key("a1", "float", 20.7e9, "Pa", "linear coefficient of the loading law F = t (a1 A / l0 + a2 A^2 / l0^3) (Eq. 11)", lo=0.0),
        Key("a2", "float", 20.7e12, "Pa", "quadratic coefficient of the loading law (Eq. 11)", lo=0.0),
        Key("reference_length", "float", 0.0254, "m", "l0 of the loading law; 0.0254 m (one inch) reproduces the paper's numbers in its own unit system", lo=0.0, lo_open=True),
        Key("unloading_factor", "float", 2.5, "-", "K of the unloading law (Eq. 12)", lo=1.0),
        Key("friction", "float", 0.3, "-", "dynamic friction coefficient mu_k between blocks (Eqs. 9, 13)", lo=0.0),
        Key("friction_model", "str", "velocity", "-", "tangential force of block-block and block-platen contacts: `velocity` = Eq. 9, mu_k Fn times the cosine between the relative velocity and the chord (zero at rest), or `spring` = an incremental tangential spring capped at mu Fn (Cundall-Strack; sticks below the cap)", choices=("velocity", "spring")),
        Key("tangential_stiffness_ratio", "float", 0.4, "-", "friction_model = 'spring': tangential stiffness k_t as a fraction of the contact's current normal stiffness dFn/d(delta) = t (a1 / l0 + 2 a2 A / l0^3) |P1P2|; 0.4 = G/E of the paste at nu = 0.25, the bonds' ks/kn", lo=0.0, lo_open=True, hi=1.0),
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
        Key("stop_fraction", "float", 0.2, "-", "after the peak, stop when the stress (platens), or the load P of a group-loaded test (load_group), falls below this fraction of its peak (0 disables); for a group-loaded test this is also where the load-deflection area of the work of fracture ends (separation)", lo=0.0, hi=1.0, hi_open=True),
        Key("stop_samples", "int", 1, "-", "the stop of stop_fraction needs this many consecutive history samples below the fraction, so that a momentary dip of a dynamic load does not end the run (separation is then the last of them)", lo=1),
        Key("load_group", "str", "", "-", "test = 'none': the [[groups]] table (a velocity group) that loads the specimen; its reaction along its velocity is the load P (history `load`) and its mean displacement along it the deflection (`deflection`); '' = the only velocity group, if there is exactly one (else the test is not group-loaded)"),
        Key("control", "str", "constant", "-", "platen speed: constant (strain_rate or platen_velocity, after the ramp); adaptive: after the ramp, every control_every steps the speed is multiplied by sqrt(target_ratio / R), R = kinetic / elastic energy, bounded by speed_growth and speed_cut and kept in [min_speed, max_speed]; lateral (compression only): after the ramp, every control_every steps a PI controller sets the speed so that the lateral expansion at mid-height (history lateral_expansion) grows at lateral_rate; the speed may turn negative (the platens move back, down to -max_speed) and is at most the constant protocol's (docs/model.md, 'Speed control')", choices=("constant", "adaptive", "lateral")),
        Key("target_ratio", "float", 1e-3, "-", "adaptive control: the kinetic-to-elastic energy ratio R the controller holds", lo=0.0, lo_open=True, hi=1.0),
        Key("control_every", "int", 50, "steps", "adaptive and lateral control: steps between speed updates", lo=1),
        Key("speed_growth", "float", 1.1, "-", "adaptive control: largest speed factor per update", lo=1.0, lo_open=True),
        Key("speed_cut", "float", 0.5, "-", "adaptive control: smallest speed factor per update", lo=0.0, hi=1.0, lo_open=True, hi_open=True),
        Key("min_speed", "float", 0.0, "m/s", "adaptive control: lowest relative platen speed (0: the constant protocol's speed, strain_rate*height or platen_velocity)", lo=0.0),
        Key("max_speed", "float", 0.0, "m/s", "adaptive control: highest relative platen speed; lateral control: the fastest unloading (speed -max_speed; the loading speed is at most the lower of max_speed and the constant protocol's) (0: 20 times the constant protocol's speed)", lo=0.0),
        Key("lateral_band", "float", 0.2, "-", "height of the lateral gauge's band around mid-height, as a fraction of the specimen's height: the blocks of the left and right faces whose initial centroid lies in it make the gauge (history lateral_expansion)", lo=0.0, hi=1.0, lo_open=True),
        Key("lateral_rate", "float-or-auto", "auto", "m/s", "lateral control: the rate r at which the lateral expansion at mid-height grows; 'auto' = poisson_ratio * strain_rate * width (with platen_velocity: poisson_ratio * platen_velocity * width / height), that of an elastic continuum at the constant protocol's strain rate", lo=0.0, lo_open=True),
        Key("lateral_ratio", "float", 0.1, "-", "lateral control: the ratio nu_g of lateral to axial nominal strain in the elastic range that the controller assumes (its plant gain d(gauge)/d(platen displacement) = nu_g width / height scales the gains); 0.10-0.11 measured on the paper's prism", lo=0.0, lo_open=True),
        Key("lateral_gain", "float", 0.0, "-", "lateral control: proportional gain k_p on the error of the gauge's rate (0: integral control alone, see docs/model.md)", lo=0.0),
        Key("lateral_integral_time", "float-or-auto", "auto", "s", "lateral control: integral time T_i, the time constant of the elastic closed loop; 'auto' = 3 height / sqrt(young_modulus / density), three passes of a wave through the height", lo=0.0, lo_open=True),
    ),
    "solver": (
        Key("damping", "float-or-auto", "auto", "1/s", "mass-proportional damping alpha (C = alpha M, D = alpha I); 'auto' = 2 damping_ratio omega_1 with omega_1 = pi c / (2 height); 'local' = no viscous damping but non-viscous local damping (local_damping), which does not depend on the specimen's size", choices=("local",), lo=0.0),
        Key("local_damping", "float", 0.7, "-", "damping = 'local': each force and moment component of a free block is reduced by local_damping |F| sign(v) (PFC's default 0.7)", lo=0.0, hi=1.0, hi_open=True),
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
        Key("cmod_points", "points", [], "m", "crack-mouth opening gauge: two points [[x1, y1], [x2, y2]] of the specimen in its initial configuration (e.g. either side of the notch mouth), each attached to the block that holds it; history `cmod` = the change of the distance between them (positive: opening)"),
        Key("frame_strain", "float", 0.0005, "-", "write a frame every time the nominal strain grows by this much (0 disables)", lo=0.0),
        Key("frame_every", "int", 0, "steps", "also write a frame every this many steps (0 disables)", lo=0),
        Key("frames", "bool", True, "-", "write /frames (first and last frame always, when true)"),
        Key("events", "bool", True, "-", "write the /events crack catalogue"),
        Key("checkpoint_every", "int", 0, "steps", "write checkpoint.h5 every this many steps (0: only at the end and on SIGTERM/SIGUSR1)", lo=0),
        Key("checkpoint_minutes", "float", 30.0, "min", "also write checkpoint.h5 every this many minutes of wall time, so that a run killed outright (SIGKILL, a crash, a node lost) resumes from at most that far back; a shorter run writes none before its end (0 disables)", lo=0.0),
        Key("writer", "str", "auto", "-", "results.h5 and checkpoint.h5 writer: 'mpio' (collective, h5py built with MPI), 'serial' (rank 0 writes what the others send), or 'auto' (mpio when available on several ranks)", choices=("auto", "mpio", "serial")),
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

def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return str(v)


def dump_toml(d: dict) -> str:
    """Write a dict of flat sections as TOML (enough for job files)."""
    lines = []
    for section, values in d.items():
        if isinstance(values, list):  # an array of tables
            for table in values:
                lines.append(f"[[{section}]]")
                lines += [f"{k} = {toml_value(v)}" for k, v in table.items()]
                lines.append("")
            continue
        lines.append(f"[{section}]")
        lines += [f"{k} = {toml_value(v)}" for k, v in values.items()]
        lines.append("")
    return "\n".join(lines)


def schema_markdown() -> str:
    """The reference table of every job key, for docs/jobs.md."""
    out = []
    for name, keys in SCHEMA.items():
        out.append(f"### [{name}]\n\n| key | default | unit | meaning |\n|---|---|---|---|")
        for k in keys:
            default = toml_value(k.default)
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
        default = "(none)" if k.default in ([], "") else f"`{toml_value(k.default)}`"
        rng = f"; >= {k.lo:g}" if k.lo is not None else ""
        out.append(f"| `{k.name}` | {default} | {k.unit} | {k.doc}{rng} |")
    out.append("")
    return "\n".join(out)
