"""Exact solutions: small problems whose answer is derived by hand from the paper's laws.

Each test states its derivation in its docstring, from the equations of Lee, Rhie & Kim
(2003) as pdem reads them (docs/model.md): Eq. 1 (spring stiffness), Eq. 2 (interface
force = sum of the spring forces), Eq. 3 (Mohr-Coulomb with a tension cut-off, per
spring), Eqs. 11-12 (loading/unloading contact law), Eq. 13 with Eqs. 5-9 (contact
friction), Eqs. 14-15 (equations of motion, central differences).

The workhorse is conftest's pair of unit squares A = [0,1]^2, B = [1,2] x [0,1], t = 1,
with aggregate fraction f: the cores are the squares scaled by s = sqrt(f), so (see
test_interfaces) the paste rectangle has length L = 1 - s and width W = (1 + s) / 2, its
centre is (1, 1/2) and the interface normal is n = (1, 0) (A to B).
"""

import math

import numpy as np
import pytest

from pdem import api
from pdem.config import default_job
from pdem.run.simulation import Simulation
from pdem.specimen.assembly import Assembly

# a free assembly: no platens, no damping (as conftest's pair_sim)
FREE = ('loading.test="none"', "solver.damping=0")

ALL4 = (1 << 4) - 1


def _paste(job):
    """(L, W, t, N) of the two-square interface, by hand."""
    s = math.sqrt(job.specimen.aggregate_fraction)
    return 1.0 - s, 0.5 * (1.0 + s), job.specimen.thickness, job.material.springs_per_interface


def _moduli(job):
    e, nu = job.material.young_modulus, job.material.poisson_ratio
    return e, e / (2.0 * (1.0 + nu))


def _frame(sim):
    t = sim.model.ifaces.tangent[0]
    return np.array([-t[1], t[0]]), t


# ----------------------------------------------------------------------------- bonded pair

def test_pair_in_tension_stiffness_and_strength_from_the_material_constants(pair_sim, iface_eval):
    """Pure tension: B moved by delta along n, no rotation.

    Eq. 1: each of the N springs has kn = E W t / (L N); all stretch by delta, so by Eq. 2 the
    interface force is F = N kn delta = (E W t / L) delta: the stiffness of a paste bar of
    section W t and length L. Each spring carries sigma = kn delta / (W t / N) = E delta / L,
    the same for all, so the tension cut-off sigma = sigma_t (Eq. 3) is reached by all N at
    delta_t = sigma_t L / E, at the interface force F_t = sigma_t W t (cut-off x interface
    area); past it the interface is a tension crack and carries nothing.
    """
    sim = pair_sim()
    job = sim.job
    length, width, t, nsp = _paste(job)
    e, _ = _moduli(job)
    sig_t = job.material.tensile_strength
    n, _ = _frame(sim)
    assert n == pytest.approx([1.0, 0.0], abs=1e-15)
    stiffness = e * width * t / length
    delta_t = sig_t * length / e
    f_t = sig_t * width * t
    pos0 = sim.model.blocks.position.copy()
    for frac in (0.3, 1.0 - 1e-9):
        pos = pos0.copy()
        pos[1] += frac * delta_t * n
        out = iface_eval(sim, position=pos)
        assert out["failed"][0] == 0 and out["mode"][0] == 0
        # the force on B pulls it back, F = (E W t / L) delta
        assert -out["force"][0] @ n == pytest.approx(stiffness * frac * delta_t, rel=1e-9)
        assert -out["force"][0] @ n == pytest.approx(frac * f_t, rel=1e-9)
        assert abs(out["torque_b"][0]) < 1e-9 * f_t
    pos = pos0.copy()
    pos[1] += (1.0 + 1e-9) * delta_t * n
    out = iface_eval(sim, position=pos)
    assert out["failed"][0] == (1 << nsp) - 1 and out["mode"][0] == 2  # all N at once: a tension crack
    assert np.all(out["force"][0] == 0.0)
    # the elastic energy it had, F_t delta_t / 2, is booked as fracture energy
    assert out["fracture_energy"][0] == pytest.approx(0.5 * f_t * delta_t, rel=1e-8)


