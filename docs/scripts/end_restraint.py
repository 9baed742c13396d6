"""End restraint of frictional platens at the peak, under contact.friction_model = velocity and spring.

    python docs/scripts/end_restraint.py [section.key=value ...]

Runs jobs/paper-compression-frictional.toml just past the peak (stop_fraction 0.9) with each
friction model and prints, at the history row of the peak: sum |f_x| / Fn of the platen
contacts (both platens), its inward (restraining) part sum -f_x sign(x - x_c) / Fn, and the
outward lateral displacement of the outer blocks (|x - x_c| > 50 mm) touching a platen
against that of the outer blocks at mid-height (ratio 1: free ends, 0: held).
"""
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))
from pdem.config import load_job  # noqa: E402
from pdem.run.simulation import Simulation  # noqa: E402

JOB = os.path.join(os.path.dirname(__file__), "..", "..", "jobs", "paper-compression-frictional.toml")

for model in ("velocity", "spring"):
    job = load_job(JOB, [f'contact.friction_model="{model}"', "loading.stop_fraction=0.9"] + sys.argv[1:])
    sim = Simulation(job)
    rows = []

    def sample(sim, s):
        b = sim.model.blocks
        no = b.n_owned
        pf = sim.plat_force  # (fx, fy) of the bottom platen, then of the top one, per block
        xc, h = 0.5 * sim.model.width, sim.model.height
        sgn = np.sign(b.initial_position[:no, 0] - xc)
        ux = (b.position[:no, 0] - b.initial_position[:no, 0]) * sgn
        outer = np.abs(b.initial_position[:no, 0] - xc) > 0.05
        ends = outer & ((pf[:, 1] != 0) | (pf[:, 3] != 0))
        mid = outer & (np.abs(b.initial_position[:no, 1] - 0.5 * h) < 0.03)
        fn = s["force_bottom"] + s["force_top"]
        rows.append((s["stress"], s["strain"], (np.abs(pf[:, 0]).sum() + np.abs(pf[:, 2]).sum()) / fn,
                     -((pf[:, 0] + pf[:, 2]) * sgn).sum() / fn, ux[ends].mean(), ux[mid].mean()))

    sim.progress = sample
    sim.run()
    r = np.array(rows)
    st, eps, total, inward, u_end, u_mid = r[int(np.argmax(r[:, 0]))]
    print(f"{model}: peak {st / 1e6:.2f} MPa at strain {eps:.3e}: sum|fx|/Fn {total:.4f}, inward {inward:.4f}; "
          f"outer blocks' outward displacement at the platens {u_end * 1e6:.2f} um, at mid-height "
          f"{u_mid * 1e6:.2f} um, ratio {u_end / u_mid:.3f}", flush=True)
