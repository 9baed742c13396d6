"""Interface springs: rigid-body invariance, balance, stiffness and the failure criterion (Eqs. 1-3)."""

import math

import numpy as np
import pytest

from pdem.kernels.springs import compute_interface_forces

N_SPRINGS = 4


def _normal(sim):
    t = sim.model.ifaces.tangent[0]
    return np.array([-t[1], t[0]]), t


def _scale(sim):
    """kn x size, the force scale of the two-square pair [N]."""
    return sim.model.ifaces.kn[0] * 1.0


# ----------------------------------------------------------------------------- rigid motion

@pytest.mark.parametrize("shift", [(0.3, -0.2), (1e-3, 2e-3), (-5.0, 7.0)])
def test_rigid_translation_makes_no_force(pair_sim, iface_eval, shift):
    sim = pair_sim()
    pos = sim.model.blocks.position + np.array(shift)
    out = iface_eval(sim, position=pos)
    tol = 1e-9 * _scale(sim)
    assert np.abs(out["force"]).max() < tol
    assert abs(out["torque_a"][0]) < tol and abs(out["torque_b"][0]) < tol
    assert out["energy"][0] < 1e-18 * _scale(sim)
    assert out["failed"][0] == 0


@pytest.mark.parametrize("theta,about", [(0.3, (0.2, -1.3)), (-1.1, (1.0, 0.5)), (2.5, (10.0, 4.0))])
def test_rigid_rotation_makes_no_force(pair_sim, iface_eval, shapes, theta, about):
    sim = pair_sim()
    b = sim.model.blocks
    pos = shapes.rotate(b.position, theta, about)
    ang = b.angle + theta
    out = iface_eval(sim, position=pos, angle=ang)
    tol = 1e-9 * _scale(sim)
    assert np.abs(out["force"]).max() < tol
    assert abs(out["torque_a"][0]) < tol and abs(out["torque_b"][0]) < tol
    assert out["failed"][0] == 0
    # a rotation of one block alone does make force (the test above is not vacuous)
    ang1 = b.angle.copy()
    ang1[1] += 1e-4
    out1 = iface_eval(sim, angle=ang1)
    assert abs(out1["torque_b"][0]) > 1e-6 * _scale(sim)


def test_rigid_rotation_through_a_step(pair_sim, shapes):
    """The driver's own path (cached rotations, gather) sees no force after a rigid rotation."""
    sim = pair_sim()
    b = sim.model.blocks
    theta, about = 0.3, (0.4, 2.0)
    shapes.set_state(sim, position=shapes.rotate(b.position, theta, about), angle=b.angle + theta)
    sim.step()
    tol = 1e-9 * _scale(sim)
    assert np.abs(sim.local.pair_force).max() < tol
    assert np.abs(sim.force).max() < tol and np.abs(sim.torque).max() < tol


# ----------------------------------------------------------------------------- balance

@pytest.mark.parametrize("seed", [0, 1, 2])
def test_action_reaction_and_moment_balance(pair_sim, shapes, seed):
    rng = np.random.default_rng(seed)
    sim = pair_sim("solver.time_step=1e-12")
    b = sim.model.blocks
    pos = b.position + 1e-5 * rng.standard_normal((2, 2))
    ang = b.angle + 1e-5 * rng.standard_normal(2)
    shapes.set_state(sim, position=pos, angle=ang)
    sim.step()
    f, tq = sim.force, sim.torque
    fscale = np.abs(f).max()
    assert fscale > 1e3  # the perturbation loads the springs
    assert np.abs(f[0] + f[1]).max() < 1e-12 * fscale
    moment = sum(pos[i, 0] * f[i, 1] - pos[i, 1] * f[i, 0] + tq[i] for i in range(2))
    assert abs(moment) < 1e-10 * fscale * 1.0
    # the pair outputs say the same: force on A is minus the force on B
    assert sim.force[1] == pytest.approx(sim.local.pair_force[0], rel=1e-14)
    assert sim.force[0] == pytest.approx(-sim.local.pair_force[0], rel=1e-14)
    assert sim.torque == pytest.approx([sim.local.pair_ta[0], sim.local.pair_tb[0]], rel=1e-14)


