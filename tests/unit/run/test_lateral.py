"""loading.control = "lateral" (docs/model.md, "Platens"): the lateral gauge (field ``gauge``, history
``lateral_expansion``), the PI law on the gauge's rate (sign change, bounds, no update during the
ramp), its state through a checkpoint, the stop after the peak when the strain goes back, and the
job's errors.

A small prism (120 blocks, 60 x 120 mm) loaded fast with a short ramp, with the softening law and
low strengths, so that it cracks and the controller moves the platens back within 3,000 steps.
"""

import h5py
import numpy as np
import pytest

from pdem.config import default_job
from pdem.run.loading import STATE, Lateral, SpeedControl
from pdem.run.sampling import stop_reason
from pdem.errors import InputError
from pdem.fields import GAUGE_LEFT, GAUGE_RIGHT
from pdem.io.checkpoint import FORMAT, header_sha256, read_checkpoint, read_header
from pdem.io.checkpoint_write import write_checkpoint
from pdem.run.simulation import Simulation

SMALL = ["specimen.n_blocks=120", "specimen.width=0.06", "specimen.height=0.12", "loading.ramp_time=1e-5",
         "loading.strain_rate=4", "output.history_every=20", "loading.stop_fraction=0"]
LATERAL = ["loading.control='lateral'", "loading.control_every=20", "material.interface_law='softening'",
           "material.fracture_energy=20", "material.shear_fracture_energy=100", "material.tensile_strength=1.5e6",
           "material.cohesion=3e6"]
RAMP = 1e-3  # of the controller's unit tests [s]
LAW = Lateral(plant_gain=0.05, rate=0.01, integral_time=1e-4, gain=0.0)


def hist(sim, key):
    return np.asarray(sim.history[key], dtype=float)


def controller(*overrides, law=LAW, base=0.06):
    load = default_job(["loading.control='lateral'", f"loading.ramp_time={RAMP}", *overrides]).loading
    return SpeedControl(load, base, 1.0, True, law)


def follow(ctl, t0, g0, dt, rates):
    """Updates at t0 + k dt with the gauge growing at ``rates`` [m/s]; the speeds after each."""
    t, g, speeds = t0, g0, []
    for r in rates:
        t, g = t + dt, g + r * dt
        ctl.lateral(t, g)
        speeds.append(ctl.speed)
    return speeds


# ----------------------------------------------------------------------------- the control law

def test_the_speed_reverses_when_the_gauge_runs_ahead_and_stays_bounded():
    ctl = controller()
    assert ctl.bounds() == (-1.2, 0.06)  # max_speed 0: unloads up to 20 times, loads at most at the constant speed
    assert ctl.speed == 0.06  # r / nu_g = 0.2 m/s, capped at the constant speed
    ctl.lateral(0.5 * RAMP, 1e-6)  # during the ramp: nothing, not even recorded
    assert ctl.updates == 0 and ctl.speed == 0.06
    dt = 1e-6
    ctl.lateral(RAMP + dt, 2e-6)  # records the gauge only
    assert ctl.updates == 1 and ctl.speed == 0.06
    on_target = follow(ctl, RAMP + dt, 2e-6, dt, [0.01] * 5)
    assert on_target == pytest.approx([0.06] * 5, abs=1e-12)  # the gauge at its rate: no change (but round-off)
    ahead = follow(ctl, ctl.time, ctl.gauge, dt, [0.5] * 400)  # the gauge runs ahead (snap-back)
    assert ahead[0] < 0.06 and min(ahead) < 0 and np.all(np.diff(ahead) <= 0)
    assert ahead[-1] == -1.2  # clipped at -max_speed, no wind-up below it
    behind = follow(ctl, ctl.time, ctl.gauge, dt, [0.0] * 4000)  # the gauge stops: load again
    assert behind[0] > -1.2 and np.all(np.diff(behind) >= 0) and behind[-1] == 0.06


