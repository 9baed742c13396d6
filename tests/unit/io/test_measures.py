"""The laboratory measurements of pdem.study.measures on synthetic curves with known answers."""

import numpy as np
import pytest

from pdem.study import measures as m


def bilinear(e_knee=1e-4, e_peak=2e-4, E=30e9, n=401):
    """Linear with modulus E to the knee, then a parabola to the peak at zero slope, then falling."""
    e = np.linspace(0.0, 3e-4, n)
    s_knee = E * e_knee
    a = E / (2.0 * (e_peak - e_knee))  # slope E at the knee, zero at the peak
    s = np.where(e <= e_knee, E * e, s_knee + E * (e - e_knee) - a * (e - e_knee) ** 2)
    s_peak = s_knee + E * (e_peak - e_knee) - a * (e_peak - e_knee) ** 2
    s = np.where(e <= e_peak, s, s_peak * (1.0 - (e - e_peak) / 1e-4))
    return e, s, s_knee, s_peak


def test_linear_part_recovers_the_modulus():
    e, s, _, _ = bilinear()
    slope, icpt = m.linear_part(s, e)
    assert slope == pytest.approx(30e9, rel=1e-9)
    assert abs(icpt) < 1e-3


def test_onset_is_where_the_curve_falls_five_percent_below_the_line():
    e, s, s_knee, s_peak = bilinear()
    # below the line by (a x^2) / (E e) = 0.05: solve for x past the knee
    E, e_knee, e_peak = 30e9, 1e-4, 2e-4
    a = E / (2.0 * (e_peak - e_knee))
    x = np.roots([a, -0.05 * E, -0.05 * E * e_knee]).max()
    expected = (s_knee + E * x - a * x * x) / s_peak
    assert m.onset_fraction(s, e) == pytest.approx(expected, abs=2e-3)
    # a straight line to the peak has no onset before it
    lin = np.linspace(0, 1, 50)
    assert m.onset_fraction(np.r_[lin, 0.5], np.r_[lin, 1.2]) == 1.0


def test_post_peak_displacement_and_lowest():
    d = np.linspace(0, 1e-3, 11)
    s = np.array([0, 5, 10, 8, 6, 4, 2, 1, 1, 0.5, 3.0])
    assert m.post_peak_displacement(d, s, 0.5) == pytest.approx(d[5] - d[2])
    assert m.post_peak_displacement(d, s, 0.01) is None
    assert m.lowest_after_peak(s) == pytest.approx(0.05)


def test_interior_strains_of_a_homogeneous_deformation():
    rng = np.random.default_rng(3)
    x0 = rng.uniform([0, 0], [0.15, 0.3], size=(400, 2))
    ey, ex = -1.5e-3, 0.3e-3
    x = x0 + np.c_[ex * x0[:, 0] + 1e-4, ey * x0[:, 1] - 2e-5]  # plus a rigid shift
    got = m.interior_strains(x0, x)
    assert got == pytest.approx((ey, ex), rel=1e-9)


def test_interior_modulus_and_strain_at_peak():
    ea = np.linspace(0, 2e-3, 21)
    curve = {"step": np.arange(21) * 100.0, "stress": 30e9 * ea * (1 - ea / 4e-3), "axial": ea,
             "lateral": 0.2 * ea}
    curve["stress"][-1] = 0.0  # past the peak
    E, nu = m.interior_modulus(curve)
    assert nu == pytest.approx(0.2, rel=1e-9)
    assert 0.8 * 30e9 < E < 30e9
    assert m.strain_at_peak(curve, 150.0) == pytest.approx(1.5e-4)
    with pytest.raises(ValueError, match="fewer than two"):
        m.interior_modulus({k: v[:3] for k, v in curve.items()})


def test_crack_zones_counts_and_shares():
    from pdem.fields import CRACKED_SHEAR, CRACKED_TENSION, INTACT
    pos = np.array([[0.0, 0.0], [0.0, 0.3], [0.1, 0.15], [0.1, 0.16], [0.05, 0.02], [0.06, 0.03]])
    ifaces = {"block_a": np.array([0, 2, 4, 4]), "block_b": np.array([1, 3, 5, 5]),
              "tangent": np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0] / np.sqrt(2), [1.0, 0.0]])}
    mode = np.array([CRACKED_TENSION, CRACKED_TENSION, CRACKED_SHEAR, INTACT])
    z = m.crack_zones(ifaces, pos, mode)
    # crack 0 mid-height (0.15), crack 1 at 0.155 (middle, vertical), crack 2 at 0.025 (end, 45 deg, shear)
    assert z["middle"]["cracks"] == 2 and z["ends"]["cracks"] == 1
    assert z["ends"]["inclined_share"] == 1.0 and z["ends"]["shear_share"] == 1.0
    assert z["middle"]["inclined_share"] == 0.0
    assert z["middle"]["mean_angle_deg"] == pytest.approx(45.0)