@pytest.mark.parametrize("seed", [3, 4])
def test_forces_are_the_gradient_of_the_spring_energy(pair_sim, iface_eval, seed):
    """Force on B = -dE/dx_B (exactly: the frame does not depend on x_B); torques = -dE/dtheta
    to first order in the displacements."""
    sim = pair_sim()
    rng = np.random.default_rng(seed)
    b = sim.model.blocks
    pos = b.position + 1e-6 * rng.standard_normal((2, 2))
    ang = b.angle + 1e-6 * rng.standard_normal(2)
    out = iface_eval(sim, position=pos, angle=ang)

    def energy(dpos=(0.0, 0.0), dang=(0.0, 0.0), block=1):
        p, a = pos.copy(), ang.copy()
        p[block] += dpos
        a[block] += dang[0]
        return iface_eval(sim, position=p, angle=a)["energy"][0]

    h = 1e-9
    grad_x = [(energy(dpos=(h, 0)) - energy(dpos=(-h, 0))) / (2 * h),
              (energy(dpos=(0, h)) - energy(dpos=(0, -h))) / (2 * h)]
    scale = np.abs(out["force"][0]).max()
    assert out["force"][0] == pytest.approx(-np.array(grad_x), rel=1e-5, abs=1e-5 * scale)
    for block, key in ((0, "torque_a"), (1, "torque_b")):
        g = (energy(dang=(h,), block=block) - energy(dang=(-h,), block=block)) / (2 * h)
        assert out[key][0] == pytest.approx(-g, rel=1e-3, abs=1e-4 * scale)


# ----------------------------------------------------------------------------- stiffness

@pytest.mark.parametrize("delta", [1e-6, -2e-6])
def test_normal_stiffness(pair_sim, iface_eval, delta):
    sim = pair_sim()
    n, _ = _normal(sim)
    kn = sim.model.ifaces.kn[0]
    pos = sim.model.blocks.position.copy()
    pos[1] += delta * n
    out = iface_eval(sim, position=pos)
    # force on B pulls it back: -N kn delta n; no moment (symmetric springs)
    assert out["force"][0] == pytest.approx(-N_SPRINGS * kn * delta * n, rel=1e-9, abs=1e-9 * kn * abs(delta))
    assert abs(out["torque_b"][0]) < 1e-9 * kn * abs(delta)
    assert out["energy"][0] == pytest.approx(0.5 * N_SPRINGS * kn * delta ** 2, rel=1e-9)


@pytest.mark.parametrize("delta", [1e-6, -3e-6])
def test_shear_stiffness(pair_sim, iface_eval, delta):
    sim = pair_sim()
    n, t = _normal(sim)
    ks = sim.model.ifaces.ks[0]
    pos = sim.model.blocks.position.copy()
    pos[1] += delta * t
    out = iface_eval(sim, position=pos)
    fs = N_SPRINGS * ks * delta
    assert out["force"][0] == pytest.approx(-fs * t, rel=1e-9, abs=1e-9 * abs(fs))
    # the shear force acts on the shear line, half a block from each centroid along n: both
    # blocks get the moment 0.5 fs (n x t)
    n_cross_t = n[0] * t[1] - n[1] * t[0]
    assert out["torque_b"][0] == pytest.approx(0.5 * fs * n_cross_t, rel=1e-5)
    assert out["torque_a"][0] == pytest.approx(out["torque_b"][0], rel=1e-5)
    assert out["energy"][0] == pytest.approx(0.5 * N_SPRINGS * ks * delta ** 2, rel=1e-9)


@pytest.mark.parametrize("theta", [1e-5, -3e-5])
def test_bending_stiffness_from_discrete_springs(pair_sim, iface_eval, shapes, theta):
    """Rotating B about the rectangle centre opens spring i by 2 o_i sin(theta/2); the moment is
    kn sin(theta) sum o_i^2 with sum o_i^2 = W^2 (N^2 - 1) / (12 N)."""
    sim = pair_sim()
    f = sim.model.ifaces
    b = sim.model.blocks
    centre = b.position[0] + f.rho_a[0]
    pos = b.position.copy()
    pos[1] = shapes.rotate(pos[1], theta, centre)
    ang = np.array([0.0, theta])
    out = iface_eval(sim, position=pos, angle=ang)
    w, kn = f.width[0], f.kn[0]
    sum_o2 = w * w * (N_SPRINGS ** 2 - 1) / (12.0 * N_SPRINGS)
    moment = kn * math.sin(theta) * sum_o2
    assert out["torque_b"][0] == pytest.approx(-moment, rel=1e-8)
    assert out["torque_a"][0] == pytest.approx(moment, rel=1e-8)
    assert np.abs(out["force"][0]).max() < 1e-8 * abs(moment)
    opening = 2.0 * math.sin(theta / 2.0) * np.array([(i + 0.5 - N_SPRINGS / 2) * w / N_SPRINGS
                                                        for i in range(N_SPRINGS)])
    assert out["energy"][0] == pytest.approx(0.5 * kn * np.sum(opening ** 2), rel=1e-8)


