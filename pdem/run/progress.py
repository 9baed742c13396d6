"""The progress bar of ``pdem run`` (tqdm, on rank 0, to stderr): strain or steps done, the
stress or the load, the cracks, and the time left.
"""

from __future__ import annotations

import sys


class Progress:
    """tqdm progress bar on rank 0: strain, stress, cracks, ETA."""

    def __init__(self, job, enabled: bool):
        self.bar = None
        self.enabled = enabled
        self.job = job

    def __call__(self, sim, s):
        if not self.enabled:
            return
        if self.bar is None:
            from tqdm import tqdm
            active = sim.model.platens.active
            total = self.job.loading.max_strain if active else self.job.solver.max_steps
            self.active = active
            self.bar = tqdm(total=total, unit="" if active else "step", file=sys.stderr,
                            bar_format="{l_bar}{bar}| {elapsed}<{remaining} {postfix}", dynamic_ncols=True)
        self.bar.n = min(s["strain"], self.bar.total) if self.active else s["step"]
        measure = (f"deflection {s['deflection'] * 1e6:.3g} um load {s['load'] / 1e3:.3g} kN" if "load" in s else
                   f"strain {s['strain']:.2e} stress {s['stress'] / 1e6:.2f} MPa")
        self.bar.set_postfix_str(f"step {s['step']} {measure} cracks {int(s['cracked_interfaces'])}", refresh=False)
        self.bar.refresh()

    def close(self):
        if self.bar is not None:
            self.bar.close()