@pytest.mark.parametrize("load,breaks", [(0.99, False), (1.01, True)])
def test_pair_pulled_by_a_dead_load_breaks_at_the_tension_strength(pair_sim, load, breaks):
    """The same law through the time loop (Eqs. 14-15): A fixed, B pulled along n by a body
    force m g (gravity on B only, since A is held), critically damped (alpha = 2 omega with
    omega^2 = N kn / m, so the stretch rises monotonically, x(t) = x_s (1 - (1 + omega t)
    e^(-omega t)), to x_s = m g L / (E W t) without overshoot). The load passes through the
    rectangle's centre: pure tension. Below F_t = sigma_t W t the pair settles at x_s; above
    it all N springs reach the cut-off in the same step, the interface cracks in tension
    and its fracture energy is F_t delta_t / 2 (the stretch overshoots delta_t by at most
    one step's motion)."""
    probe = pair_sim("contact.a1=0", "contact.a2=0", fixed=[1, 0])
    job = probe.job
    length, width, t, nsp = _paste(job)
    e, _ = _moduli(job)
    m = probe.model.blocks.mass[1]
    stiffness = e * width * t / length
    assert nsp * probe.model.ifaces.kn[0] == pytest.approx(stiffness, rel=1e-12)
    omega = math.sqrt(float(stiffness / m))
    f_t = job.material.tensile_strength * width * t
    g = float(load * f_t / m)
    dt = 2.0 * math.pi / omega / 400.0
    sim = pair_sim("contact.a1=0", "contact.a2=0", f"solver.gravity=[{g!r}, 0.0]",
                   f"solver.damping={2.0 * omega!r}", f"solver.time_step={dt!r}", fixed=[1, 0])
    f = sim.model.ifaces
    x0 = sim.model.blocks.position[1, 0]
    stretch = []
    for _ in range(int(12.0 / omega / dt)):  # 12 / omega: settled to 1e-4
        sim.step()
        stretch.append(sim.model.blocks.position[1, 0] - x0)
        if f.failed[0]:
            break
    stretch = np.array(stretch)
    if breaks:
        assert f.failed[0] == ALL4 and f.interface_mode[0] == 2
        kinds = sim.events["kind"].tolist()
        assert kinds.count(0) == nsp and kinds.count(1) == 1
        assert len(set(sim.events["step"])) == 1  # one step: all springs and the crack
        delta_t = job.material.tensile_strength * length / e
        assert f.fracture_energy[0] == pytest.approx(0.5 * f_t * delta_t, rel=1e-2)
    else:
        assert f.failed[0] == 0
        assert np.all(np.diff(stretch) > -1e-9 * stretch[-1])  # monotonic: critically damped
        assert stretch[-1] == pytest.approx(load * f_t / stiffness, rel=1e-3)


@pytest.mark.parametrize("compression", [0.0, 0.5, 2.0])
def test_pair_in_shear_fails_by_mohr_coulomb(pair_sim, iface_eval, compression):
    """Shear, with or without a normal compression: B moved by -dn along n (compression
    F_n = (E W t / L) dn) and by ds along the shear direction, no rotation.

    Every spring has the same state, f_n = -F_n / N (tension positive) and
    f_s = ks ds, ks = G W t / (L N) (Eq. 1). Eq. 3 per spring, |f_s / (W t / N)| >=
    C + mu (-f_n) / (W t / N), summed over the N springs, makes the interface fail at the
    shear force F_s = C W t + mu F_n (Mohr-Coulomb with cohesion C W t and friction mu on
    the normal force), i.e. at ds_f = (C W t + mu F_n) L / (G W t). ``compression`` is F_n
    in units of C W t. Below it nothing fails; past it all N springs fail at once in shear,
    and the compression they carried is kept as F_res for the crack's contact (Eq. 11).
    """
    sim = pair_sim()
    job = sim.job
    length, width, t, _ = _paste(job)
    e, g = _moduli(job)
    coh, mu = job.material.cohesion, job.material.friction
    n, tan = _frame(sim)
    f_n = compression * coh * width * t
    dn = f_n * length / (e * width * t)
    f_s = coh * width * t + mu * f_n
    ds_f = f_s * length / (g * width * t)
    pos0 = sim.model.blocks.position.copy()
    for frac, broken in ((1.0 - 1e-9, False), (1.0 + 1e-9, True)):
        pos = pos0.copy()
        pos[1] += -dn * n + frac * ds_f * tan
        out = iface_eval(sim, position=pos)
        if not broken:
            assert out["failed"][0] == 0 and out["mode"][0] == 0
            fb = out["force"][0]
            # B is pushed back along n by F_n and held back along t by the shear force
            assert fb @ n == pytest.approx(f_n, rel=1e-9, abs=1e-9 * f_s)
            assert -fb @ tan == pytest.approx(frac * f_s, rel=1e-9)
        else:
            assert out["failed"][0] == ALL4 and out["mode"][0] == 3
            assert out["fres"][0] == pytest.approx(f_n, rel=1e-9, abs=1e-9 * f_s)
    # the strength grows with the compression exactly as mu F_n: without it, the same shear
    # breaks the bond whenever compression > 0
    if compression > 0.0:
        pos = pos0.copy()
        pos[1] += (1.0 - 1e-9) * ds_f * tan
        assert iface_eval(sim, position=pos)["mode"][0] == 3