# ----------------------------------------------------------------------------- failure criterion
#
# One interface between block A at (0, 0) and B at (1, 0), W = 4, t = 1, N = 4: each spring
# has area W t / N = 1 m^2, so a spring's stress in Pa equals its force in N. kn = 2, ks = 1.

KN, KS, W, T = 2.0, 1.0, 4.0, 1.0
SIG_T, COH, MU = 1.0, 3.0, 0.4


def _run_single(call_kernel, dn=0.0, ds=0.0, theta_b=0.0, failed=0, sig_t=SIG_T, cohesion=COH, mu=MU,
                breakable=1, mode=0, strength_factor=None):
    t0 = np.array([0.0, -1.0])
    n0 = np.array([-t0[1], t0[0]])  # (1, 0): from A to B
    centre = np.array([0.5, 0.0])
    c, s = math.cos(theta_b), math.sin(theta_b)
    xb = np.array([1.0, 0.0]) - centre
    xb = centre + np.array([c * xb[0] - s * xb[1], s * xb[0] + c * xb[1]]) + dn * n0 + ds * t0
    position = np.array([[0.0, 0.0], xb])
    angle = np.array([0.0, theta_b])
    v = dict(ia=np.array([0], dtype=np.int32), ib=np.array([1], dtype=np.int32), rho_a=np.array([[0.5, 0.0]]),
             rho_b=np.array([[-0.5, 0.0]]), tangent=t0[None].copy(), width=np.array([W]), kn=np.array([KN]),
             ks=np.array([KS]), breakable=np.array([breakable], dtype=np.int8), failed=np.array([failed],
             dtype=np.int32), interface_mode=np.array([mode], dtype=np.int8), fres=np.zeros(1), fres_pending=np.zeros(1,
             dtype=np.int8), position=position, angle=angle, rot=np.column_stack([np.cos(angle), np.sin(angle)]),
             platen_level=np.zeros(2), platen_vmid=np.zeros(2), springs_per_interface=N_SPRINGS, thickness=T,
             tensile_strength=sig_t, cohesion=cohesion,
             strength_factor=np.zeros((1, 0)) if strength_factor is None else np.array([[strength_factor]]),
             friction=mu, dt=1e-6,
             out_force=np.zeros((1, 2)),
             out_torque_a=np.zeros(1), out_torque_b=np.zeros(1), out_energy=np.zeros(1), platen_work=np.zeros(2),
             fracture_energy=np.zeros(1), new_failed=np.zeros(1, dtype=np.uint16), new_shear=np.zeros(1,
             dtype=np.uint16), law=0, yielded=np.zeros((1, 0), dtype=np.int32),
             inelastic=np.zeros((1, 0), dtype=np.int8), plastic_normal=np.zeros((1, 0)),
             plastic_shear=np.zeros((1, 0)), plastic_slip=np.zeros((1, 0)), g_tension=0.0, g_shear=0.0)
    n_new = call_kernel(compute_interface_forces, v)
    v["n_new"] = n_new
    return v


ALL = (1 << N_SPRINGS) - 1
EPS = 1e-9


@pytest.fixture
def load(shapes):
    return lambda **kw: _run_single(shapes.call_kernel, **kw)


def test_stress_is_force_over_spring_area(load):
    # sigma = kn dn / (W t / N) = 2 dn with the numbers above: 0.9 sigma_t holds, force = N kn dn
    dn = 0.9 * SIG_T / KN
    v = load(dn=dn)
    assert v["failed"][0] == 0 and v["interface_mode"][0] == 0 and v["n_new"] == 0
    assert v["out_force"][0] == pytest.approx([-N_SPRINGS * KN * dn, 0.0], abs=1e-14)


@pytest.mark.parametrize("factor,broken", [(1 - EPS, False), (1 + EPS, True)])
def test_tension_cut_off(load, factor, broken):
    v = load(dn=factor * SIG_T / KN)
    if broken:
        assert v["failed"][0] == ALL and v["interface_mode"][0] == 2 and v["n_new"] == N_SPRINGS
        assert v["new_failed"][0] == ALL and v["new_shear"][0] == 0
        assert v["fres"][0] == 0.0 and v["fres_pending"][0] == 1
        assert np.all(v["out_force"] == 0.0) and v["out_energy"][0] == 0.0
        # the energy of the broken springs is booked as fracture energy
        dn = factor * SIG_T / KN
        assert v["fracture_energy"][0] == pytest.approx(N_SPRINGS * 0.5 * KN * dn * dn, rel=1e-12)
    else:
        assert v["failed"][0] == 0 and v["interface_mode"][0] == 0 and v["n_new"] == 0


