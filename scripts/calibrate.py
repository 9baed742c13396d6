"""Calibrate pdem's normal-strength concrete and write its job files (docs/validation.md §A).

One parameter set (the `softening` interface law, sticking friction, local damping and a
strength spread) is found so that the 150 x 300 mm prism meets the targets of a
normal-strength concrete::

    E = 30 GPa (interior modulus), ft = 3 MPa, fc = 33 MPa (fc/ft = 11), G_F = 100 J/m^2

Each iteration runs direct tension and lubricated compression (one `pdem sweep` of two
named points, two at a time) into results/calibrate/iter-K/, measures them
(`pdem.study.measures`), and scales the four free parameters by target / measured:

    young_modulus (and the contact's a1 = young_modulus, a2 = 1000 a1)   by E
    tensile_strength                                                      by ft
    cohesion                                                              by fc
    fracture_energy (and shear_fracture_energy = SHEAR_RATIO x it)         by G_F

until every measure is within its tolerance (TOLERANCE). The start is the committed
jobs/concrete-compression-lubricated.toml, so a run of the script on a fresh clone is one
iteration that checks the committed parameters. ``--write-jobs`` writes the eight
jobs/concrete-*.toml from the final parameters (the seven of JOB_SPECS and the notched beam)::

    python scripts/calibrate.py                    # check the committed parameters (one iteration)
    python scripts/calibrate.py --iterations 5 --write-jobs
    python scripts/calibrate.py --start young_modulus=5.4e9,tensile_strength=3e6 --iterations 4

The numbers of every iteration go to results/calibrate/calibration.json.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, ROOT)
OUT = os.path.join(ROOT, "results", "calibrate")
JOBS = os.path.join(ROOT, "jobs")

TARGETS = {"E": 30e9, "ft": 3e6, "fc": 33e6, "G_F": 100.0}
TOLERANCE = {"E": 0.03, "ft": 0.03, "fc": 0.05, "G_F": 0.10}
SHEAR_RATIO = 100.0  # G_II / G_I (docs/validation.md §A.1: why so large)
FREE = ("young_modulus", "tensile_strength", "cohesion", "fracture_energy")
SCALES = {"young_modulus": "E", "tensile_strength": "ft", "cohesion": "fc", "fracture_energy": "G_F"}

# ---------------------------------------------------------------- the jobs

MATERIAL = """[material]
density = 2400.0
young_modulus = {young_modulus!r}
poisson_ratio = 0.25
tensile_strength = {tensile_strength!r}
cohesion = {cohesion!r}
friction = 0.5
springs_per_interface = 4
interface_law = "softening"
fracture_energy = {fracture_energy!r}
shear_fracture_energy = {shear_fracture_energy!r}
strength_spread = 0.3

[contact]
a1 = {young_modulus!r}
a2 = {a2!r}
reference_length = 0.0254
unloading_factor = 2.5
friction = 0.5
friction_model = "spring"
"""

SOLVER = """[solver]
damping = "local"
time_step = "auto"
safety_factor = 0.3
max_steps = 3000000
"""

HEADER = """# {title}
# pdem's normal-strength concrete (docs/validation.md §A): one parameter set, found by
# scripts/calibrate.py against E = 30 GPa, ft = 3 MPa, fc = 33 MPa and G_F = 100 J/m^2; the
# softening interface law, sticking friction, local damping and a strength spread of 0.3.
# Written by `python scripts/calibrate.py --write-jobs`: change the parameters there. Units: SI.
"""


# the block size of the size series and the notched beam (4.6 mm: 1,200 blocks in the beam); the
# 150 x 300 mm prisms keep the calibration's 626 blocks (8.5 mm). With 8.5 mm blocks the 50 mm prism is
# six blocks high and ends on a frictional plateau, and the beam's ligament is 6.5 blocks long
# (docs/validation.md, A.4 and A.6); direct tension at 4.6 mm keeps ft and G_F (concrete-tension-fine).
FINE_BLOCK_SIZE = 0.004615


def specimen(width, height, seed=1):
    size = "n_blocks = 626" if (width, height) == (0.15, 0.30) else f"mean_block_size = {FINE_BLOCK_SIZE!r}"
    return f"""[specimen]
width = {width!r}
height = {height!r}
thickness = 1.0
{size}
tessellation = "voronoi"
seeding = "poisson-disk"
aggregate_fraction = 0.75
seed = {seed}
"""


def loading(test, platens, extra="", max_strain=0.01):
    if test == "tension":
        return f"""[loading]
test = "tension"
platens = "glued"
strain_rate = 0.1
max_strain = 0.01
stop_fraction = 0.01
{extra}"""
    return f"""[loading]
test = "compression"
platens = "{platens}"
strain_rate = 0.2
max_strain = {max_strain!r}
stop_fraction = 0.2
{extra}"""


def output(frame_strain):
    return f"""[output]
