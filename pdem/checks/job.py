"""The rules between keys of a job, on the values that passed the schema.

`cross_key_errors` is called by `build_job` (no geometry needed); it reports every problem
at once, one line each, naming the file, the key, the value and what was expected
(docs/jobs.md, "Validation"). The checks that need the built specimen (the stable time
step, the strips at a rank count) are in `pdem.run.validate`.

The rules are those the model needs (see docs/model.md); keys that are merely unused in a
combination (say `platen_friction` with lubricated platens) are left alone.
"""

from __future__ import annotations

import difflib
import math
import os
from ..specimen.polygons import is_convex, signed_area

CONTACT_PLATENS = ("lubricated", "frictional")


def _g(x: float) -> str:
    return f"{x:g}"


def cross_key_errors(s: dict, where, given=frozenset(), base_dir: str = ".", bad=frozenset()) -> list[str]:
    """Messages for inconsistent key combinations.

    ``s``: {section: {key: value}} with defaults filled in; ``where(section, key)``: the
    message prefix naming the file and key; ``given``: the (section, key) pairs set in the
    file or by an override (rules about keys the user never set would only confuse);
    ``base_dir``: where a relative mesh path is resolved (None: the mesh file is not
    looked for); ``bad``: the (section, key) pairs that failed their own check (already
    reported, so the rules that read them are skipped).
    """
    errors = []

    def ok(*keys):
        return not any(tuple(k.split(".")) in bad for k in keys)

    spec, mat, con, load, sol, out = (s[k] for k in ("specimen", "material", "contact", "loading", "solver",
                                                     "output"))
    active = load["test"] != "none"

    # loading and platens
    if ok("loading.test", "loading.platens") and load["test"] == "tension" and load["platens"] in CONTACT_PLATENS:
        default = "" if ("loading", "platens") in given else " (the default)"
        errors.append(f"{where('loading', 'platens')} = {load['platens']!r}{default}: a tension test needs bonded "
                      "platens; expected 'glued' or 'fixed' (contact can only push)")
    if (ok("loading.test", "loading.platens", "contact.a1", "contact.a2")
            and load["test"] == "compression" and load["platens"] in CONTACT_PLATENS
            and con["a1"] == 0.0 and con["a2"] == 0.0):
        errors.append(f"{where('contact', 'a1')} = 0: with a2 = 0 too the contact law carries no force, and "
                      f"{load['platens']} platens load the specimen through contact; expected a1 > 0 or a2 > 0")

    # adaptive and lateral platen speed (docs/model.md, Platens)
    if ok("loading.control", "loading.test") and load["control"] == "adaptive" and not active:
        errors.append(f"{where('loading', 'control')} = 'adaptive': controls the platen speed, and test = 'none' "
                      "has no platens; expected 'constant' or a compression or tension test")
    if ok("loading.control", "loading.test") and load["control"] == "lateral" and load["test"] != "compression":
        errors.append(f"{where('loading', 'control')} = 'lateral': servo-controls the lateral expansion of a "
                      f"compression test, and test = {load['test']!r}; expected test = 'compression'")
    if (ok("loading.min_speed", "loading.max_speed") and load["min_speed"] > 0 and load["max_speed"] > 0
            and load["min_speed"] > load["max_speed"]):
        errors.append(f"{where('loading', 'min_speed')} = {_g(load['min_speed'])}: above max_speed = "
                      f"{_g(load['max_speed'])}; expected min_speed <= max_speed")

    # Mohr-Coulomb with a tension cut-off (Eq. 3, Fig. 5): the shear strength
    # cohesion - friction * sigma must stay positive up to the cut-off sigma_t
    if (ok("material.friction", "material.tensile_strength", "material.cohesion")
            and mat["friction"] > 0 and mat["friction"] * mat["tensile_strength"] >= mat["cohesion"]):
        bound = mat["cohesion"] / mat["friction"]
        errors.append(f"{where('material', 'tensile_strength')} = {_g(mat['tensile_strength'])}: expected below "
                      f"cohesion / friction = {bound:.4g} Pa (with friction = {_g(mat['friction'])} the "
                      f"Mohr-Coulomb shear strength falls to zero at that tension, so the cut-off could never act)")

    # softening needs both fracture energies (docs/model.md, Interface laws); the lower
    # bound of each, which needs the interface lengths, is checked on the built model
    # (pdem.run.validate.fracture_energy_errors)
    if ok("material.interface_law") and mat["interface_law"] == "softening":
        for key, what in (("fracture_energy", "G_I"), ("shear_fracture_energy", "G_II")):
            if ok(f"material.{key}") and mat[key] <= 0.0:
                errors.append(f"{where('material', key)} = {_g(mat[key])}: interface_law = 'softening' needs the "
                              f"fracture energy {what} [J/m^2]; expected > 0")

    # specimen
    if ok("specimen.file") and spec["file"] and base_dir is not None:
        errors += mesh_file_errors(spec["file"], base_dir, where("specimen", "file"))
    if (ok("specimen.file", "specimen.width", "specimen.height", "specimen.mean_block_size")
            and not spec["file"] and spec["mean_block_size"] > 0):
        area = spec["width"] * spec["height"]
        n = round(area / spec["mean_block_size"] ** 2)
        if n < 2:
            errors.append(f"{where('specimen', 'mean_block_size')} = {_g(spec['mean_block_size'])}: gives "
                          f"round(width * height / mean_block_size^2) = {n} blocks; expected at most "
                          f"{math.sqrt(area / 1.5):.4g} m (2 blocks or more)")

    # outlines (pdem/specimen/outlines.py)
    errors += outline_errors(spec, where, ok)
    errors += generator_errors(s, where, ok)

    # output events that could never happen (frames and checkpoints are decided at history samples)
    every = out["history_every"]
    for key, what in (("frame_every", "frames"), ("checkpoint_every", "checkpoints")):
        v = out[key]
        if not ok(f"output.{key}", "output.history_every", "solver.max_steps"):
            continue
        if v > 0 and v % every:
            errors.append(f"{where('output', key)} = {v}: {what} are decided at history samples; expected a "
                          f"multiple of output.history_every = {every} (or 0)")
        elif v >= sol["max_steps"]:
            errors.append(f"{where('output', key)} = {v}: the run stops at solver.max_steps = {sol['max_steps']}; "
                          f"expected below it (or 0)")
    if (ok("loading.test", "loading.max_strain", "output.frames", "output.frame_strain")
            and active and out["frames"] and ("output", "frame_strain") in given
            and out["frame_strain"] >= load["max_strain"]):
        errors.append(f"{where('output', 'frame_strain')} = {_g(out['frame_strain'])}: the run stops at "
                      f"loading.max_strain = {_g(load['max_strain'])}; expected below it (or 0)")
    return errors