@pytest.mark.parametrize("factor,broken", [(1 - EPS, False), (1 + EPS, True)])
def test_an_interface_strength_factor_scales_both_strengths(load, factor, broken):
    # strength_spread: the interface's sigma_t and C_s are the material's times its factor (0.6)
    v = load(dn=factor * 0.6 * SIG_T / KN, strength_factor=0.6)
    assert v["failed"][0] == (ALL if broken else 0)
    v = load(ds=factor * 0.6 * COH / KS, strength_factor=0.6)
    assert v["failed"][0] == (ALL if broken else 0) and v["new_shear"][0] == (ALL if broken else 0)


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("factor,broken", [(1 - EPS, False), (1 + EPS, True)])
def test_pure_shear_strength_is_cohesion(load, sign, factor, broken):
    v = load(ds=sign * factor * COH / KS)
    if broken:
        assert v["failed"][0] == ALL and v["interface_mode"][0] == 3
        assert v["new_shear"][0] == ALL
        assert v["fres"][0] == 0.0
    else:
        assert v["failed"][0] == 0 and v["interface_mode"][0] == 0
        assert v["out_force"][0] == pytest.approx([0.0, sign * factor * COH * N_SPRINGS], rel=1e-12)


@pytest.mark.parametrize("factor,broken", [(1 - EPS, False), (1 + EPS, True)])
def test_compression_raises_the_shear_strength(load, factor, broken):
    sigma_c = 5.0  # compression [Pa]
    strength = COH + MU * sigma_c
    dn = -sigma_c / KN
    v = load(dn=dn, ds=factor * strength / KS)
    if broken:
        assert v["failed"][0] == ALL and v["interface_mode"][0] == 3
        # the compressive force the springs carried is kept for the contact law
        assert v["fres"][0] == pytest.approx(N_SPRINGS * sigma_c * W * T / N_SPRINGS, rel=1e-12)
        assert v["fres_pending"][0] == 1
    else:
        assert v["failed"][0] == 0 and v["interface_mode"][0] == 0
        assert v["out_force"][0] == pytest.approx([N_SPRINGS * sigma_c, N_SPRINGS * factor * strength],
                                                  rel=1e-12)
        # the same shear without the compression breaks the bond
        assert load(ds=factor * strength / KS)["interface_mode"][0] == 3


@pytest.mark.parametrize("factor,broken", [(1 - 1e-6, False), (1 + 1e-6, True)])
def test_tension_lowers_the_shear_strength(load, factor, broken):
    sigma = 0.5 * SIG_T  # below the cut-off
    strength = COH - MU * sigma
    v = load(dn=sigma / KN, ds=factor * strength / KS)
    assert strength < COH
    if broken:
        assert v["failed"][0] == ALL and v["interface_mode"][0] == 3 and v["fres"][0] == 0.0
    else:
        assert v["failed"][0] == 0 and v["interface_mode"][0] == 0


def test_tension_cut_off_wins_over_shear(load):
    v = load(dn=1.5 * SIG_T / KN, ds=10 * COH / KS)
    assert v["failed"][0] == ALL and v["interface_mode"][0] == 2 and v["new_shear"][0] == 0


def test_bending_breaks_the_outer_spring_first(load):
    """Rotation of B opens spring i by 2 o_i sin(theta/2): only the most stretched one fails."""
    o = np.array([(i + 0.5 - N_SPRINGS / 2) * W / N_SPRINGS for i in range(N_SPRINGS)])
    theta = 2.0 * math.asin(1.1 * SIG_T / (KN * 2.0 * o.max()))  # outer spring at 1.1 sigma_t
    sig = KN * 2.0 * o * math.sin(theta / 2.0)
    assert sig[-2] < SIG_T < sig[-1]
    v = load(theta_b=theta)
    # the offsets run along t = (0, -1); o > 0 is on the side of -y
    assert v["failed"][0] == 1 << (N_SPRINGS - 1)
    assert v["interface_mode"][0] == 1 and v["n_new"] == 1
    assert v["fres_pending"][0] == 0
    # the remaining three springs still carry load
    assert abs(v["out_torque_b"][0]) > 0.0 and v["out_energy"][0] > 0.0