def test_the_law_step_by_step():
    """s_n = s_{n-1} + (k_p (e_n - e_{n-1}) + dt / T_i e_n) / nu_g, e = r - dg / dt."""
    law = Lateral(plant_gain=0.05, rate=0.01, integral_time=1e-4, gain=0.3)
    ctl = controller("loading.max_speed=0.5", law=law, base=0.4)
    assert ctl.speed == 0.01 / 0.05  # r / nu_g, below the constant speed
    t, g, s, e_prev = RAMP + 1e-6, 0.0, ctl.speed, None
    ctl.lateral(t, g)
    for k, rate in enumerate([0.02, 0.005, -0.01, 0.03]):
        dt = 1e-6 * (1 + k)
        t, g_prev, g = t + dt, g, g + rate * dt
        ctl.lateral(t, g)
        e = law.rate - (g - g_prev) / dt
        change = 0.0 if e_prev is None else e - e_prev
        s = s + (law.gain * change + dt / law.integral_time * e) / law.plant_gain
        assert ctl.speed == pytest.approx(s, rel=1e-12, abs=1e-15)
        assert ctl.error == pytest.approx(e, rel=1e-12)
        e_prev = e


def test_other_controls_ignore_the_gauge_and_the_state_round_trips():
    ctl = SpeedControl(default_job(["loading.control='adaptive'"]).loading, 0.06, 1.0, True, LAW)
    ctl.lateral(1.0, 1e-3)
    assert ctl.updates == 0 and ctl.speed == 0.06
    ctl = controller()
    follow(ctl, RAMP + 1e-6, 0.0, 1e-6, [0.3] * 7)
    copy = controller()
    copy.state = {k: np.float64(v) if k != "control_updates" else np.int64(v) for k, v in ctl.state.items()}
    assert tuple(ctl.state) == STATE and copy.state == ctl.state
    assert follow(copy, ctl.time, ctl.gauge, 1e-6, [0.2] * 3) == follow(ctl, ctl.time, ctl.gauge, 1e-6, [0.2] * 3)


def test_defaults_are_derived_from_the_job():
    sim = Simulation(default_job(SMALL + ["loading.control='lateral'"]))
    m, lat = sim.model, sim.loading.lateral_constants
    assert lat.plant_gain == pytest.approx(0.1 * m.width / m.height)
    assert lat.rate == pytest.approx(0.25 * 4.0 * m.width)  # poisson_ratio * strain_rate * width
    assert lat.integral_time == pytest.approx(3 * m.height / np.sqrt(20.7e9 / 2400.0))
    assert lat.gain == 0.0
    sim = Simulation(default_job(SMALL + ["loading.control='lateral'", "loading.lateral_rate=0.002",
                                          "loading.lateral_integral_time=2e-4"]))
    assert sim.loading.lateral_constants[1:3] == (0.002, 2e-4)


def test_softened_counts_the_rows_after_the_peak_even_when_the_strain_goes_back():
    job = default_job(["loading.control='lateral'"])
    row = {"step": 900, "strain": 1e-4, "stress": 1e6}
    assert stop_reason(job, True, row, 900, 10e6, 500) == "softened"  # strain below that of the peak
    assert stop_reason(job, True, dict(row, step=500), 500, 10e6, 500) == ""
    assert stop_reason(job, True, dict(row, stress=3e6), 900, 10e6, 500) == ""


# ----------------------------------------------------------------------------- the gauge

def test_the_gauge_blocks_and_the_lateral_expansion():
    sim = Simulation(default_job(SMALL + ["solver.max_steps=600"]))
    b, m = sim.model.blocks, sim.model
    x0, y0, x1, y1 = m.asm.bounds
    band = 0.2 * (y1 - y0)
    for code, level in ((GAUGE_LEFT, x0), (GAUGE_RIGHT, x1)):
        idx = np.nonzero(b.gauge == code)[0]
        assert len(idx) >= 2 and sim.gauge_counts[code == GAUGE_RIGHT] == len(idx)
        assert np.all(np.abs(b.initial_position[idx, 1] - 0.5 * (y0 + y1)) <= 0.5 * band)
        on_face = set(m.asm.boundary_edges(level, 1e-9, axis=0)[0])
        assert set(idx) <= on_face
        near = [i for i in on_face if abs(b.initial_position[i, 1] - 0.5 * (y0 + y1)) <= 0.5 * band]
        assert sorted(near) == sorted(idx)  # every face block in the band
    sim.run()
    g = hist(sim, "lateral_expansion")
    assert g[0] == 0.0 and g[-1] > 0  # compression: the prism expands (constant control too)
    ux = b.position[:, 0] - b.initial_position[:, 0]
    expected = ux[b.gauge == GAUGE_RIGHT].mean() - ux[b.gauge == GAUGE_LEFT].mean()
    assert g[-1] == pytest.approx(expected, rel=1e-12)
    wider = Simulation(default_job(SMALL + ["loading.lateral_band=0.5"]))
    assert sum(wider.gauge_counts) > sum(sim.gauge_counts)