@pytest.mark.parametrize("nsp", [2, 4, 8])
def test_pair_in_bending_stiffness_and_failure_moment(pair_sim, iface_eval, shapes, nsp):
    """Bending: B turned by theta about the rectangle's centre.

    Spring i sits at o_i = (i + 1/2 - N/2) W / N along the shear line and opens by
    2 o_i sin(theta/2) in the frame at the mean angle (its shear gap is exactly 0), so the
    moment is M = kn sin(theta) sum o_i^2, with sum o_i^2 = W^2 (N^2 - 1) / (12 N); with
    kn = E W t / (L N) (Eq. 1) the bending stiffness is M / theta -> E W^3 t (N^2 - 1) /
    (12 L N^2), which tends to the continuum beam's E W^3 t / (12 L) as N grows.
    The outer spring, o_max = (N - 1) W / (2 N), reaches the cut-off (Eq. 3) first, at
    kn 2 o_max sin(theta/2) = sigma_t W t / N; there M = sigma_t (W t / N) (sum o_i^2 / o_max)
    cos(theta/2) = sigma_t W^2 t (N + 1) / (6 N) cos(theta/2): for N = 4, 5/24 of sigma_t W^2 t
    (the elastic beam: 1/6). Past it exactly that one spring fails (the interface is damaged,
    not cracked), on the opening side: the one at +o_max for one sense of rotation, -o_max
    for the other.
    """
    sim = pair_sim(f"material.springs_per_interface={nsp}")
    job = sim.job
    length, width, t, _ = _paste(job)
    e, _ = _moduli(job)
    sig_t = job.material.tensile_strength
    f = sim.model.ifaces
    b = sim.model.blocks
    centre = b.position[0] + f.rho_a[0]
    assert centre == pytest.approx([1.0, 0.5], abs=1e-15)
    kn = e * width * t / (length * nsp)
    assert f.kn[0] == pytest.approx(kn, rel=1e-12)
    o_max = (nsp - 1) * width / (2 * nsp)
    theta_f = 2.0 * math.asin(sig_t * width * t / nsp / (2.0 * kn * o_max))
    m_f = sig_t * width ** 2 * t * (nsp + 1) / (6.0 * nsp) * math.cos(theta_f / 2)

    def turn(theta):
        pos = b.position.copy()
        pos[1] = shapes.rotate(pos[1], theta, centre)
        return iface_eval(sim, position=pos, angle=np.array([0.0, theta]))

    small = 1e-3 * theta_f
    out = turn(small)
    k_theta = e * width ** 3 * t * (nsp ** 2 - 1) / (12.0 * length * nsp ** 2)
    assert -out["torque_b"][0] / small == pytest.approx(k_theta, rel=1e-6)
    assert out["torque_a"][0] == pytest.approx(-out["torque_b"][0], rel=1e-9)
    below = turn((1.0 - 1e-9) * theta_f)
    assert below["failed"][0] == 0
    assert -below["torque_b"][0] == pytest.approx(m_f, rel=1e-8)
    if nsp == 4:
        assert m_f == pytest.approx(5.0 / 24.0 * sig_t * width ** 2 * t, rel=1e-6)
    broken = {}
    for sense in (1.0, -1.0):
        out = turn(sense * (1.0 + 1e-9) * theta_f)
        broken[sense] = int(out["failed"][0])
        assert out["mode"][0] == 1 and out["n_new"] == 1
    assert {broken[1.0], broken[-1.0]} == {1, 1 << (nsp - 1)}