def test_failed_springs_stay_failed(load):
    v = load(dn=2.0 * SIG_T / KN)
    assert v["failed"][0] == ALL
    # load removed, and even reversed: nothing comes back
    for dn in (0.0, -0.1 * SIG_T / KN):
        w = load(dn=dn, failed=int(v["failed"][0]), mode=int(v["interface_mode"][0]))
        assert w["failed"][0] == ALL and w["interface_mode"][0] == 2 and w["n_new"] == 0
        assert np.all(w["out_force"] == 0.0) and w["out_torque_b"][0] == 0.0 and w["out_energy"][0] == 0.0
    # a damaged interface keeps its broken spring and loads only the others
    part = 1 << (N_SPRINGS - 1)
    w = load(dn=0.5 * SIG_T / KN, failed=part, mode=1)
    assert w["failed"][0] == part and w["interface_mode"][0] == 1
    assert w["out_force"][0] == pytest.approx([-(N_SPRINGS - 1) * 0.5 * SIG_T, 0.0], rel=1e-12)


def test_unbreakable_bonds_do_not_fail(load):
    v = load(dn=100 * SIG_T / KN, breakable=0)
    assert v["failed"][0] == 0 and v["interface_mode"][0] == 0
    assert v["out_force"][0] == pytest.approx([-N_SPRINGS * 100 * SIG_T, 0.0], rel=1e-12)


def test_crack_in_a_model_hands_the_compression_to_the_contact(pair_sim, shapes):
    """Compress and shear the bonded squares past the strength: the springs' compression F_res
    is kept, and the crack's first contact force equals it (no jump)."""
    sim = pair_sim("contact.a1=1e6", "contact.a2=0", "solver.time_step=1e-12")
    f, b = sim.model.ifaces, sim.model.blocks
    mat = sim.job.material
    n, t = _normal(sim)
    kn, ks = f.kn[0], f.ks[0]
    area = f.width[0] * sim.job.specimen.thickness / N_SPRINGS
    dn = 2e-5
    sigma_c = kn * dn / area
    ds = 1.01 * (mat.cohesion + mat.friction * sigma_c) * area / ks
    pos = b.position.copy()
    pos[1] += -dn * n + ds * t
    shapes.set_state(sim, position=pos)
    sim.step()
    assert f.failed[0] == ALL and f.interface_mode[0] == 3
    fres = N_SPRINGS * kn * dn
    assert sim.sample()["cracked_interfaces"] == 1.0
    # total force between the blocks right after cracking: the carried compression along n
    fn_contact = np.dot(sim.force[1], n)
    assert fn_contact == pytest.approx(fres, rel=1e-6)


def test_spring_failures_are_catalogued(pair_sim, shapes):
    """Bending the bonded squares breaks the most stretched spring; the event records the
    interface, the spring, its position and the mode, and the history counts it."""
    sim = pair_sim("solver.time_step=1e-12")
    f, b = sim.model.ifaces, sim.model.blocks
    mat = sim.job.material
    w, kn = f.width[0], f.kn[0]
    area = w * sim.job.specimen.thickness / N_SPRINGS
    o = (np.arange(N_SPRINGS) + 0.5 - N_SPRINGS / 2) * w / N_SPRINGS
    theta = 2.0 * math.asin(1.1 * mat.tensile_strength * area / (kn * 2.0 * o.max()))
    centre = b.position[0] + f.rho_a[0]
    pos = b.position.copy()
    pos[1] = shapes.rotate(pos[1], theta, centre)
    shapes.set_state(sim, position=pos, angle=np.array([0.0, theta]))
    sim.step()
    assert f.failed[0] == 1 << (N_SPRINGS - 1) and f.interface_mode[0] == 1
    ev = sim.events
    assert ev["interface"].tolist() == [0] and ev["spring"].tolist() == [N_SPRINGS - 1]
    assert ev["mode"].tolist() == [0] and ev["kind"].tolist() == [0] and ev["step"].tolist() == [1]
    # spring 3 sits at offset o_3 along the tangent from the rectangle centre, on A's side
    t = f.tangent[0]
    assert [ev["x"][0], ev["y"][0]] == pytest.approx(centre + o[-1] * t, abs=1e-12)
    s = sim.sample()
    assert s["failed_springs"] == 1.0 and s["cracked_interfaces"] == 0.0
    assert s["fracture_energy"] > 0.0
