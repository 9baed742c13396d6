"""Interface laws (material.interface_law): force-opening curves, dissipated energy, crack
formation, F_res and unloading, on one interface driven through the kernel.

One interface between block A at (0, 0) and B at (1, 0), W = 4, t = 1, N = 4: each spring
has area W t / N = 1 m^2, so a spring's stress in Pa equals its force in N; kn = 2, ks = 1,
sigma_t = 1, C_s = 3, mu = 0.4 (d0 = sigma_t / kn = 0.5). B is rotated by theta about the
rectangle's centre and moved by (dn, ds) in the mean frame, so spring i opens by exactly
dn + 2 sin(theta / 2) o_i (o_i = -1.5, -0.5, 0.5, 1.5) and slides by ds.
"""

import math

import numpy as np
import pytest

from pdem.fields import CRACKED_SHEAR, CRACKED_TENSION, DAMAGED
from pdem.kernels.springs import BRITTLE, SOFTENING, YIELD, compute_interface_forces

from conftest import call_kernel

N, KN, KS, W, T = 4, 2.0, 1.0, 4.0, 1.0
SIG_T, COH, MU = 1.0, 3.0, 0.4
ALL = (1 << N) - 1
OFFSETS = np.array([(i + 0.5 - 0.5 * N) * W / N for i in range(N)])


def _rot(v, a):
    c, s = math.cos(a), math.sin(a)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


class Interface:
    """One interface under ``law``; `load` sets B and evaluates the kernel, keeping the state."""

    def __init__(self, law, g_tension=0.0, g_shear=0.0, mu=MU):
        slots = 0 if law == BRITTLE else N
        one = 0 if law == BRITTLE else 1  # the laws' per-interface state: (k, 1), (k, 0) under brittle
        self.v = dict(
            ia=np.array([0], dtype=np.int32), ib=np.array([1], dtype=np.int32), rho_a=np.array([[0.5, 0.0]]),
            rho_b=np.array([[-0.5, 0.0]]), tangent=np.array([[0.0, -1.0]]), width=np.array([W]), kn=np.array([KN]),
            ks=np.array([KS]), breakable=np.ones(1, dtype=np.int8), failed=np.zeros(1, dtype=np.int32),
            interface_mode=np.zeros(1, dtype=np.int8), fres=np.zeros(1), fres_pending=np.zeros(1, dtype=np.int8),
            platen_level=np.zeros(2), platen_vmid=np.zeros(2), springs_per_interface=N, thickness=T,
            tensile_strength=SIG_T, cohesion=COH, strength_factor=np.zeros((1, 0)), friction=mu, dt=1e-6,
            out_force=np.zeros((1, 2)), out_torque_a=np.zeros(1), out_torque_b=np.zeros(1), out_energy=np.zeros(1),
            platen_work=np.zeros(2), fracture_energy=np.zeros(1), new_failed=np.zeros(1, dtype=np.uint16),
            new_shear=np.zeros(1, dtype=np.uint16), law=law, yielded=np.zeros((1, one), dtype=np.int32),
            inelastic=np.zeros((1, one), dtype=np.int8),
            plastic_normal=np.zeros((1, slots)), plastic_shear=np.zeros((1, slots)),
            plastic_slip=np.zeros((1, slots)), g_tension=g_tension, g_shear=g_shear)
        self.events = 0

    def load(self, dn=0.0, ds=0.0, theta=0.0, rigid=0.0, about=(0.0, 0.0), shift=(0.0, 0.0)):
        """Returns (normal, shear) force on B in the mean frame, tension positive [N]."""
        t0 = np.array([0.0, -1.0])
        n0 = np.array([1.0, 0.0])
        centre = np.array([0.5, 0.0])
        xb = centre + _rot(np.array([0.5, 0.0]), theta) + dn * _rot(n0, theta / 2) + ds * _rot(t0, theta / 2)
        pos = np.array([[0.0, 0.0], xb])
        about = np.asarray(about)
        pos = np.array([_rot(p - about, rigid) + about + shift for p in pos])
        ang = np.array([0.0, theta]) + rigid
        v = dict(self.v, position=pos, angle=ang, rot=np.column_stack([np.cos(ang), np.sin(ang)]))
        self.events += call_kernel(compute_interface_forces, v)
        self.v["new_failed"][:] = 0
        self.v["new_shear"][:] = 0
        f = -v["out_force"][0]
        nm, tm = _rot(n0, theta / 2 + rigid), _rot(t0, theta / 2 + rigid)
        return float(f @ nm), float(f @ tm)

    def __getitem__(self, name):
        return self.v[name]

    @property
    def yielded(self) -> int:
        """The bit mask of yielded springs ((1, 1) under yield and softening)."""
        return int(self.v["yielded"][0, 0])


def _opening(dn, theta):
    return dn + 2.0 * math.sin(theta / 2.0) * OFFSETS


# ----------------------------------------------------------------------------- yield