# ----------------------------------------------------------------------------- block on an incline

def _incline(theta_deg, mu, steps, g=9.81, w=1.0, h=0.2):
    """A w x h block resting on a long fixed base under gravity tilted by theta (the incline
    is the base's top face, y = 0), started at its static overlap. Returns (sim, t, x, y, angle)."""
    th = math.radians(theta_deg)
    gx, gy = g * math.sin(th), -g * math.cos(th)
    job = default_job(overrides=FREE + (f"contact.friction={mu}", "contact.a2=0",
                                        f"solver.gravity=[{gx!r}, {gy!r}]"))
    c, t = job.contact, job.specimen.thickness
    m = job.material.density * t * w * h
    # Eq. 11 with a2 = 0: t a1 A / l0 = m g cos(theta) at the overlap A = w dep
    dep = m * g * math.cos(th) * c.reference_length / (t * c.a1) / w
    base = np.array([[-5.0, -1.0], [5.0, -1.0], [5.0, 0.0], [-5.0, 0.0]])
    block = np.array([[0.0, -dep], [w, -dep], [w, h - dep], [0.0, h - dep]])
    asm = Assembly.from_polygons([base, block], np.zeros((0, 2), dtype=np.int64), np.zeros((0, 2, 2)),
                                 bounds=(-5.0, -1.0, 5.0, h), fixed=np.array([1, 0], dtype=np.int8))
    sim = Simulation(job, assembly=asm)
    b = sim.model.blocks
    x0 = b.position[1].copy()
    out = np.empty((steps, 4))
    for i in range(steps):
        sim.step()
        out[i] = (sim.time, b.position[1, 0] - x0[0], b.position[1, 1] - x0[1], b.angle[1])
    return sim, out[:, 0], out[:, 1], out[:, 2], out[:, 3]


@pytest.mark.parametrize("theta,mu", [(30.0, 0.3), (45.0, 0.6), (20.0, 0.3)])
def test_block_slides_down_an_incline_at_g_sin_minus_mu_cos(theta, mu):
    """Above the friction angle (tan theta > mu_k) the block slides: along the incline its
    velocity relative to the base is always downhill, so the friction force of Eq. 13 (with
    U_rel . U_s = 1: the chord P1P2 is the block's bottom face, parallel to the incline) is
    mu_k Fn uphill; the normal force balances gravity, Fn = m g cos(theta), so
    a = g (sin theta - mu_k cos theta), and x = a t^2 / 2 from rest (Eq. 14, undamped).
    The block starts at the overlap where the loading curve carries m g cos(theta), so it
    neither sinks nor bounces."""
    sim, t, x, y, ang = _incline(theta, mu, steps=3000)
    th = math.radians(theta)
    a = 9.81 * (math.sin(th) - mu * math.cos(th))
    assert a > 0
    fit = np.polyfit(t, x, 2)
    assert 2.0 * fit[0] == pytest.approx(a, rel=1e-4)
    assert x[-1] == pytest.approx(0.5 * a * t[-1] ** 2, rel=2e-3)
    # it stays on the incline, flat, and in contact
    assert np.abs(y).max() < 1e-9 * x[-1] + 1e-15 and np.abs(ang).max() < 1e-6
    assert sim.n_touch == 1


@pytest.mark.parametrize("theta,mu", [(10.0, 0.3), (25.0, 0.6)])
def test_block_sticks_on_an_incline_below_the_friction_angle(theta, mu):
    """Below the friction angle (tan theta < mu_k), friction mu_k Fn exceeds the downhill
    pull m g sin(theta). pdem's friction is the paper's dynamic law only (Eq. 13 with U_rel
    of Eqs. 5-8: full mu_k Fn against any relative motion, nothing at rest), so the block
    does not stay exactly still: each step the velocity changes by at most
    g (sin theta + mu_k cos theta) dt, and it flips sign whenever it crosses zero. The block
    therefore chatters about rest with speeds of order g dt and creeps, at most at that
    speed: |x(t)| <= g (sin theta + mu_k cos theta) dt t, a distance that vanishes with dt,
    2 (sin theta + mu_k cos theta) / sin theta x dt / t (under 2e-3 here) of what it would
    slide without friction, g sin(theta) t^2 / 2."""
    sim, t, x, _, _ = _incline(theta, mu, steps=3000)
    th = math.radians(theta)
    assert math.tan(th) < mu
    dt = sim.model.dt
    band = 9.81 * (math.sin(th) + mu * math.cos(th)) * dt
    frictionless = 0.5 * 9.81 * math.sin(th) * t ** 2
    assert np.all(np.abs(x) <= band * t + 1e-15)
    assert abs(x[-1]) < 2e-3 * frictionless[-1]
    # still chattering about rest at the end (the spin's share of U_rel can widen the band)
    assert np.abs(sim.model.blocks.velocity[1]).max() < 2.0 * band


