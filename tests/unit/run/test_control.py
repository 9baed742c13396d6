"""loading.control: the constant platen speed, and adaptive control on the kinetic-to-elastic
energy ratio R (docs/model.md, "Platens"): the control law, the history columns
``platen_speed`` and ``kinetic_ratio``, a continuous platen displacement, and an exact restart.

A small prism (240 blocks, 90 x 180 mm) with a short ramp, so that the controller acts
after a few hundred steps.
"""

import math

import numpy as np
import pytest

from pdem.config import default_job
from pdem.errors import InputError
from pdem.io.checkpoint import FORMAT, header_sha256, read_checkpoint, read_header
from pdem.io.checkpoint_write import write_checkpoint
from pdem.run.sampling import control_energies
from pdem.run.simulation import Simulation

SMALL = ["specimen.n_blocks=240", "specimen.width=0.09", "specimen.height=0.18", "loading.ramp_time=2e-5",
         "output.history_every=25"]
ADAPTIVE = ["loading.control='adaptive'"]


def job(*overrides):
    return default_job(SMALL + list(overrides))


def hist(sim, key):
    return np.asarray(sim.history[key], dtype=float)


def test_constant_speed_column_and_ratio():
    sim = Simulation(job("solver.max_steps=600"))
    sim.run()
    t, v = hist(sim, "time"), hist(sim, "platen_speed")
    base = sim.model.platen_speed
    ramp = sim.job.loading.ramp_time
    after = t >= ramp
    assert after.sum() > 10 and np.all(v[after] == base)
    assert np.allclose(v[~after], base * t[~after] / ramp)
    ke, el, r = hist(sim, "kinetic_energy"), hist(sim, "elastic_energy"), hist(sim, "kinetic_ratio")
    assert np.array_equal(r[el > 0], ke[el > 0] / el[el > 0]) and r[0] == 0.0
    assert sim.loading.speed == base


def test_control_law():
    sim = Simulation(job(*ADAPTIVE, "loading.target_ratio=1e-3", "loading.min_speed=0.002",
                         "loading.max_speed=0.1"))
    load, base = sim.job.loading, sim.model.platen_speed
    assert sim.loading.speed == base
    sim.loading.control(sim.time, 1e-9, 1.0)  # during the ramp: no change
    assert sim.loading.speed == base
    sim.time = 2 * load.ramp_time
    sim.loading.control(sim.time, 1e-9, 1.0)  # R far below the target: bounded growth
    assert sim.loading.speed == base * load.speed_growth
    sim.loading.speed = base
    sim.loading.control(sim.time, 0.9e-3, 1.0)  # just below: sqrt(target / R)
    assert sim.loading.speed == pytest.approx(base * math.sqrt(1e-3 / 0.9e-3), rel=1e-15)
    sim.loading.speed = base
    sim.loading.control(sim.time, 1.0, 1.0)  # far above: cut
    assert sim.loading.speed == base * load.speed_cut
    for _ in range(20):
        sim.loading.control(sim.time, 1.0, 1.0)
    assert sim.loading.speed == 0.002  # min_speed
    for _ in range(100):
        sim.loading.control(sim.time, 0.0, 1.0)
    assert sim.loading.speed == 0.1  # max_speed
    sim.loading.control(sim.time, 1.0, 0.0)  # no elastic energy: no ratio, no change
    assert sim.loading.speed == 0.1


def test_default_bounds():
    sim = Simulation(job(*ADAPTIVE))
    base = sim.model.platen_speed
    assert sim.loading.bounds() == (base, 20.0 * base)


def test_adaptive_speeds_up_below_the_target():
    sim = Simulation(job(*ADAPTIVE, "loading.target_ratio=0.05", "solver.max_steps=1000"))
    sim.run()
    v = hist(sim, "platen_speed")
    base = sim.model.platen_speed
    assert v.max() > 2 * base
    assert np.all(np.diff(v) >= 0)  # R stays below 0.05 in the elastic range: only growth


def test_adaptive_slows_down_above_the_target():
    sim = Simulation(job(*ADAPTIVE, "loading.target_ratio=1e-7", "loading.min_speed=0.001",
                         "solver.max_steps=1000"))
    sim.run()
    t, v, r = hist(sim, "time"), hist(sim, "platen_speed"), hist(sim, "kinetic_ratio")
    after = t > sim.job.loading.ramp_time
    assert np.all(r[after] > 1e-7)
    assert v[-1] == 0.001 and np.all(np.diff(v[after]) <= 0)


