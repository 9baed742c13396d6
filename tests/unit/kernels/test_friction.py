"""Friction that sticks: contact.friction_model = "spring" (an incremental tangential spring capped
at mu Fn, Cundall-Strack) against "velocity" (Eq. 9, zero at rest).

The set-up: a half-unit square resting on a fixed unit square (no bond), under gravity tilted
by theta, so that the slope's pull m g sin(theta) is below or above mu m g cos(theta)."""

import math

import numpy as np
import pytest

from pdem.config import default_job
from pdem.run.simulation import Simulation
from pdem.specimen.assembly import Assembly

G = 9.81
MU = 0.3
# a linear contact law (a2 = 0) keeps the stable step long enough for long runs
LINEAR = ("contact.a2=0", f"contact.friction={MU}")


def square(x0, y0, side):
    return np.array([[x0, y0], [x0 + side, y0], [x0 + side, y0 + side], [x0, y0 + side]], dtype=float)


def incline(model, theta_deg, *overrides):
    """The block on its base at its equilibrium overlap, at rest; gravity tilted by theta."""
    th = math.radians(theta_deg)
    c = default_job().contact
    # equilibrium overlap depth of the linear law: t a1 (0.5 d) / l0 = m g cos(theta)
    m = default_job().material.density * 0.25
    depth = m * G * math.cos(th) * c.reference_length / (c.a1 * 0.5)
    polys = [square(0.0, 0.0, 1.0), square(0.25, 1.0 - depth, 0.5)]
    allv = np.vstack(polys)
    asm = Assembly.from_polygons(polys, np.zeros((0, 2), dtype=np.int64), np.zeros((0, 2, 2)),
                                 bounds=(*allv.min(axis=0), *allv.max(axis=0)), fixed=np.array([1, 0], np.int8))
    job = default_job(overrides=('loading.test="none"', f'contact.friction_model="{model}"',
                                 f"solver.gravity=[{G * math.sin(th)!r}, {-G * math.cos(th)!r}]") + LINEAR + overrides)
    return Simulation(job, assembly=asm)


def run(sim, steps):
    for _ in range(steps):
        sim.step(tally=False)


@pytest.mark.parametrize("model", ["spring", "velocity"])
def test_a_block_below_the_friction_angle(model):
    """tan(theta) = 0.18 < mu: with the spring the block stays put (after its elastic settling), to
    1e-9 m over 10^5 steps; with Eq. 9 it creeps down the slope."""
    sim = incline(model, 10.0, "solver.damping=2000")
    run(sim, 2000)  # the tangential spring loads and the vibrations die out
    x0 = sim.model.blocks.position[1].copy()
    steps = 100_000 if model == "spring" else 20_000  # Eq. 9's creep shows well before
    run(sim, steps)
    drift = np.hypot(*(sim.model.blocks.position[1] - x0))
    t = steps * sim.model.dt
    if model == "spring":
        assert drift < 1e-9
        c = sim.contacts
        # the spring carries the slope's pull: kt ut = m g sin(theta)
        m = sim.model.blocks.mass[1]
        assert sim.contacts.n == 1 and c.ut[0, 0] != 0.0
        assert abs(c.force[0, 0]) == pytest.approx(m * G * math.sin(math.radians(10.0)), rel=1e-6)
    else:
        assert drift > 1e3 * 1e-9  # micrometres: creep, at about this mean speed
        assert drift / t > 1e-5


@pytest.mark.parametrize("model", ["spring", "velocity"])
def test_a_block_above_the_friction_angle_slides_at_g_sin_minus_mu_cos(model):
    theta = 30.0
    sim = incline(model, theta, "solver.damping=0")
    run(sim, 500)
    v0, t0 = sim.model.blocks.velocity[1, 0], sim.time
    run(sim, 4000)
    a = (sim.model.blocks.velocity[1, 0] - v0) / (sim.time - t0)
    th = math.radians(theta)
    assert a == pytest.approx(G * (math.sin(th) - MU * math.cos(th)), rel=2e-3)