# ----------------------------------------------------------------------------- natural frequency

@pytest.mark.parametrize("mode", [1, 2])
def test_natural_frequency_of_a_fixed_free_chain(shapes, mode):
    """A row of n = 5 unit squares, bonded in sequence, block 0 fixed: M = 4 free masses m in a
    fixed-free chain of springs k = N kn = E W t / L (Eqs. 1-2). Its axial modes
    (Eq. 14, undamped) are u_i = sin(i phi_j), i = 1..M, with phi_j = (2j - 1) pi / (2M + 1)
    (the free end's condition u_{M+1} = u_M holds since sin((M+1) phi) = sin(M phi)), and
    omega_j = 2 sqrt(k / m) sin(phi_j / 2). Started from rest in mode j (small amplitude),
    the last block oscillates at omega_j; the period is measured from its zero crossings."""
    n = 5
    polys = [shapes.square(float(i), 0.0) for i in range(n)]
    pairs = np.array([[i, i + 1] for i in range(n - 1)], dtype=np.int64)
    edges = np.array([[[i + 1.0, 0.0], [i + 1.0, 1.0]] for i in range(n - 1)])
    fixed = np.zeros(n, dtype=np.int8)
    fixed[0] = 1
    asm = Assembly.from_polygons(polys, pairs, edges, bounds=(0.0, 0.0, float(n), 1.0), fixed=fixed)
    probe = default_job(overrides=FREE)
    length, width, t, _ = _paste(probe)
    e, _ = _moduli(probe)
    k = e * width * t / length
    m = probe.material.density * t * 1.0
    big_m = n - 1
    phi = (2 * mode - 1) * math.pi / (2 * big_m + 1)
    omega = 2.0 * math.sqrt(k / m) * math.sin(phi / 2.0)
    period = 2.0 * math.pi / omega
    steps_per_period = 1000
    job = default_job(overrides=FREE + ("contact.a1=0", "contact.a2=0",
                                        f"solver.time_step={period / steps_per_period!r}"))
    sim = Simulation(job, assembly=asm)
    assert sim.nsp * sim.model.ifaces.kn == pytest.approx(np.full(n - 1, k), rel=1e-12)
    b = sim.model.blocks
    shape = np.array([0.0] + [math.sin(i * phi) for i in range(1, n)])
    amp = 1e-6
    pos0 = b.position.copy()
    pos = pos0.copy()
    pos[:, 0] += amp * shape
    shapes.set_state(sim, position=pos)
    times, last, mid = [], [], []
    for _ in range(3 * steps_per_period):
        sim.step()
        times.append(sim.time)
        last.append(b.position[n - 1, 0] - pos0[n - 1, 0])
        mid.append(b.position[2, 0] - pos0[2, 0])
    times, last, mid = np.array(times), np.array(last), np.array(mid)
    s = np.sign(last)
    z = np.nonzero(s[1:] != s[:-1])[0]
    zc = times[z] - last[z] * (times[z + 1] - times[z]) / (last[z + 1] - last[z])
    assert len(zc) >= 5
    measured = 2.0 * np.mean(np.diff(zc))
    assert measured == pytest.approx(period, rel=1e-2)
    assert measured == pytest.approx(period, rel=1e-4)  # central differences: error (omega dt)^2 / 24
    # a pure mode: the shape is kept (block 2 moves in proportion to the last block)
    ratio = shape[2] / shape[n - 1]
    assert np.abs(mid - ratio * last).max() < 1e-3 * amp
    # axial motion only: nothing turns, nothing moves sideways
    assert np.abs(b.angle).max() < 1e-12 and np.abs(b.position[:, 1] - pos0[:, 1]).max() < 1e-15