history_every = 50
frame_strain = {frame_strain!r}
"""


# name -> (title, width, height, test, platens, extra loading lines, frame strain)
JOB_SPECS = {
    "concrete-compression-lubricated": ("Compression of the 150 x 300 mm prism between lubricated platens.",
                                        0.15, 0.30, "compression", "lubricated", "", 5e-5),
    "concrete-compression-frictional": ("Compression of the 150 x 300 mm prism between frictional platens (mu 0.3).",
                                        0.15, 0.30, "compression", "frictional", "platen_friction = 0.3\n", 5e-5),
    "concrete-compression-fixed": ("Compression of the 150 x 300 mm prism with laterally fixed (bonded) ends.",
                                   0.15, 0.30, "compression", "fixed", "", 5e-5),
    "concrete-tension": ("Direct tension of the 150 x 300 mm prism glued to its platens, run to separation "
                         "(stress below 1 % of the peak).", 0.15, 0.30, "tension", "glued", "", 1e-5),
    "concrete-size-h050": ("Van Mier's size series: 100 mm wide, 50 mm high, lubricated platens, blocks of 4.6 mm.",
                           0.10, 0.05, "compression", "lubricated", "", 5e-5),
    "concrete-size-h100": ("Van Mier's size series: 100 mm wide, 100 mm high, lubricated platens, blocks of 4.6 mm.",
                           0.10, 0.10, "compression", "lubricated", "", 5e-5),
    "concrete-size-h200": ("Van Mier's size series: 100 mm wide, 200 mm high, lubricated platens, blocks of 4.6 mm.",
                           0.10, 0.20, "compression", "lubricated", "", 5e-5),
}


BEAM = """[specimen]
outline = "notched-beam"
width = 0.32
height = 0.08
notch_width = 0.004
notch_depth = 0.025
thickness = 1.0
n_blocks = 1200
tessellation = "voronoi"
seeding = "poisson-disk"
aggregate_fraction = 0.75
seed = 1

{material}
[loading]
test = "none"
load_group = "load"
ramp_time = 1e-3
stop_fraction = 0.05
stop_samples = 10

[solver]
damping = "local"
time_step = "auto"
safety_factor = 0.3
max_steps = 3000000

[output]
history_every = 50
frame_every = 20000
cmod_points = [[0.155, 0.0], [0.165, 0.0]]

[[groups]]
name = "left"
near = [0.01, 0.0]
count = 4
fixed = true

[[groups]]
name = "right"
near = [0.31, 0.0]
count = 4
fixed = true
components = "y"

[[groups]]
name = "load"
near = [0.16, 0.08]
count = 4
velocity = [0.0, -0.02]
components = "y"
"""
BEAM_TITLE = ("Three-point bending of the notched beam of jobs/three-point-bending.toml (320 x 80 mm, span 300 mm,\n"
              "# notch 25 mm) in the concrete, run to separation: the work of fracture G_F (RILEM TC 50-FMC).\n"
              "# Four blocks at each support and at the load point, loaded at 20 mm/s. 1,200 blocks\n"
              "# (4.6 mm): the ligament spans 12 of them; at 600 (6.5 mm) and 355 (8.5 mm, the prisms' size) the\n"
              "# work of fracture measures the block size as much as the material (docs/validation.md, A.6).")


def full(params: dict) -> dict:
    """The free parameters, to four significant digits (a job a person reads), with those that
    follow from them (a2, shear_fracture_energy)."""
    p = {k: float(f"{float(params[k]):.4g}") for k in FREE}
    p["a2"] = 1000.0 * p["young_modulus"]
    p["shear_fracture_energy"] = SHEAR_RATIO * p["fracture_energy"]
    return p


def job_text(name: str, params: dict) -> str:
    if name == "concrete-three-point-bending":
        return "\n".join([HEADER.format(title=BEAM_TITLE), BEAM.format(material=MATERIAL.format(**full(params)))])
    title, w, h, test, platens, extra, fs = JOB_SPECS[name]
    # the 50 mm prism to 0.6 mm of platen displacement: past about 0.7 mm, loose blocks are squeezed
    # out sideways between its lubricated platens (a block left the domain at 0.70 mm in a trial)
    max_strain = max(0.01, round(0.0006 / h, 6))
    return "\n".join([HEADER.format(title=title), specimen(w, h), MATERIAL.format(**full(params)),
                      loading(test, platens, extra, max_strain), SOLVER, output(fs)])


def committed_params() -> dict:
    """The free parameters of the committed jobs/concrete-compression-lubricated.toml."""
    from pdem.config import tomllib
    with open(os.path.join(JOBS, "concrete-compression-lubricated.toml"), "rb") as fh:
        mat = tomllib.load(fh)["material"]
    return {k: float(mat[k]) for k in FREE}


# ---------------------------------------------------------------- one iteration

def measure(folder_t: str, folder_c: str) -> dict:
    """E, nu, fc, ft, G_F and the other concrete numbers of a tension and a compression run."""
    from pdem.study import measures as m
    from pdem.io.reader import Results
    rt, rc = Results(folder_t), Results(folder_c)
    ht, hc = rt.history, rc.history
    curve = m.interior_curve(rc)
    e, nu = m.interior_modulus(curve)
    ic, it = m.peak_index(hc["stress"]), m.peak_index(ht["stress"])
    area = rt.summary.get("ligament_area_m2") or _cross_section(rt)
    return {"E": e, "nu": nu, "fc": float(hc["stress"][ic]), "ft": float(ht["stress"][it]),
            "fc_over_ft": float(hc["stress"][ic] / ht["stress"][it]),
            "strain_at_peak_c": m.strain_at_peak(curve, hc["step"][ic]),
            "onset_t": m.onset_fraction(ht["stress"], ht["strain"]),
            "G_F": float(ht["fracture_energy"][-1] / area),
            "tension_final_fraction": float(ht["stress"][-1] / ht["stress"][it]),
            "post_50_c_mm": 1e3 * (m.post_peak_displacement(hc["platen_displacement"], hc["stress"], 0.5) or float("nan")),
            "wall_s": rt.summary["wall_s"] + rc.summary["wall_s"]}


def _cross_section(res) -> float:
    from pdem.config import tomllib
    sp = tomllib.loads(str(res.attrs["config"]))["specimen"]
    return float(sp["width"]) * float(sp["thickness"])


def iterate(params: dict, k: int, parallel: int, mpirun: str) -> dict:
    """Run and measure one iteration; returns the measures."""
    from pdem.study.sweep import named_points
    from pdem.study.sweep_run import Runner
    folder = os.path.join(OUT, f"iter-{k}")
    os.makedirs(folder, exist_ok=True)
    points = {}
    for name, job in (("tension", "concrete-tension"), ("compression", "concrete-compression-lubricated")):
        path = os.path.join(folder, f"{job}.toml")
        with open(path, "w") as fh:
            fh.write(job_text(job, params))
        points[name] = (path, {})
    sweep = named_points(points, path="scripts/calibrate.py")
    table = Runner(sweep, folder, parallel, 1, mpirun, log=lambda msg: print(msg, flush=True)).run()
    bad = [r for r in table.rows if r["status"] != "done"]
    if bad:
        raise SystemExit(f"calibrate: iteration {k}: {bad[0]['name']}: {bad[0]['status']}: {bad[0]['error']}")
    return measure(os.path.join(folder, "tension"), os.path.join(folder, "compression"))


def converged(meas: dict) -> bool:
    return all(abs(meas[q] / TARGETS[q] - 1.0) <= TOLERANCE[q] for q in TARGETS)


def update(params: dict, meas: dict) -> dict:
    """Scale each free parameter by its measure's target / measured."""
    return {k: params[k] * TARGETS[SCALES[k]] / meas[SCALES[k]] for k in FREE}


