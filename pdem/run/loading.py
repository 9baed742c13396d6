"""The platen speed (docs/model.md, "Platens"): a ramp over ramp_time up to the controller's
speed, which is the constant protocol's speed, or, with adaptive control, follows the
kinetic-to-elastic energy ratio R, or, with lateral control, makes the lateral expansion at
mid-height (the history's ``lateral_expansion``) grow at a set rate. The controllers' state is
`SpeedControl.state`, checkpointed as the scalars of `STATE`."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

STATE = ("control_speed", "control_gauge", "control_time", "control_error", "control_updates")


class Lateral(NamedTuple):
    """The constants of lateral control, resolved from the job (`lateral_setting`)."""

    plant_gain: float  # nu_g = d(gauge) / d(platen displacement) in the elastic range [-]
    rate: float  # r, the target rate of the gauge [m/s]
    integral_time: float  # T_i [s]
    gain: float  # k_p [-]


def lateral_setting(job, base: float, width: float, height: float) -> Lateral:
    """Lateral control's constants: the plant gain lateral_ratio * width / height, the rate
    (lateral_rate, 'auto': poisson_ratio * base * width / height, the lateral rate of an elastic
    continuum at the constant protocol's strain rate), the integral time (lateral_integral_time,
    'auto': 3 height / c with c = sqrt(E / density)) and the proportional gain."""
    load, mat = job.loading, job.material
    aspect = width / height
    rate = mat.poisson_ratio * base * aspect if load.lateral_rate == "auto" else float(load.lateral_rate)
    ti = load.lateral_integral_time
    ti = 3.0 * height / math.sqrt(mat.young_modulus / mat.density) if ti == "auto" else float(ti)
    return Lateral(load.lateral_ratio * aspect, rate, ti, load.lateral_gain)


class SpeedControl:
    """The relative platen speed of a run: ``loading`` is the job's [loading] section, ``base``
    the constant protocol's speed [m/s], ``load_sign`` +1 in compression, -1 in tension, and
    ``lateral`` the constants of lateral control (`lateral_setting`; unused by the others)."""

    def __init__(self, loading, base: float, load_sign: float, active: bool, lateral: Lateral | None = None):
        self.loading, self.base, self.load_sign, self.active = loading, base, load_sign, active
        self.lateral_constants = lateral
        self.speed = self.initial_speed()
        # lateral control: the gauge [m], time [s] and rate error [m/s] of the last update, and
        # the number of updates after the ramp (the first records the gauge, the second a rate)
        self.gauge, self.time, self.error, self.updates = 0.0, 0.0, 0.0, 0

    @property
    def state(self) -> dict:
        """The controller's state, as a checkpoint stores it (the scalars of `STATE`)."""
        return dict(zip(STATE, (self.speed, self.gauge, self.time, self.error, self.updates)))

    @state.setter
    def state(self, values: dict):
        self.speed, self.gauge, self.time, self.error = (float(values[k]) for k in STATE[:4])
        self.updates = int(values["control_updates"])

    def initial_speed(self) -> float:
        """The speed the ramp leads to: the constant protocol's, within [min_speed, max_speed]
        (adaptive); the speed of the target rate on the elastic plant, r / nu_g, within the
        bounds (lateral: the constant protocol's with the defaults)."""
        control = self.loading.control
        if control == "constant":
            return self.base
        lo, hi = self.bounds()
        if control == "adaptive":
            start = self.base
        else:
            start = self.lateral_constants.rate / self.lateral_constants.plant_gain
        return min(max(start, lo), hi)

    def bounds(self) -> tuple:
        """(lowest, highest) controlled speed [m/s]; max_speed 0 in the job: 20 times the constant
        speed. Adaptive: (min_speed, max_speed), min_speed 0: the constant speed. Lateral:
        (-max_speed, the lower of max_speed and the constant speed): it unloads up to max_speed
        and loads no faster than the constant protocol."""
        load, base = self.loading, self.base
        hi = load.max_speed if load.max_speed > 0 else 20.0 * base
        if load.control == "lateral":
            return -hi, min(hi, base)
        return (load.min_speed if load.min_speed > 0 else base), hi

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

    def lateral(self, t: float, gauge: float):
        """Lateral control, at every control_every steps after the ramp: a PI controller in
        velocity form on the rate of the lateral expansion ``gauge`` [m] at time ``t`` [s],

            e_n = r - (g_n - g_{n-1}) / (t_n - t_{n-1})
            s_n = clip(s_{n-1} + (k_p (e_n - e_{n-1}) + (t_n - t_{n-1}) / T_i e_n) / nu_g, bounds)

        The first update after the ramp only records (g, t) (there is no rate yet), and the second
        has no previous error (its proportional term starts from it). The speed changes sign when
        the gauge runs ahead of its programme: the platens move back (snap-back). Clipping the
        speed itself keeps the integral from winding up. The gauge is an exact global sum, so
        every rank takes the same value."""
        load, lat = self.loading, self.lateral_constants
        if load.control != "lateral" or not self.active or t <= load.ramp_time:
            return
        if self.updates > 0:
            dt = t - self.time
            error = lat.rate - (gauge - self.gauge) / dt
            change = error - self.error if self.updates > 1 else 0.0
            lo, hi = self.bounds()
            self.speed = min(hi, max(lo, self.speed + (lat.gain * change + dt / lat.integral_time * error)
                                     / lat.plant_gain))
            self.error = error
        self.gauge, self.time = gauge, t
        self.updates += 1