# ----------------------------------------------------------------------------- loading-unloading cycle

def test_crack_contact_loading_unloading_cycle(pair_sim, shapes):
    """One contact through a whole cycle, after the bonded squares crack (Eqs. 3, 11, 12).

    1. Crack: compress by dn0 (spring compression F_spr = N kn dn0) and shear past
       Mohr-Coulomb; the squares then overlap by A0 = dn0 (1 - ds) (their faces are offset
       by ds). pdem's F_res = F_spr - F_l(A0), F_l(A) = t (a1 A / l0 + a2 A^2 / l0^3), so the
       contact force starts at F_spr with no jump; A_max = A0, Fn_max = F_spr.
    2. Load (B pushed back, faces aligned, overlap A = delta x 1): Fn = F_res + F_l(A) (Eq. 11).
    3. Unload to A < A_max: Fn = Fn_max - K (A_max - A) F_l'(A_max) (Eq. 12), the slope being
       that of the loading curve (F_res is a constant); Fn = 0 below
       A_z = A_max - Fn_max / (K F_l'(A_max)), while the blocks still overlap.
    4. Reload below A_max: back up the same line; A_max is kept.
    5. Separate: the history (A_max, Fn_max) and F_res are released; touching again, the
       force follows the fresh loading curve F_l(A), without F_res.
    """
    a1, a2, kf = 1e9, 1e10, 2.5
    sim = pair_sim(f"contact.a1={a1}", f"contact.a2={a2}", f"contact.unloading_factor={kf}",
                   "contact.friction=0", "solver.time_step=1e-12")
    job = sim.job
    f = sim.model.ifaces
    n, tan = _frame(sim)
    t, l0 = job.specimen.thickness, job.contact.reference_length
    length, width, _, nsp = _paste(job)
    e, g = _moduli(job)
    mat = job.material

    def f_load(a):
        return t * (a1 * a / l0 + a2 * a * a / l0 ** 3)

    def slope(a):
        return t * (a1 / l0 + 2.0 * a2 * a / l0 ** 3)

    pos0 = sim.model.blocks.position.copy()

    def step_at(overlap, shear=0.0):
        """One step with B pushed into A by `overlap` along n and shifted by `shear` along t;
        returns the normal force on B [N] (positive: pushed away from A). With the faces
        offset by `shear` the chord P1P2 leans by about overlap / 1: so does the force."""
        pos = pos0.copy()
        pos[1] += -overlap * n + shear * tan
        shapes.set_state(sim, position=pos, velocity=np.zeros((2, 2)), angular_velocity=np.zeros(2))
        sim.step()
        fb = sim.force[1]
        assert abs(fb @ tan) <= (1e-9 + 2.0 * overlap * (shear != 0.0)) * max(1.0, abs(fb @ n))  # frictionless
        return fb @ n

    # 1. crack under compression
    dn0 = 2e-5
    f_spr = nsp * f.kn[0] * dn0
    assert f_spr == pytest.approx(e * width * t / length * dn0, rel=1e-12)
    ds = 1.01 * (mat.cohesion * width * t + mat.friction * f_spr) * length / (g * width * t)
    fn = step_at(dn0, ds)
    assert f.failed[0] == ALL4 and f.interface_mode[0] == 3
    a0 = dn0 * (1.0 - ds)
    fres = f_spr - f_load(a0)
    assert fres > 0.2 * f_spr  # the test sees F_res
    assert f.fres[0] == pytest.approx(fres, rel=1e-6)
    assert fn == pytest.approx(f_spr, rel=1e-6)  # no jump at cracking
    assert f.contact_amax[0] == pytest.approx(a0, rel=1e-6)
    # 2. loading
    a_max = 4e-5
    fn_max = fres + f_load(a_max)
    assert step_at(a_max) == pytest.approx(fn_max, rel=1e-6)
    assert f.contact_amax[0] == pytest.approx(a_max, rel=1e-9)
    assert f.contact_fnmax[0] == pytest.approx(fn_max, rel=1e-6)
    # 3. unloading along the line of slope K F_l'(A_max), to zero force before zero overlap
    a_zero = a_max - fn_max / (kf * slope(a_max))
    assert 0.0 < a_zero < a_max
    for a in (0.9 * a_max, 0.5 * (a_zero + a_max), a_zero + 0.1 * (a_max - a_zero)):
        expect = fn_max - kf * (a_max - a) * slope(a_max)
        assert step_at(a) == pytest.approx(expect, rel=1e-6)
        assert expect < fres + f_load(a)  # below the loading curve: the cycle dissipates
        assert f.contact_amax[0] == pytest.approx(a_max, rel=1e-9)
    assert step_at(0.5 * a_zero) == 0.0
    assert sim.n_touch == 1 and f.fres[0] == pytest.approx(fres, rel=1e-6)  # still touching: F_res kept
    # 4. reloading retraces the unloading line
    a = 0.5 * (a_zero + a_max)
    assert step_at(a) == pytest.approx(fn_max - kf * (a_max - a) * slope(a_max), rel=1e-6)
    # 5. separation releases the history; a new touch loads from scratch, without F_res
    assert step_at(-1e-4) == 0.0
    assert sim.n_touch == 0 and f.fres[0] == 0.0 and f.contact_amax[0] == 0.0 and f.contact_fnmax[0] == 0.0
    a = 2e-5
    assert step_at(a) == pytest.approx(f_load(a), rel=1e-6)
    assert f.interface_mode[0] == 3  # still a crack: the bond never comes back


