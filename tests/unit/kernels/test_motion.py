"""Motion: central-difference integration, damping, energy accounts, stable time step, gravity."""

import math

import numpy as np
import pytest

from pdem.config import default_job
from pdem.errors import InputError
from pdem.run.simulation import Simulation
from pdem.specimen.assembly import Assembly

N_SPRINGS = 4
# no contact stiffness: the bonds alone set the stable time step of a bonded pair
SPRINGS_ONLY = ("contact.a1=0", "contact.a2=0")


def _omega_pair(sim):
    """Axial angular frequency of the free pair: sqrt(N kn / m_red)."""
    m = sim.model.blocks.mass
    m_red = m[0] * m[1] / (m[0] + m[1])
    return math.sqrt(sim.nsp * sim.model.ifaces.kn[0] / m_red)


def _zero_crossing_times(t, x):
    s = np.sign(x)
    z = np.nonzero(s[1:] != s[:-1])[0]
    return t[z] - x[z] * (t[z + 1] - t[z]) / (x[z + 1] - x[z])


def test_undamped_pair_oscillates_at_its_period_and_keeps_its_energy(pair_sim, shapes):
    probe = pair_sim(*SPRINGS_ONLY)
    omega = _omega_pair(probe)
    period = 2.0 * math.pi / omega
    steps_per_period = 5000
    sim = pair_sim(*SPRINGS_ONLY, f"solver.time_step={period / steps_per_period!r}")
    amp = 1e-5  # amplitude of the gap [m]; springs stay far below their strength
    v0 = 0.5 * amp * omega
    n = sim.model.ifaces.tangent[0][::-1] * [-1, 1]  # (-t_y, t_x)
    shapes.set_state(sim, velocity=np.array([-v0 * n, v0 * n]))
    e0 = 0.5 * sim.model.blocks.mass.sum() * v0 * v0
    gaps, times, energy = [], [], []
    for i in range(3 * steps_per_period):
        sim.step()
        b = sim.model.blocks
        gaps.append(np.dot(b.position[1] - b.position[0], n) - 1.0)
        times.append(sim.time)
        if i % 25 == 0:
            s = sim.sample()
            energy.append(s["kinetic_energy"] + s["elastic_energy"])
            assert s["damping_energy"] == 0.0 and s["fracture_energy"] == 0.0
    gaps = np.array(gaps)
    energy = np.array(energy)
    assert np.abs(energy / e0 - 1.0).max() < 1e-3
    assert gaps.max() == pytest.approx(amp, rel=1e-3)
    assert -gaps.min() == pytest.approx(amp, rel=1e-3)
    zc = _zero_crossing_times(np.array(times), gaps)
    assert len(zc) >= 5
    measured = np.mean(np.diff(zc[::2]))
    assert measured == pytest.approx(period, rel=0.02)
    assert measured == pytest.approx(period, rel=1e-4)  # the scheme is far better than 2 %
    # symmetric motion: no rotation, no drift of the centre of mass
    assert np.abs(sim.model.blocks.angle).max() < 1e-12
    assert np.abs(sim.model.blocks.velocity.sum(axis=0)).max() < 1e-12 * v0


def test_damping_takes_what_the_pair_loses(pair_sim, shapes):
    probe = pair_sim(*SPRINGS_ONLY)
    omega = _omega_pair(probe)
    period = 2.0 * math.pi / omega
    alpha = 0.3 * omega
    sim = pair_sim(*SPRINGS_ONLY, f"solver.time_step={period / 4000!r}", f"solver.damping={alpha!r}")
    assert sim.model.alpha == alpha
    v0 = 0.5 * 1e-5 * omega
    shapes.set_state(sim, velocity=np.array([[-v0, 0.0], [v0, 0.0]]))
    e0 = 0.5 * sim.model.blocks.mass.sum() * v0 * v0
    ke, t = [], []
    for i in range(3 * 4000):
        sim.step()
        if i % 10 == 0:
            s = sim.sample()
            total = s["kinetic_energy"] + s["elastic_energy"] + s["damping_energy"]
            assert total == pytest.approx(e0, rel=2e-3)
            ke.append(s["kinetic_energy"])
            t.append(sim.time)
    ke, t = np.array(ke), np.array(t)
    assert s["damping_energy"] > 0.9 * e0
    # mass-proportional damping: the energy envelope decays as exp(-alpha t)
    first = ke[t < period].max()
    last = ke[(t > 2 * period) & (t < 3 * period)].max()
    assert last / first == pytest.approx(math.exp(-alpha * 2 * period), rel=0.1)