def test_a_lateral_run_moves_the_platens_back_and_restarts_exactly(tmp_path):
    over = SMALL + LATERAL + ["output.checkpoint_every=0"]
    full = Simulation(default_job(over + ["solver.max_steps=3000"]))
    full.run()
    v = hist(full, "platen_speed")
    assert v.max() == full.model.platen_speed and v.min() < 0  # loaded at the constant speed, then back
    assert np.any(np.diff(hist(full, "strain")) < 0)
    first = Simulation(default_job(over + ["solver.max_steps=1500"]))
    first.run()
    assert first.loading.updates > 10
    path = str(tmp_path / "checkpoint.h5")
    write_checkpoint(first.snapshot(), path)
    ck = read_checkpoint(path)
    assert {k: ck["attrs"][k] for k in STATE} == first.loading.state
    second = Simulation(default_job(over + ["solver.max_steps=3000"]), checkpoint=path)
    assert second.loading.state == first.loading.state
    second.run()
    assert second.state_sha256() == full.state_sha256()
    for key in full.record.fields:
        assert np.array_equal(hist(second, key), hist(full, key)), key
    # a checkpoint without the controller's state (before format 7) is refused
    head = read_header(path)
    with h5py.File(path, "r+") as h5:  # without the attribute, and a header digest that matches that
        del h5.attrs["control_updates"]
        small = {f"{g}/{k}": v for g in ("platens", "history", "events", "digests") for k, v in head[g].items()}
        h5.attrs["header_sha256"] = header_sha256(dict(h5.attrs), small)
    with pytest.raises(InputError, match="checkpoint: no control_updates"):
        Simulation(default_job(over), checkpoint=path)
    with h5py.File(path, "r+") as h5:
        h5.attrs["format"] = 5
    with pytest.raises(InputError, match=rf"^{path}: format 5, this pdem reads format {FORMAT}$"):
        read_checkpoint(path)


# ----------------------------------------------------------------------------- job errors

@pytest.mark.parametrize("overrides, message", [
    (["loading.test='tension'", "loading.platens='glued'"],
     (r"control = 'lateral': servo-controls the lateral expansion of a compression test, and test = 'tension'; "
      r"expected test = 'compression'")),
    (["loading.test='none'"], r"control = 'lateral'.*test = 'none'"),
    (["loading.lateral_rate=0"], r"\[loading\] lateral_rate = 0: must be > 0"),
    (["loading.lateral_rate=-0.01"], r"lateral_rate = -0.01: must be > 0"),
    (["loading.lateral_rate='fast'"], r"lateral_rate = 'fast': expected a number or 'auto'"),
    (["loading.lateral_integral_time=0"], r"lateral_integral_time = 0: must be > 0"),
    (["loading.lateral_ratio=0"], r"lateral_ratio = 0: must be > 0"),
    (["loading.lateral_gain=-1"], r"lateral_gain = -1: must be >= 0"),
    (["loading.lateral_band=0"], r"lateral_band = 0: must be > 0"),
    (["loading.lateral_band=1.5"], r"lateral_band = 1.5: must be <= 1"),
])
def test_bad_jobs_are_refused(overrides, message):
    with pytest.raises(InputError, match=message) as info:
        default_job(["loading.control='lateral'"] + overrides)
    assert len(str(info.value).splitlines()) == 1


def test_a_specimen_without_vertical_faces_has_no_gauge():
    hexagon = "[[0.0, 0.05], [0.03, 0.0], [0.07, 0.0], [0.1, 0.05], [0.07, 0.1], [0.03, 0.1]]"
    shape = ["specimen.outline='polygon'", f"specimen.outline_points={hexagon}", "specimen.n_blocks=80"]
    sim = Simulation(default_job(shape + ["solver.max_steps=40"]))  # constant control: no gauge, the column is 0
    assert sim.gauge_counts == (0, 0)
    sim.run()
    assert np.all(hist(sim, "lateral_expansion") == 0.0)
    with pytest.raises(InputError, match=r"lateral_band = 0.2: no block of the left face x = .* has its "
                                         r"centroid in the band") as info:
        Simulation(default_job(shape + ["loading.control='lateral'"]))
    assert "right face" in str(info.value)
