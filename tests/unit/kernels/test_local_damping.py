"""Local non-viscous damping (solver.damping = "local"): each force and moment component of a free
block is reduced by lambda |F| sign(v), whatever the specimen's size; its work is the damping
energy, so the energy balance still closes."""

import os

import numpy as np
import pytest

from pdem.config import default_job, load_job
from pdem.state.model import build_model
from pdem.run.simulation import Simulation
from pdem.specimen.assembly import Assembly

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
LAMBDA = 0.7


def one_block(*overrides):
    sq = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    asm = Assembly.from_polygons([sq], np.zeros((0, 2), dtype=np.int64), np.zeros((0, 2, 2)))
    job = default_job(overrides=('loading.test="none"', 'solver.damping="local"', "solver.time_step=1e-3",
                                 "contact.a1=0", "contact.a2=0")
                      + overrides)
    return Simulation(job, assembly=asm)


def test_the_damping_of_the_size_series_does_not_depend_on_the_height():
    auto, local = [], []
    for h in ("050", "200"):
        path = os.path.join(ROOT, "jobs", f"paper-size-h{h}.toml")
        auto.append(build_model(load_job(path)).alpha)
        m = build_model(load_job(path, ['solver.damping="local"']))
        local.append((m.alpha, m.local_damping))
    assert auto[0] == pytest.approx(4.0 * auto[1], rel=1e-12)  # 'auto' scales with 1 / height
    assert local[0] == local[1] == (0.0, LAMBDA)


def test_a_free_block_under_a_constant_force_accelerates_at_one_minus_lambda_g():
    """Falling from rest: the first half step is undamped (sign(0) = 0), every later step gains
    (1 - lambda) g dt; thrown upwards it decelerates at (1 + lambda) g. There is no terminal
    velocity: local damping scales the unbalanced force, not the speed."""
    g, dt, n = 9.81, 1e-3, 200
    sim = one_block(f"solver.gravity=[0.0, {-g}]")
    for _ in range(n):
        sim.step()
    v = sim.model.blocks.velocity[0, 1]
    assert v == pytest.approx(-(0.5 * g * dt + (n - 1) * (1 - LAMBDA) * g * dt), rel=1e-12)
    assert sim.model.blocks.velocity[0, 0] == 0.0 and sim.model.blocks.angular_velocity[0] == 0.0
    up = one_block(f"solver.gravity=[0.0, {-g}]")
    up.model.blocks.velocity[0] = [0.0, 1.0]
    for _ in range(10):
        up.step()
    assert up.model.blocks.velocity[0, 1] == pytest.approx(1.0 - (0.5 + 9) * (1 + LAMBDA) * g * dt, rel=1e-12)
    # what gravity put in is kinetic energy plus damping loss
    s = sim.sample()
    assert s["damping_energy"] > 0
    assert s["gravity_work"] == pytest.approx(s["kinetic_energy"] + s["damping_energy"], rel=1e-12)


def test_energy_balance_of_a_compression_with_local_damping():
    job = default_job(["specimen.n_blocks=120", "specimen.width=0.06", "specimen.height=0.12",
                       'solver.damping="local"', "loading.max_strain=0.0004", "loading.stop_fraction=0"])
    sim = Simulation(job)
    assert sim.model.alpha == 0.0 and sim.model.local_damping == LAMBDA
    h = sim.run()
    assert h["damping_energy"][-1] > 0
    # as with 'auto': ~1e-3 while the platens' ramp starts, falling below 1e-4
    assert max(abs(e) for e in h["energy_error"]) < 2e-3 and abs(h["energy_error"][-1]) < 1e-4
    assert h["stress"][-1] > 1e6


def test_auto_damping_has_no_local_part():
    m = build_model(default_job(["specimen.n_blocks=40", "specimen.width=0.04", "specimen.height=0.08"]))
    assert m.alpha > 0 and m.local_damping == 0.0