@pytest.mark.parametrize("damping", [0.0, 3000.0])
def test_hanging_block_energy_balance(pair_sim, damping):
    """A fixed, B hanging from the bond under a body force along the normal: the work of
    gravity is kinetic + elastic + damping energy, and the balance is what energy_error says."""
    g = 1000.0
    probe = pair_sim(*SPRINGS_ONLY, fixed=[1, 0])
    m, kn = probe.model.blocks.mass[1], probe.model.ifaces.kn[0]
    omega = math.sqrt(N_SPRINGS * kn / m)
    steps = 5000
    sim = pair_sim(*SPRINGS_ONLY, f"solver.time_step={2 * math.pi / omega / steps!r}",
                   f"solver.damping={damping}", f"solver.gravity=[{g}, 0.0]", fixed=[1, 0])
    static = m * g / (N_SPRINGS * kn)
    xs = []
    w_max = 0.0
    for i in range(4 * steps):
        sim.step()
        xs.append(sim.model.blocks.position[1, 0] - 1.5)
        if i % 50 == 0 and i >= steps // 10:  # past the start-up (the first half step)
            s = sim.sample()
            balance = s["gravity_work"] - s["kinetic_energy"] - s["elastic_energy"] - s["damping_energy"]
            w_max = max(w_max, s["gravity_work"])
            assert abs(balance) < 1e-3 * w_max  # the oscillation brings the work back near 0
            assert s["energy_error"] == pytest.approx(balance / s["gravity_work"], rel=1e-6, abs=1e-12)
    xs = np.array(xs)
    # block A is held: it does not move at all
    b = sim.model.blocks
    assert np.array_equal(b.position[0], [0.5, 0.5]) and b.angle[0] == 0.0
    assert np.all(b.velocity[0] == 0.0) and b.angular_velocity[0] == 0.0
    if damping == 0.0:
        # oscillation between 0 and twice the static stretch
        assert xs.max() == pytest.approx(2 * static, rel=2e-3)
        assert xs.min() == pytest.approx(0.0, abs=2e-3 * static)
    else:
        # at rest on the static stretch, with half the work stored and half damped out
        assert xs[-1] == pytest.approx(static, rel=1e-2)
        assert s["elastic_energy"] == pytest.approx(0.5 * s["gravity_work"], rel=2e-2)
        assert s["damping_energy"] == pytest.approx(0.5 * s["gravity_work"], rel=2e-2)


# ----------------------------------------------------------------------------- time step

def _stiffness(sim, iface_eval, h):
    b = sim.model.blocks
    f = sim.model.ifaces
    n = b.n
    pos0, ang0 = b.position.copy(), b.angle.copy()

    def forces(pos, ang):
        o = iface_eval(sim, position=pos, angle=ang)
        fv = np.zeros((n, 3))
        np.add.at(fv[:, 0], f.ia, -o["force"][:, 0])
        np.add.at(fv[:, 1], f.ia, -o["force"][:, 1])
        np.add.at(fv[:, 2], f.ia, o["torque_a"])
        np.add.at(fv[:, 0], f.ib, o["force"][:, 0])
        np.add.at(fv[:, 1], f.ib, o["force"][:, 1])
        np.add.at(fv[:, 2], f.ib, o["torque_b"])
        assert np.all(o["failed"] == 0)
        return fv.ravel()

    kmat = np.zeros((3 * n, 3 * n))
    for j in range(3 * n):
        i, d = divmod(j, 3)
        cols = []
        for sgn in (1.0, -1.0):
            pos, ang = pos0.copy(), ang0.copy()
            if d < 2:
                pos[i, d] += sgn * h
            else:
                ang[i] += sgn * h / b.radius[i]
            cols.append(forces(pos, ang))
        kmat[:, j] = -(cols[0] - cols[1]) / (2 * h if d < 2 else 2 * h / b.radius[i])
    mass = np.repeat(b.mass, 3)
    mass[2::3] = b.inertia
    return kmat, mass


def _omega_max(kmat, mass):
    s = 1.0 / np.sqrt(mass)
    a = s[:, None] * kmat * s[None, :]
    assert np.abs(a - a.T).max() < 1e-5 * np.abs(a).max()  # the linearised bonds are symmetric
    lam = np.linalg.eigvalsh(0.5 * (a + a.T))
    assert lam.min() > -1e-6 * lam.max()
    return math.sqrt(lam.max())