def gauge_errors(s: dict, groups, where, bad=frozenset(), groups_ok: bool = True) -> list[str]:
    """The measures of a group-loaded test (docs/output.md, "Group-loaded tests"): a
    ``loading.load_group`` that names a velocity group with a velocity, with no platens,
    and ``output.cmod_points`` as two distinct points. ``groups``: the valid [[groups]]
    tables; ``groups_ok``: False when some table had errors (already reported, so a name
    that is not found is not reported again). Whether the points lie in the specimen is
    checked on the built blocks (`pdem.state.gauges.cmod_gauge`)."""
    errors = []
    load, out = s["loading"], s["output"]
    name = load["load_group"]
    if ("loading", "load_group") not in bad and name:
        at = f"{where('loading', 'load_group')} = {name!r}"
        names = [g.name for g in groups]
        if ("loading", "test") not in bad and load["test"] != "none":
            errors.append(f"{at}: names the load of a group-loaded test, and test = {load['test']!r} loads the "
                          "specimen through platens; expected test = 'none' (or no load_group)")
        elif name not in names:
            if groups_ok:
                close = difflib.get_close_matches(name, names, n=1)
                have = f"groups: {', '.join(names)}" if names else "the job has no [[groups]]"
                errors.append(f"{at}: no [[groups]] table of that name ({have})"
                              + (f"; did you mean {close[0]!r}?" if close else ""))
        else:
            i = names.index(name)
            g = groups[i]
            if g.kind != "velocity":
                errors.append(f"{at}: groups[{i}] is a {g.kind} group; expected a velocity group (the load is the "
                              "reaction of blocks moved at a prescribed velocity)")
            elif not any(g.velocity):
                errors.append(f"{at}: groups[{i}].velocity = {list(g.velocity)}: the load and the deflection are "
                              "taken along the load group's velocity; expected a non-zero velocity")
    pts = out["cmod_points"]
    if ("output", "cmod_points") not in bad and pts:
        at = f"{where('output', 'cmod_points')} = {[list(p) for p in pts]}"
        if len(pts) != 2:
            errors.append(f"{at}: {len(pts)} point{'s' if len(pts) != 1 else ''}; expected two points "
                          "[[x1, y1], [x2, y2]], the ends of the gauge")
        elif pts[0] == pts[1]:
            errors.append(f"{at}: the two points coincide; expected two points, one on either side of the notch mouth")
    return errors