def test_spring_action_equals_reaction_and_rigid_motion_makes_no_tangential_force():
    """Two overlapping free blocks turning and moving together as one rigid body: the tangential
    spring stays unloaded (its displacement is round-off), the pair forces on the two blocks are
    equal and opposite, and their moments balance about any point."""
    polys = [square(0.0, 0.0, 1.0), square(0.25, 0.999, 0.5)]
    allv = np.vstack(polys)
    asm = Assembly.from_polygons(polys, np.zeros((0, 2), dtype=np.int64), np.zeros((0, 2, 2)),
                                 bounds=(*allv.min(axis=0), *allv.max(axis=0)))
    job = default_job(overrides=('loading.test="none"', 'contact.friction_model="spring"', "solver.damping=0",
                                 "solver.time_step=1e-9"))
    sim = Simulation(job, assembly=asm)
    b = sim.model.blocks
    omega, vel, about = 3.0, np.array([0.4, -0.2]), np.array([0.3, 0.7])
    r = b.position - about
    b.velocity[:] = vel + omega * np.column_stack([-r[:, 1], r[:, 0]])
    b.angular_velocity[:] = omega
    fn = None
    sim.step()
    # the velocities are those of a rigid motion: no relative sliding at the contact point, to round-off
    # (after a few steps they are not exactly: the free blocks keep their velocities while they turn)
    assert sim.n_touch == 1 and abs(sim.contacts.ut[0, 0]) < 1e-22
    for _ in range(50):
        x = b.position.copy()  # where the forces act
        sim.step()
        f, tq = sim.force, sim.torque
        assert f[0] == pytest.approx(-f[1], rel=0, abs=1e-12 * np.abs(f).max())
        moment = tq.sum() + (x[:, 0] * f[:, 1] - x[:, 1] * f[:, 0]).sum()
        assert abs(moment) < 1e-11 * np.abs(f).max()
        fn = np.abs(f).max()
    assert fn > 0
    # a relative sliding velocity of 1 m/s loads it by 1 m/s x dt per step
    u0 = sim.contacts.ut[0, 0]
    b.velocity[1] += [1.0, 0.0]
    sim.step()
    assert abs(sim.contacts.ut[0, 0] - u0) == pytest.approx(1e-9, rel=1e-3)


def test_platen_spring_sticks_and_then_slides():
    """A block pressed into the bottom platen and pushed sideways: first the spring's force -kt vx dt
    with kt = ratio dFn/d(delta), then, as the displacement grows, the cap mu Fn."""
    asm = Assembly.from_polygons([square(0.0, 0.0, 1.0)], np.zeros((0, 2), dtype=np.int64), np.zeros((0, 2, 2)))
    job = default_job(overrides=["solver.damping=0", 'loading.platens="frictional"', "loading.platen_friction=0.4",
                                 'contact.friction_model="spring"', "solver.time_step=1e-12"])
    sim = Simulation(job, assembly=asm)
    dep = 0.01
    sim.model.platens.level[:] = [dep, 2.0]
    sim.model.blocks.velocity[0] = [0.5, 0.0]
    sim.step()
    c, t = job.contact, job.specimen.thickness
    fn = t * (c.a1 * dep / c.reference_length + c.a2 * dep * dep / c.reference_length ** 3)
    kt = c.tangential_stiffness_ratio * t * (c.a1 / c.reference_length + 2 * c.a2 * dep / c.reference_length ** 3)
    ut = 0.5 * 1e-12
    assert sim.model.blocks.platen_ut[0, 0] == pytest.approx(ut, rel=1e-9)
    assert sim.plat_force[0, :2] == pytest.approx([-kt * ut, fn], rel=1e-9)
    sim.model.blocks.platen_ut[0, 0] = 1.0  # far beyond the cap: sliding
    sim.step()
    assert sim.plat_force[0, 0] == pytest.approx(-0.4 * fn, rel=1e-6)
    assert sim.model.blocks.platen_ut[0, 0] * kt == pytest.approx(0.4 * fn, rel=1e-6)


def test_the_spring_state_survives_a_candidate_rebuild():
    sim = incline("spring", 10.0, "solver.damping=2000")
    run(sim, 300)
    ut = sim.contacts.ut.copy()
    assert ut[0] != 0.0
    sim.rebuild_candidates()
    assert np.array_equal(sim.contacts.ut, ut)