@pytest.mark.parametrize("extra", [(), ("material.poisson_ratio=0.0",), ("material.springs_per_interface=1",)])
def test_critical_step_of_a_pair(pair_sim, iface_eval, extra):
    sim = pair_sim(*SPRINGS_ONLY, *extra)
    kmat, mass = _stiffness(sim, iface_eval, 1e-9)
    # the axial mode is one of the eigenvalues
    omega_max = _omega_max(kmat, mass)
    assert omega_max >= _omega_pair(sim) * (1 - 1e-6)
    exact = 2.0 / omega_max
    assert sim.model.dt_critical <= exact
    assert sim.model.dt_critical > 0.1 * exact
    assert sim.model.dt == pytest.approx(sim.job.solver.safety_factor * sim.model.dt_critical, rel=1e-14)


@pytest.mark.parametrize("tess,seeding", [("voronoi", "poisson-disk"), ("delaunay-dual", "poisson-disk"),
                                          ("voronoi", "uniform")])
def test_critical_step_of_a_specimen(iface_eval, tess, seeding):
    job = default_job(overrides=['loading.test="none"', "specimen.n_blocks=60", *SPRINGS_ONLY,
                                 f'specimen.tessellation="{tess}"', f'specimen.seeding="{seeding}"'])
    sim = Simulation(job)
    kmat, mass = _stiffness(sim, iface_eval, 1e-9)
    exact = 2.0 / _omega_max(kmat, mass)
    assert sim.model.dt_critical <= exact
    assert sim.model.dt_critical > 0.1 * exact


def test_contact_stiffness_only_lowers_the_step(pair_sim):
    a = pair_sim(*SPRINGS_ONLY)
    b = pair_sim()
    assert b.model.dt_critical < a.model.dt_critical


def test_time_step_above_the_limit_is_refused(pair_sim):
    dt_crit = pair_sim(*SPRINGS_ONLY).model.dt_critical
    sim = pair_sim(*SPRINGS_ONLY, f"solver.time_step={0.99 * dt_crit!r}")
    assert sim.model.dt == 0.99 * dt_crit
    with pytest.raises(InputError) as err:
        pair_sim(*SPRINGS_ONLY, f"solver.time_step={1.01 * dt_crit!r}")
    assert "time_step" in str(err.value)


def test_run_at_the_critical_step_stays_bounded(pair_sim, shapes):
    sim = pair_sim(*SPRINGS_ONLY, "solver.safety_factor=1.0")
    rng = np.random.default_rng(0)
    b = sim.model.blocks
    shapes.set_state(sim, position=b.position + 1e-7 * rng.standard_normal((2, 2)),
                     angle=1e-7 * rng.standard_normal(2))
    energy = []
    for i in range(3000):
        sim.step()
        if i % 3 == 0:
            s = sim.sample()
            energy.append(s["kinetic_energy"] + s["elastic_energy"])
    energy = np.array(energy)
    # a stable leapfrog orbit: the sampled energy wobbles but does not grow
    assert energy[-100:].max() < 1.2 * energy[:100].max()


@pytest.mark.parametrize("test,length", [("compression", 0.30), ("none", 0.30)])
def test_auto_damping_from_the_lowest_axial_mode(test, length):
    from pdem.state.model import build_model
    job = default_job(overrides=[f'loading.test="{test}"', "specimen.n_blocks=40", "solver.damping_ratio=0.2"])
    m = build_model(job)
    mat = job.material
    c = math.sqrt(mat.young_modulus / mat.density)
    assert m.alpha == pytest.approx(2.0 * 0.2 * math.pi * c / (2.0 * length), rel=1e-13)


# ----------------------------------------------------------------------------- gravity

def _single_block_sim(*overrides):
    poly = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    asm = Assembly.from_polygons([poly], np.zeros((0, 2), dtype=np.int64), np.zeros((0, 2, 2)),
                                 bounds=(-0.5, -0.5, 0.5, 0.5))
    job = default_job(overrides=['loading.test="none"', "solver.damping=0", *overrides])
    return Simulation(job, assembly=asm)


G = (0.3, -9.81)


def _fall(steps=1000):
    sim = _single_block_sim(f"solver.gravity=[{G[0]}, {G[1]}]")
    dt = sim.model.dt
    xs = [sim.model.blocks.position[0].copy()]
    vs = []
    for _ in range(steps):
        sim.step()
        xs.append(sim.model.blocks.position[0].copy())
        vs.append(sim.model.blocks.velocity[0].copy())
    return sim, dt, np.array(xs), np.array(vs)