AUTO_TILED_BLOCKS = 1_000_000  # generator = "auto": tiled above this many blocks, where "whole" holds GBs per rank


def resolved_generator(job: dict) -> str:
    """The generator that ``specimen.generator = "auto"`` stands for: "tiled" for a generated
    Voronoi rectangle of more than `AUTO_TILED_BLOCKS` blocks without a CMOD gauge (what
    the tiled set-up builds), else "whole"; an explicit "whole" or "tiled" is kept."""
    spec = job["specimen"]
    if spec["generator"] != "auto":
        return spec["generator"]
    if spec["file"] or spec["outline"] != "rectangle" or spec["tessellation"] != "voronoi" \
            or job["output"]["cmod_points"]:
        return "whole"
    size = spec["mean_block_size"]
    n = round(spec["width"] * spec["height"] / size ** 2) if size > 0 else spec["n_blocks"]
    return "tiled" if n > AUTO_TILED_BLOCKS else "whole"


def generator_errors(job: dict, where, ok) -> list[str]:
    """The tiled set-up (pdem/run/setup.py) builds generated Voronoi rectangles."""
    spec = job["specimen"]
    if not ok("specimen.generator") or spec["generator"] != "tiled":
        return []
    bad = []
    if ok("specimen.file") and spec["file"]:
        bad.append("specimen.file (a mesh is read, not generated)")
    if ok("specimen.outline") and spec["outline"] != "rectangle":
        bad.append(f"outline = {spec['outline']!r}")
    if ok("specimen.tessellation") and spec["tessellation"] != "voronoi":
        bad.append(f"tessellation = {spec['tessellation']!r}")
    if ok("output.cmod_points") and job["output"]["cmod_points"]:
        bad.append("output.cmod_points")
    if not bad:
        return []
    return [f"{where('specimen', 'generator')} = 'tiled': builds a generated Voronoi rectangle, not with "
            f"{', '.join(bad)}; expected generator = 'whole' for it"]


def outline_errors(spec: dict, where, ok) -> list[str]:
    """A non-rectangular outline: generator only (Voronoi), a notch inside the beam, a convex polygon."""
    errors = []
    shape = spec["outline"]
    if not ok("specimen.outline") or shape == "rectangle":
        return errors
    if ok("specimen.file") and spec["file"]:
        errors.append(f"{where('specimen', 'outline')} = {shape!r}: the outline of a generated specimen; with "
                      "specimen.file the mesh gives the shape (expected 'rectangle' or no file)")
    if ok("specimen.tessellation") and spec["tessellation"] != "voronoi":
        errors.append(f"{where('specimen', 'tessellation')} = {spec['tessellation']!r}: outline = {shape!r} is "
                      "built from clipped Voronoi cells; expected 'voronoi'")
    if shape == "disc" and ok("specimen.outline_segments") and spec["outline_segments"] % 2:
        errors.append(f"{where('specimen', 'outline_segments')} = {spec['outline_segments']}: expected an even "
                      "number (a flat edge at the top and at the bottom)")
    if shape == "notched-beam" and ok("specimen.notch_width", "specimen.notch_depth", "specimen.width",
                                      "specimen.height"):
        for key, full in (("notch_width", "width"), ("notch_depth", "height")):
            if not 0.0 < spec[key] < spec[full]:
                errors.append(f"{where('specimen', key)} = {_g(spec[key])}: a notched beam needs 0 < {key} < "
                              f"{full} = {_g(spec[full])}")
    if shape == "polygon" and ok("specimen.outline_points"):
        # imported here: the config layer loads without numpy and the geometry layer
        import numpy as np

        pts = np.array(spec["outline_points"], dtype=float).reshape(-1, 2)
        area = signed_area(pts) if len(pts) >= 3 else 0.0
        if len(pts) < 3 or area == 0.0:
            errors.append(f"{where('specimen', 'outline_points')}: expected at least 3 points enclosing an area")
        elif not is_convex(pts if area > 0 else pts[::-1], 0.0):
            errors.append(f"{where('specimen', 'outline_points')}: the polygon is not convex (or its points are "
                          "not in order around it); expected a convex polygon")
    return errors


def mesh_file_errors(name: str, base_dir: str, where: str) -> list[str]:
    """A missing mesh file (or a folder in its place), ``name`` resolved against ``base_dir``."""
    path = name if os.path.isabs(name) else os.path.normpath(os.path.join(base_dir, name))
    if os.path.isdir(path):
        return [f"{where} = {name!r}: is a directory, expected a mesh file"]
    if not os.path.isfile(path):
        return [f"{where} = {name!r}: no such mesh file ({path})"]
    return []
