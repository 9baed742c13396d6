"""The platen speed (docs/model.md, "Platens"): a ramp over ramp_time up to the controller's
speed, which is the constant protocol's speed or, with adaptive control, follows the
kinetic-to-elastic energy ratio R. The controller's state is one number, `SpeedControl.speed`
(checkpointed as ``control_speed``)."""

from __future__ import annotations

import math

import numpy as np


class SpeedControl:
    """The relative platen speed of a run: ``loading`` is the job's [loading] section, ``base``
    the constant protocol's speed [m/s], ``load_sign`` +1 in compression, -1 in tension."""

    def __init__(self, loading, base: float, load_sign: float, active: bool):
        self.loading, self.base, self.load_sign, self.active = loading, base, load_sign, active
        self.speed = self.initial_speed()

    def initial_speed(self) -> float:
        """The speed the ramp leads to: the constant protocol's, within [min_speed, max_speed] (adaptive)."""
        if self.loading.control != "adaptive":
            return self.base
        lo, hi = self.bounds()
        return min(max(self.base, lo), hi)

    def bounds(self) -> tuple:
        """(min_speed, max_speed) of adaptive control [m/s]; 0 in the job: the constant speed, 20 times it."""
        load, base = self.loading, self.base
        return (load.min_speed if load.min_speed > 0 else base, load.max_speed if load.max_speed > 0 else 20.0 * base)

    def speed_at(self, t: float) -> float:
        """Relative platen speed at time t [m/s]: the controller's speed, ramped up over ramp_time."""
        ramp = self.loading.ramp_time
        return self.speed * (min(1.0, t / ramp) if ramp > 0 else 1.0)

    def velocities(self, t: float) -> np.ndarray:
        """Vertical velocities of (bottom, top) at time t [m/s]."""
        s = 0.5 * self.speed_at(t) * self.load_sign
        return np.array([s, -s])

    def control(self, t: float, ke: float, e_el: float):
        """Adaptive control, at every control_every steps after the ramp: multiply the platen speed by
        sqrt(target_ratio / R), R = ke / e_el, bounded to [speed_cut, speed_growth] and the speed to
        [min_speed, max_speed]. Only the velocity changes (the platens' levels are integrated from it),
        and it depends only on globally reduced (exact) sums, so every rank takes the same value."""
        load = self.loading
        if load.control != "adaptive" or not self.active or t < load.ramp_time:
            return
        if e_el <= 0.0:
            return
        ratio = ke / e_el
        factor = math.sqrt(load.target_ratio / ratio) if ratio > 0 else load.speed_growth
        factor = min(load.speed_growth, max(load.speed_cut, factor))
        lo, hi = self.bounds()
        self.speed = min(hi, max(lo, self.speed * factor))