def test_free_block_accelerates_at_g():
    sim, dt, xs, vs = _fall()
    # every step changes the velocity by g dt, and the position's second difference is g dt^2
    assert np.diff(vs, axis=0) == pytest.approx(np.tile(np.array(G) * dt, (len(vs) - 1, 1)), rel=1e-9)
    acc = np.diff(xs, 2, axis=0) / dt ** 2
    assert acc[10:] == pytest.approx(np.tile(G, (len(acc) - 10, 1)), rel=1e-6)
    assert sim.model.blocks.angle[0] == 0.0 and sim.model.blocks.angular_velocity[0] == 0.0
    s = sim.sample()
    # no forces but gravity: its work is the kinetic energy
    assert s["gravity_work"] == pytest.approx(s["kinetic_energy"], rel=1e-9)


def test_free_fall_distance():
    sim, dt, xs, vs = _fall()
    t = sim.time
    assert xs[-1] == pytest.approx(0.5 * np.array(G) * t * t, rel=1e-6, abs=0)


def test_damping_law_of_a_free_spinning_block():
    """C = alpha M and D = alpha I: each step scales v and omega by (1 - alpha dt/2) / (1 + alpha dt/2)
    (the first, a half step from v(0) to v(dt/2), by (1 - alpha dt/4) / (1 + alpha dt/4)), and the
    damping energy is exactly what the block loses."""
    alpha = 2.0e4
    sim = _single_block_sim(f"solver.damping={alpha}")
    b = sim.model.blocks
    b.velocity[0] = [0.3, -0.4]
    b.angular_velocity[0] = 2.0
    ke0 = 0.5 * (b.mass[0] * 0.25 + b.inertia[0] * 4.0)
    dt = sim.model.dt
    r = (1.0 - 0.5 * alpha * dt) / (1.0 + 0.5 * alpha * dt)
    r_half = (1.0 - 0.25 * alpha * dt) / (1.0 + 0.25 * alpha * dt)
    n = 500
    for _ in range(n):
        sim.step()
    decay = r_half * r ** (n - 1)
    assert b.velocity[0] == pytest.approx(np.array([0.3, -0.4]) * decay, rel=1e-10)
    assert b.angular_velocity[0] == pytest.approx(2.0 * decay, rel=1e-10)
    assert decay < 0.9  # the test sees the damping
    s = sim.sample()
    assert s["kinetic_energy"] + s["damping_energy"] == pytest.approx(ke0, rel=1e-12)
    assert s["kinetic_energy"] == pytest.approx(ke0 * decay ** 2, rel=1e-10)


def test_model_without_any_stiffness_takes_an_explicit_step():
    sim = _single_block_sim("contact.a1=0", "contact.a2=0", "solver.time_step=1e-4")
    assert sim.model.dt == 1e-4


def test_fixed_block_does_not_move(pair_sim):
    sim = pair_sim(f"solver.gravity=[{G[0]}, {G[1]}]", bonded=False, fixed=[0, 1])
    b = sim.model.blocks
    p0 = b.position.copy()
    for _ in range(200):
        sim.step()
    assert np.array_equal(b.position[1], p0[1]) and b.angle[1] == 0.0
    assert np.all(b.velocity[1] == 0.0)
    assert b.position[0, 1] < p0[0, 1]  # the free one falls


def test_tallies_are_bookkeeping_only():
    """A step without tallies (what `run` takes between samples) moves the blocks exactly as a
    step with them; sampling a state whose step filled no tally is refused, not silently wrong."""
    over = ["specimen.n_blocks=120", "specimen.width=0.06", "specimen.height=0.12", "loading.platens='frictional'"]
    a, b = Simulation(default_job(over)), Simulation(default_job(over))
    for i in range(400):
        a.step()
        b.step(tally=(i % 7 == 6))
    assert a.state_sha256() == b.state_sha256()
    assert np.array_equal(a.model.blocks.platen_work, b.model.blocks.platen_work)
    assert np.array_equal(a.model.blocks.contact_work, b.model.blocks.contact_work)
    a.step()
    b.step(tally=False)
    assert b.force is None and b.pair_energy is None
    with pytest.raises(RuntimeError, match="tally=False"):
        b.sample()
    a.step()
    b.step()
    assert a.sample() == b.sample() and a.sample()["stress"] > 0