def test_displacement_continuous():
    """The platens' levels are integrated from the velocity: per step, the displacement grows by
    dt times the speed in effect, and changes of that increment happen at control steps only."""
    sim = Simulation(job(*ADAPTIVE, "loading.target_ratio=0.02", "loading.control_every=40"))
    dt, pl = sim.model.dt, sim.model.platens
    disp, speed = [pl.displacement], []
    for _ in range(800):
        sim.step()
        disp.append(pl.displacement)
        speed.append(pl.velocity[0] - pl.velocity[1])
        if sim.step_count % 40 == 0:
            sim.loading.control(sim.time, *control_energies(sim))
    inc = np.diff(disp)  # (differences of levels near 0.18 m: round-off about 1e-8 of an increment)
    assert np.allclose(inc, dt * np.array(speed), rtol=1e-6, atol=0)
    steps = np.arange(1, 801)
    ramp_steps = sim.job.loading.ramp_time / dt
    jumps = np.abs(np.diff(inc))
    late = steps[1:] > ramp_steps + 2  # past the step in which the ramp ends
    control = (steps[1:] - 1) % 40 == 0  # the first step after a speed update
    assert np.max(jumps[late & ~control]) < 1e-6 * np.max(inc)
    dv = np.abs(np.diff(speed))
    assert np.all(dv[late & ~control] == 0) and np.max(dv[late & control]) > 0  # the speed did change
    load = sim.job.loading
    bound = max(load.speed_growth - 1, 1 - load.speed_cut) * np.array(speed[:-1])  # of the speed before
    assert np.all(dv[late & control] <= bound[late & control] * (1 + 1e-12))


def test_restart_is_exact(tmp_path):
    """Uninterrupted against stopped at step 500, checkpointed, restored and continued."""
    over = ADAPTIVE + ["loading.target_ratio=0.02", "output.checkpoint_every=0"]
    full = Simulation(job(*over, "solver.max_steps=1000"))
    full.run()
    first = Simulation(job(*over, "solver.max_steps=500"))
    first.run()
    assert first.loading.speed != first.model.platen_speed  # the controller has acted
    path = str(tmp_path / "checkpoint.h5")
    write_checkpoint(first.snapshot(), path)
    ck = read_checkpoint(path)
    assert ck["attrs"]["control_speed"] == first.loading.speed
    second = Simulation(job(*over, "solver.max_steps=1000"), checkpoint=path)
    assert second.loading.speed == first.loading.speed
    second.run()
    assert second.state_sha256() == full.state_sha256()
    for key in full.record.fields:
        assert np.array_equal(hist(second, key), hist(full, key)), key


def test_checkpoints_of_another_format_or_without_control_are_refused(tmp_path):
    """Checkpoints written before format 3 (which has every scalar, control_speed among them)
    are refused with a clear error, not restored with defaults."""
    import h5py
    sim = Simulation(job("solver.max_steps=300"))
    sim.run()
    path = str(tmp_path / "checkpoint.h5")
    write_checkpoint(sim.snapshot(), path)
    head = read_header(path)
    with h5py.File(path, "r+") as h5:  # without the attribute, and a header digest that matches that
        del h5.attrs["control_speed"]
        small = {f"{g}/{k}": v for g in ("platens", "history", "events", "digests") for k, v in head[g].items()}
        h5.attrs["header_sha256"] = header_sha256(dict(h5.attrs), small)
    with pytest.raises(InputError, match="checkpoint: no control_speed"):
        Simulation(job("solver.max_steps=300"), checkpoint=path)
    with h5py.File(path, "r+") as h5:
        h5.attrs["format"] = 2
    with pytest.raises(InputError, match=rf"checkpoint.h5: format 2, this pdem reads format {FORMAT}"):
        read_checkpoint(path)


def test_validation():
    with pytest.raises(InputError, match="control = 'adaptive'.*test = 'none'"):
        default_job(ADAPTIVE + ["loading.test='none'"])
    with pytest.raises(InputError, match="min_speed = 1: above max_speed"):
        default_job(["loading.min_speed=1.0", "loading.max_speed=0.5"])
    with pytest.raises(InputError, match="speed_cut"):
        default_job(["loading.speed_cut=1.5"])


def test_wall_time_checkpoints_by_default():
    """output.checkpoint_minutes defaults to 30: a run killed outright resumes from at most
    that far back; with a tiny value a short run checkpoints on the way, with 0 it does not."""
    assert default_job().output.checkpoint_minutes == 30.0
    counts = []
    for minutes in (1e-4, 0.0):
        sim = Simulation(job("solver.max_steps=600", f"output.checkpoint_minutes={minutes}"))
        steps = []
        sim.checkpointer = lambda snap: steps.append(snap.step)
        sim.run()
        counts.append(steps)
    assert len(counts[0]) >= 2 and counts[0] == sorted(counts[0]) and counts[1] == []