# ----------------------------------------------------------------------------- energy through cracking

TENSION_JOB = "jobs/paper-tension.toml"
SMALL_TENSION = ["specimen.n_blocks=40", "specimen.width=0.04", "specimen.height=0.08", "output.history_every=10"]


def _tension_run(safety):
    import os
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
    job = api.load_job(os.path.join(root, TENSION_JOB),
                       overrides=SMALL_TENSION + [f"solver.safety_factor={safety}"])
    res = api.run(job, out_dir=None)
    return res, {k: np.asarray(v, dtype=float) for k, v in res.history.items()}


def test_energy_balance_through_cracking_in_direct_tension():
    """A 40-block prism glued to the platens and pulled to failure (paper §4.3): the work of
    the platens goes into kinetic + elastic + damped + contact + fracture energy (every
    broken spring books its 0.5 (f_n d_n + f_s d_s) at failure).

    The identity holds to round-off for the leapfrog scheme with the kinetic energy at half
    steps and the elastic energy taken as 1/2 k x_n x_(n+1); pdem samples the elastic energy
    at x_n, a first-order (O(omega dt)) difference that is largest in the fast dynamics of
    brittle failure, and it is frozen in when a spring breaks. So the residual must be
    (a) small through the whole run, (b) first order in dt, not a missing term: halving the
    time step halves it. A missing term would not shrink with dt: leaving out the fracture
    energy alone would be an error of about 35 % here.
    """
    runs = {sf: _tension_run(sf) for sf in (0.3, 0.15)}
    errs = {}
    for sf, (res, h) in runs.items():
        w = h["platen_work"]
        assert res.summary["stop_reason"] == "softened"
        assert h["cracked_interfaces"][-1] >= 5  # through failure
        assert h["fracture_energy"][-1] > 0.2 * w[-1]  # a term the balance could not do without
        balance = (h["kinetic_energy"] + h["elastic_energy"] + h["damping_energy"] + h["fracture_energy"]
                   + h["contact_energy"])
        assert h["dissipated_energy"] == pytest.approx(h["damping_energy"] + h["fracture_energy"]
                                                       + h["contact_energy"], rel=1e-12, abs=1e-15)
        loaded = w > 0.05 * w[-1]  # past the start-up, where the work is still ~0
        resid = (w - balance)[loaded] / w[loaded]
        assert resid == pytest.approx(h["energy_error"][loaded], rel=1e-9, abs=1e-12)
        assert np.abs(resid).max() < 1.5e-2
        cracked = h["cracked_interfaces"][loaded] > 0
        assert cracked.any() and (~cracked).any()
        errs[sf] = (np.abs(resid[~cracked]).max(), np.abs(resid[cracked]).max())
    # first order in dt, before and through cracking
    for before_or_after in (0, 1):
        assert errs[0.15][before_or_after] < 0.6 * errs[0.3][before_or_after]
    # the physics does not depend on the time step: the same cracks
    assert runs[0.15][1]["cracked_interfaces"][-1] == runs[0.3][1]["cracked_interfaces"][-1]
