"""Where a softening run's energy went (docs/validation.md §A.6): the interfaces' dissipated
energy split into its tensile part and the rest, from the run's final checkpoint.

    python docs/scripts/dissipation.py results/paper/concrete-tension [results/beam ...] [--area A]

For the linear tension softening with secant unloading (docs/model.md), a spring of area A
whose largest inelastic opening is w has dissipated exactly G_I A min(w / w_c, 1) in tension
(w_c = 2 G_I / sigma_t, each interface's sigma_t with a strength spread). The rest of
`fracture_energy` is the shear softening and friction of the springs and the elastic energy
released when an interface cracks. Printed per run: the total, the tensile part and the
rest (J and J per m^2 of the area: the ligament of a group-loaded test, else the
specimen's cross-section, or --area), the work done on the specimen by the loads and what
of it went outside the interfaces (contacts, damping), and the springs partly and fully
open.
"""
import argparse
import json
import os
import sys

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
sys.path.insert(0, ROOT)
import h5py  # noqa: E402
import numpy as np  # noqa: E402

from pdem.config import tomllib  # noqa: E402


def split(folder: str, area: float | None) -> dict:
    with h5py.File(os.path.join(folder, "checkpoint.h5"), "r") as ck:
        cfg = tomllib.loads(str(ck.attrs["config"]))
        mat, sp = cfg["material"], cfg["specimen"]
        if mat.get("interface_law") != "softening":
            raise SystemExit(f"{folder}: interface_law is {mat.get('interface_law')!r}, not 'softening'")
        ifc = ck["interfaces"]
        width = ifc["width"][...]
        pn = ifc["plastic_normal"][...]
        n = pn.shape[1]
        sf = ifc["strength_factor"][...]
        x = sf[:, 0] if sf.shape[1] else np.ones(len(width))
        spring_area = (width / n * sp["thickness"])[:, None]
        w_c = (2.0 * mat["fracture_energy"] / (mat["tensile_strength"] * x))[:, None]
        p = pn / w_c
        tension = float((mat["fracture_energy"] * spring_area * np.minimum(p, 1.0)).sum())
        total = float(ifc["fracture_energy"][...].sum())
    summary = json.load(open(os.path.join(folder, "summary.json")))
    if area is None:
        area = summary.get("ligament_area_m2") or sp["width"] * sp["thickness"]
    work = summary.get("work_of_fracture_J")
    return {"total_J": total, "tension_J": tension, "rest_J": total - tension, "area_m2": area,
            "work_J": work, "outside_J": None if work is None else work - total,
            "partly_open": int(((p > 0) & (p < 1)).sum()), "fully_open": int((p >= 1).sum()), "springs": p.size}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folders", nargs="+")
    ap.add_argument("--area", type=float, help="area to divide by [m^2] (default: ligament or cross-section)")
    a = ap.parse_args()
    for f in a.folders:
        s = split(f, a.area)
        per = lambda j: f"{j:.3g} J ({j / s['area_m2']:.3g} J/m^2)"  # noqa: E731
        print(f"{f}: interfaces {per(s['total_J'])}: tension {per(s['tension_J'])}, shear and release "
              f"{per(s['rest_J'])}" + ("" if s["work_J"] is None else
                                        f"; work of the loads {per(s['work_J'])}, outside the interfaces "
                                        f"{per(s['outside_J'])}")
              + f"; springs partly open {s['partly_open']}, fully open {s['fully_open']} of {s['springs']}")


if __name__ == "__main__":
    main()