def _parse_start(text: str) -> dict:
    out = {}
    for item in filter(None, text.split(",")):
        key, _, val = item.partition("=")
        if key not in FREE:
            raise SystemExit(f"calibrate: --start {key}: not one of {', '.join(FREE)}")
        out[key] = float(val)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--iterations", type=int, default=1, help="at most this many iterations (default 1: a check)")
    ap.add_argument("--start", default="", help="key=value,... replacing committed parameters to start from")
    ap.add_argument("--write-jobs", action="store_true", help="write jobs/concrete-*.toml from the final parameters")
    ap.add_argument("--parallel", type=int, default=2, help="runs at once (default 2)")
    ap.add_argument("--mpirun", default=os.environ.get("MPIRUN", "mpirun"))
    a = ap.parse_args(argv)
    params = committed_params() if os.path.exists(os.path.join(JOBS, "concrete-compression-lubricated.toml")) else {}
    params.update(_parse_start(a.start))
    missing = [k for k in FREE if k not in params]
    if missing:
        raise SystemExit(f"calibrate: no start for {', '.join(missing)} (give --start)")
    log = []
    for k in range(a.iterations):
        meas = iterate(params, k, a.parallel, a.mpirun)
        log.append({"iteration": k, "params": full(params), "measured": meas, "converged": converged(meas)})
        print(f"[calibrate] iteration {k}: " + ", ".join(f"{q} {meas[q]:.4g} (target {TARGETS[q]:.4g})"
                                                         for q in TARGETS)
              + f"; fc/ft {meas['fc_over_ft']:.2f}, strain at peak {meas['strain_at_peak_c']:.2e}, "
                f"tension onset {meas['onset_t']:.2f}", flush=True)
        if converged(meas):
            break
        if k + 1 < a.iterations:
            params = update(params, meas)
    with open(os.path.join(OUT, "calibration.json"), "w") as fh:
        json.dump({"targets": TARGETS, "tolerance": TOLERANCE, "iterations": log}, fh, indent=1)
    if a.write_jobs:
        final = log[-1]["params"] if log[-1]["converged"] else update(params, log[-1]["measured"])
        for name in tuple(JOB_SPECS) + ("concrete-three-point-bending",):
            with open(os.path.join(JOBS, f"{name}.toml"), "w") as fh:
                fh.write(job_text(name, final))
        print(f"[calibrate] wrote {len(JOB_SPECS) + 1} jobs/concrete-*.toml")
    return 0 if log[-1]["converged"] else 1


if __name__ == "__main__":
    sys.exit(main())