def test_yield_tension_plateau_and_crack_when_the_last_spring_yields():
    f = Interface(YIELD)
    theta = 0.2
    cracked_at = None
    for dn in np.arange(0.0, 1.2, 0.01):
        fn, fs = f.load(dn, theta=theta)
        d = _opening(dn, theta)
        if f["failed"][0] == ALL:
            cracked_at = dn
            break
        # elastic up to sigma_t A, then the plateau; compression elastic
        assert fn == pytest.approx(np.sum(np.minimum(KN * d, SIG_T)), rel=1e-9, abs=1e-12)
        assert abs(fs) < 1e-12
        assert f.yielded == sum(1 << i for i in range(N) if KN * d[i] >= SIG_T)
        assert f["interface_mode"][0] == (DAMAGED if f.yielded else 0)
    # the crack forms when the least opened spring (o = -1.5) reaches the cut-off: d = dn - 0.3 = d0
    assert cracked_at is not None and cracked_at - 0.3 >= 0.5 > cracked_at - 0.3 - 0.01
    assert fn == 0.0 and fs == 0.0
    assert f["interface_mode"][0] == CRACKED_TENSION and f.events == N
    assert f["fres"][0] == 0.0 and f["fres_pending"][0] == 1
    # dissipated: the plastic work sigma_t A (d_i - d0) of each spring, then the elastic energy released
    d = _opening(cracked_at, theta)
    assert f["fracture_energy"][0] == pytest.approx(np.sum(SIG_T * (d - 0.5)) + N * 0.5 * SIG_T ** 2 / KN, rel=1e-9)
    # cracked: the springs carry nothing any more
    assert f.load(0.0) == (0.0, 0.0)


def test_yield_unloading_is_elastic_from_the_plastic_offset():
    f = Interface(YIELD)
    theta = 0.2
    for dn in np.linspace(0.0, 0.7, 71):
        f.load(dn, theta=theta)
    dmax = _opening(0.7, theta)
    offset = np.maximum(dmax - SIG_T / KN, 0.0)
    assert f.yielded == 0b1110 and f["failed"][0] == 0
    np.testing.assert_allclose(f["plastic_normal"][0], offset, rtol=1e-9, atol=1e-15)
    for dn in (0.5, 0.2, -0.1):
        fn, _ = f.load(dn, theta=theta)
        assert fn == pytest.approx(np.sum(KN * (_opening(dn, theta) - offset)), rel=1e-9)
        energy = f["out_energy"][0]
        assert energy == pytest.approx(np.sum(0.5 * KN * (_opening(dn, theta) - offset) ** 2), rel=1e-9)
    np.testing.assert_allclose(f["plastic_normal"][0], offset, rtol=1e-9, atol=1e-15)  # no new plastic flow


def test_yield_shear_plateau_fres_is_the_sum_of_the_compressive_forces():
    f = Interface(YIELD)
    dn, theta = -0.5, 0.1
    fn_i = KN * _opening(dn, theta)  # all compressive
    cap = COH - MU * fn_i
    for ds in np.arange(0.0, 8.0, 0.01):
        fn, fs = f.load(dn, ds, theta=theta)
        if f["failed"][0] == ALL:
            break
        assert fn == pytest.approx(np.sum(fn_i), rel=1e-9)
        assert fs == pytest.approx(np.sum(np.minimum(KS * ds, cap)), rel=1e-9)
    assert KS * ds >= cap.max() > KS * (ds - 0.01)  # the last spring to yield is the most compressed one
    assert f["interface_mode"][0] == CRACKED_SHEAR
    assert f["fres"][0] == pytest.approx(-np.sum(fn_i), rel=1e-12)  # Eq. 11 sums all N springs


def test_rigid_motion_of_a_yielded_interface_changes_no_force():
    f = Interface(YIELD)
    theta = 0.2
    for dn in np.linspace(0.0, 0.7, 71):
        before = f.load(dn, theta=theta)
    energy = f["out_energy"][0]
    state = [f[k].copy() for k in ("plastic_normal", "plastic_shear", "yielded", "fracture_energy")]
    for rigid, about, shift in ((0.7, (3.0, -1.0), (0.2, 5.0)), (-2.0, (0.0, 0.0), (-4.0, 1.0))):
        after = f.load(0.7, theta=theta, rigid=rigid, about=about, shift=shift)
        assert after == pytest.approx(before, rel=1e-9, abs=1e-12)
        assert f["out_energy"][0] == pytest.approx(energy, rel=1e-9)
        for a, k in zip(state, ("plastic_normal", "plastic_shear", "yielded", "fracture_energy")):
            np.testing.assert_allclose(f[k], a, rtol=1e-9, atol=1e-14)


# ----------------------------------------------------------------------------- softening

G_I, G_II = 2.0, 6.0  # w_c = 2 G_I / sigma_t = 4 (> d0 = 0.5); s_c = 2 G_II / C_s = 4 (C_s / s_c < ks)
W_C, S_C = 2.0 * G_I / SIG_T, 2.0 * G_II / COH


def test_softening_tension_curve_and_fracture_energy():
    f = Interface(SOFTENING, G_I, G_II)
    d0 = SIG_T / KN
    for dn in np.arange(0.0, 4.5, 0.01):
        fn, fs = f.load(dn)
        if f["failed"][0] == ALL:
            break
        envelope = KN * dn if dn <= d0 else SIG_T * (W_C - dn) / (W_C - d0)
        assert fn == pytest.approx(N * envelope, rel=1e-9, abs=1e-12)
    assert dn >= W_C > dn - 0.01 and f["interface_mode"][0] == CRACKED_TENSION and f.events == N
    # the whole curve's area is G_I per unit area: G_I W t
    assert f["fracture_energy"][0] == pytest.approx(G_I * W * T, rel=1e-6)


def test_softening_tension_unloads_through_the_origin():
    f = Interface(SOFTENING, G_I, G_II)
    for dn in np.arange(0.0, 2.0001, 0.01):
        peak, _ = f.load(dn)
    dissipated = f["fracture_energy"][0]
    assert peak == pytest.approx(N * SIG_T * (W_C - 2.0) / (W_C - 0.5), rel=1e-9)
    for dn in (1.0, 0.3, 1.9, 2.0):  # secant: unloading and reloading along the same line, no new damage
        fn, _ = f.load(dn)
        assert fn == pytest.approx(peak * dn / 2.0, rel=1e-9)
        assert f["fracture_energy"][0] == dissipated
    fn, _ = f.load(-0.1)  # a closed crack carries compression at the full stiffness
    assert fn == pytest.approx(N * KN * -0.1, rel=1e-12)
    assert f.yielded == 0 and f["failed"][0] == 0


def test_softening_shear_curve_and_fracture_energy_with_zero_normal_force():
    f = Interface(SOFTENING, G_I, G_II)
    h = COH / S_C
    for ds in np.arange(0.0, 6.0, 0.01):
        fn, fs = f.load(0.0, ds)
        if f["failed"][0] == ALL:
            break
        # elastic to C_s / ks, then the cohesion falls linearly with slip: fs = C_s - h slip, slip = ds - fs / ks
        expected = KS * ds if KS * ds <= COH else (COH - h * ds) / (1.0 - h / KS)
        assert abs(fn) < 1e-12
        assert fs == pytest.approx(N * expected, rel=1e-9)
    assert f["interface_mode"][0] == CRACKED_SHEAR
    assert f["fracture_energy"][0] == pytest.approx(G_II * W * T, rel=1e-6)


def test_softening_shear_unloads_from_the_plastic_offset():
    f = Interface(SOFTENING, G_I, G_II)
    for ds in np.arange(0.0, 3.5001, 0.01):
        f.load(0.0, ds)
    ps = f["plastic_shear"][0].copy()
    assert np.all(ps > 0) and f.yielded == 0
    np.testing.assert_allclose(f["plastic_slip"][0], ps, rtol=1e-12)
    for ds in (3.0, 1.0, 0.6):  # within ps +- the remaining cohesion
        _, fs = f.load(0.0, ds)
        assert fs == pytest.approx(np.sum(KS * (ds - ps)), rel=1e-9)
    np.testing.assert_allclose(f["plastic_shear"][0], ps, rtol=1e-12)


# ----------------------------------------------------------------------------- brittle

def test_brittle_disables_each_spring_at_the_surface():
    """The brittle law is the reference one (tests/unit/test_springs.py): a spring fails at
    the cut-off and carries nothing after; the per-spring state is never read ((k, 0))."""
    f = Interface(BRITTLE)
    theta = 0.2
    fn, _ = f.load(0.45, theta=theta)
    d = _opening(0.45, theta)
    assert f["failed"][0] == 0b1100
    assert fn == pytest.approx(np.sum(np.where(KN * d >= SIG_T, 0.0, KN * d)), rel=1e-12)
    assert f["yielded"].shape == (1, 0) and f["plastic_normal"].shape == (1, 0)


# ----------------------------------------------------------------------------- job keys

SMALL = ("specimen.n_blocks=60", "specimen.width=0.05", "specimen.height=0.1")


def test_softening_needs_both_fracture_energies():
    from pdem.config import default_job
    from pdem.errors import InputError
    with pytest.raises(InputError) as err:
        default_job(['material.interface_law="softening"', "material.fracture_energy=100"])
    assert "shear_fracture_energy = 0" in str(err.value) and "fracture_energy = 100" not in str(err.value)


def test_a_fracture_energy_below_the_elastic_energy_at_strength_is_refused():
    from pdem.config import default_job
    from pdem.errors import InputError
    from pdem.run.validate import check_model
    job = default_job(SMALL + ('material.interface_law="softening"', "material.fracture_energy=1e-3",
                               "material.shear_fracture_energy=1000"))
    with pytest.raises(InputError) as err:
        check_model(job)
    text = str(err.value)
    assert "fracture_energy = 0.001" in text and "sigma_t^2 L / (2 E)" in text and "shear_fracture" not in text
    check_model(default_job(SMALL + ('material.interface_law="softening"', "material.fracture_energy=100",
                                     "material.shear_fracture_energy=1000")))
