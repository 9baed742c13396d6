"""Group-loaded tests (pdem/state/gauges.py): the load group, the CMOD gauge, the work of fracture
from known curves, the job keys' errors, and a short run of a coarse notched beam."""

import math

import numpy as np
import pytest

from pdem import api
from pdem.state import gauges
from pdem.config import build_job
from pdem.run import sampling
from pdem.errors import InputError
from pdem.state.model import build_model

# a coarse notched beam (120 x 30 mm, notch 3 x 10 mm, 150 blocks) with local damping, loaded fast
# (0.2 m/s: far from quasi-static, but the load falls to half its peak within ~2,000 steps)
BEAM = {
    "specimen": {"outline": "notched-beam", "width": 0.12, "height": 0.03, "notch_width": 0.003,
                 "notch_depth": 0.01, "n_blocks": 150},
    "loading": {"test": "none", "ramp_time": 2e-5, "stop_fraction": 0.5},
    "solver": {"max_steps": 6000, "damping": "local"},
    "output": {"cmod_points": [[0.056, 0.0], [0.064, 0.0]], "history_every": 20, "frame_every": 2000},
    "groups": [
        {"name": "left", "near": [0.005, 0.0], "count": 2, "fixed": True},
        {"name": "right", "near": [0.115, 0.0], "count": 2, "fixed": True, "components": "y"},
        {"name": "load", "near": [0.06, 0.03], "count": 2, "velocity": [0.0, -0.2], "components": "y"},
    ],
}


def beam(groups=None, **sections):
    data = {k: dict(v) for k, v in BEAM.items() if k != "groups"}
    for name, vals in sections.items():
        data.setdefault(name, {}).update(vals)
    data["groups"] = [dict(g) for g in (BEAM["groups"] if groups is None else groups)]
    return build_job(data, source="beam.toml")


# ------------------------------------------------------------------ work of fracture
def test_work_of_fracture_of_a_triangle():
    """P rises linearly to P0 at d1 and falls linearly to 0 at d2: the area is P0 d2 / 2, and
    up to the first sample below a fraction f of the peak it is that less the tail beyond it."""
    p0, d1, d2 = 4.0e4, 1.0e-5, 5.0e-5
    d = np.linspace(0.0, d2, 501)
    p = np.where(d <= d1, p0 * d / d1, p0 * (d2 - d) / (d2 - d1))
    w, separated = gauges.work_of_fracture(d, p, 0.0)
    assert not separated and w == pytest.approx(0.5 * p0 * d2, rel=1e-12)
    w, separated = gauges.work_of_fracture(d, p, 0.25)
    k = gauges.separation_index(p, 0.25)
    assert separated and p[k] < 0.25 * p0 <= p[k - 1] and d[k] > d1
    tail = 0.5 * p[k] * (d2 - d[k])
    assert w == pytest.approx(0.5 * p0 * d2 - tail, rel=1e-12)


def test_separation_needs_a_fall_below_the_fraction_after_the_peak():
    p = np.array([0.0, 1.0, 3.0, 2.0, 1.0, 0.5, 0.2])
    assert gauges.separation_index(p, 0.25) == 5  # the first sample after the peak below 0.75
    assert gauges.separation_index(p, 0.1) == 6
    assert gauges.separation_index(p, 0.05) == -1  # never below 0.15
    assert gauges.separation_index(p, 0.0) == -1
    assert gauges.separation_index(np.zeros(4), 0.5) == -1  # no positive peak
    w, sep = gauges.work_of_fracture(np.arange(7.0), p, 0.25)
    assert sep and w == pytest.approx(0.5 + 2.0 + 2.5 + 1.5 + 0.75)


def test_separation_over_several_samples_ignores_a_dip():
    """With stop_samples = k the load must stay below the fraction for k samples: a one-sample
    dip (a dynamic oscillation) does not separate, and W_F runs to the k-th sample."""
    p = np.array([0.0, 2.0, 4.0, 3.0, 0.1, 2.5, 2.0, 0.3, 0.2, 0.1, 0.05])
    assert gauges.separation_index(p, 0.1, 1) == 4  # the dip
    assert gauges.separation_index(p, 0.1, 3) == 9
    assert gauges.separation_index(p, 0.1, 5) == -1
    w, sep = gauges.work_of_fracture(np.arange(11.0), p, 0.1, 3)
    assert sep and w == pytest.approx(float(np.sum(0.5 * (p[1:10] + p[:9]))))
    job = beam(loading={"stop_fraction": 0.1, "stop_samples": 3})
    hist = {"step": list(range(11)), "load": list(p)}
    reasons = [sampling.stop_reason(job, False, {"step": j, "load": p[j]}, j, 0.0, 0.0, 4.0, 2,
                                    {k: v[:j + 1] for k, v in hist.items()}) for j in range(3, 11)]
    assert reasons == [""] * 6 + ["softened", "softened"]  # first at sample 9, as separation_index
    with pytest.raises(InputError, match=r"\[loading\] stop_samples = 0: must be >= 1"):
        beam(loading={"stop_samples": 0})


def test_ligament_and_summary_of_a_synthetic_history():
    job = beam(specimen={"thickness": 0.1}, loading={"stop_fraction": 0.1})
    assert gauges.ligament_area(job, 0.03) == pytest.approx((0.03 - 0.01) * 0.1)
    d = np.linspace(0.0, 4e-5, 41)
    p = np.where(d <= 1e-5, 1e3 * d / 1e-5, 1e3 * (4e-5 - d) / 3e-5)
    s = gauges.summary(job, {"load": p, "deflection": d, "cmod": 2 * d}, 0.03)
    assert s["load_group"] == "load" and s["peak_load_N"] == 1e3 and s["deflection_at_peak_m"] == d[10]
    assert s["cmod_at_peak_m"] == 2 * d[10] and s["separated"]
    assert s["specific_fracture_energy_J_per_m2"] == pytest.approx(s["work_of_fracture_J"] / 0.002)


# ------------------------------------------------------------------ the gauge
def test_cmod_is_the_change_of_distance():
    g = gauges.CmodGauge((0, 1), np.array([[0.0, 0.0], [0.01, 0.0]]), np.zeros((2, 2)))
    assert gauges.cmod(g, (0.0, 0.0, 0.0, 0.0)) == 0.0
    assert gauges.cmod(g, (-1e-6, 0.0, 2e-6, 0.0)) == pytest.approx(3e-6, rel=1e-12)
    a = 0.3  # a rigid rotation of both points about the first does not open the gauge
    u2 = (0.01 * (math.cos(a) - 1.0), 0.01 * math.sin(a))
    assert abs(gauges.cmod(g, (0.0, 0.0, *u2))) < 1e-17
    assert gauges.cmod(g, (0.0, 0.0, 0.0, 1e-3)) == pytest.approx(math.hypot(0.01, 1e-3) - 0.01, rel=1e-12)


def test_gauge_attaches_each_point_to_the_block_that_holds_it():
    m = build_model(beam())
    g = m.cmod_gauge
    assert g.block_id[0] != g.block_id[1]
    for gid, pt in zip(g.block_id, g.points):
        poly = m.asm.polygon(gid)
        assert gauges._holds(poly, pt, 1e-12)
    assert np.allclose(m.blocks.initial_position[list(g.block_id)] + g.offset, g.points, rtol=0, atol=1e-15)
    assert m.load_group == gauges.LoadGroup(2, "load", (0.0, -1.0))


def test_load_group_default_and_by_name():
    two = BEAM["groups"] + [{"name": "other", "near": [0.03, 0.03], "velocity": [0.0, -0.1]}]
    assert gauges.load_group(beam()).name == "load"
    assert gauges.load_group(beam(groups=two)) is None  # two velocity groups and no name: not group-loaded
    assert gauges.history_fields(beam(groups=two)) == ("cmod",)
    named = beam(groups=two, loading={"load_group": "other"})
    assert gauges.load_group(named).name == "other"
    assert gauges.history_fields(named) == ("load", "deflection", "cmod")
    assert gauges.load_group(beam(loading={"test": "compression"}, groups=BEAM["groups"])) is None


# ------------------------------------------------------------------ bad keys
@pytest.mark.parametrize("sections, expected", [
    ({"loading": {"load_group": "lod"}},
     "beam.toml: [loading] load_group = 'lod': no [[groups]] table of that name (groups: left, right, load); "
     "did you mean 'load'?"),
    ({"loading": {"load_group": "left"}},
     "beam.toml: [loading] load_group = 'left': groups[0] is a fixed group; expected a velocity group"),
    ({"loading": {"load_group": "load", "test": "compression"}},
     "beam.toml: [loading] load_group = 'load': names the load of a group-loaded test, and test = 'compression'"),
    ({"output": {"cmod_points": [[0.05, 0.0]]}},
     "beam.toml: [output] cmod_points = [[0.05, 0.0]]: 1 point; expected two points [[x1, y1], [x2, y2]]"),
    ({"output": {"cmod_points": [[0.05, 0.0], [0.05, 0.0]]}},
     "beam.toml: [output] cmod_points = [[0.05, 0.0], [0.05, 0.0]]: the two points coincide"),
    ({"output": {"cmod_points": [0.05, 0.0]}}, "beam.toml: [output] cmod_points = [0.05, 0.0]: expected a list of points"),
    ({"loading": {"load_group": 3}}, "beam.toml: [loading] load_group = 3: expected a string"),
])
def test_bad_keys_are_one_line_errors(sections, expected):
    with pytest.raises(InputError) as exc:
        beam(**sections)
    assert any(m.startswith(expected) for m in exc.value.messages), exc.value.messages


def test_a_zero_velocity_load_group_is_refused():
    groups = BEAM["groups"][:2] + [dict(BEAM["groups"][2], velocity=[0.0, 0.0])]
    with pytest.raises(InputError, match=r"load_group = 'load': groups\[2\]\.velocity = \[0\.0, 0\.0\]: the load"):
        beam(groups=groups, loading={"load_group": "load"})


@pytest.mark.parametrize("points, expected", [
    ([[0.06, 0.005], [0.064, 0.0]], r"cmod_points\[0\] = \[0\.06, 0\.005\]: outside the specimen"),  # in the notch
    ([[0.056, 0.0], [0.2, 0.01]], r"cmod_points\[1\] = \[0\.2, 0\.01\]: outside the specimen"),
    ([[0.0561, 0.0], [0.0562, 0.0]], r"cmod_points = .*: both points lie in block \d+"),
])
def test_gauge_points_must_lie_in_two_blocks(points, expected):
    with pytest.raises(InputError, match=r"^beam\.toml: \[output\] " + expected):
        build_model(beam(output={"cmod_points": points}))


# ------------------------------------------------------------------ a short run
def test_coarse_beam_has_a_peak_load_and_an_opening_crack_mouth(tmp_path):
    result = api.run(beam(), out_dir=str(tmp_path / "beam"))
    s, h = result.summary, result.history
    assert s["load_group"] == "load" and s["peak_load_N"] > 1e3 and s["deflection_at_peak_m"] > 0
    assert s["cmod_at_peak_m"] > 0 and s["stop_reason"] == "softened" and s["separated"]
    assert s["peak_stress_Pa"] == 0.0  # no platens
    load, cmod = np.asarray(h["load"]), np.asarray(h["cmod"])
    assert np.array_equal(load, -np.asarray(h["group_load_fy"]))  # along the velocity (0, -1)
    assert np.array_equal(np.asarray(h["deflection"]), -np.asarray(h["group_load_uy"]))
    assert cmod[-1] > 2 * s["cmod_at_peak_m"]  # the crack mouth opens after the peak
    assert np.all(np.diff(cmod[np.argmax(load):]) > 0)
    assert load[-1] < 0.5 * s["peak_load_N"] <= load[-2]  # stopped at separation
    w, _ = gauges.work_of_fracture(h["deflection"], load, 0.5)
    assert s["work_of_fracture_J"] == w > 0
    res = api.read_results(str(tmp_path / "beam"))
    assert res.group_loaded and np.array_equal(res.load, load) and np.array_equal(res.cmod, cmod)
    assert res.frame_deflections is not None and res.frame_deflections[-1] == res.deflection[-1]


def test_a_restart_keeps_the_peak_load_and_the_stop(tmp_path):
    """The peak load is not a checkpointed scalar: a resumed run takes it from the restored
    history and stops, sums and summarises as the uninterrupted run does."""
    whole = api.run(beam(loading={"stop_samples": 3}), out_dir=str(tmp_path / "whole"))
    first = api.run(beam(loading={"stop_samples": 3}, solver={"max_steps": 900}, output={"frame_every": 0}),
                    out_dir=str(tmp_path / "part"))
    assert first.summary["stop_reason"] == "max_steps" and first.summary["peak_load_N"] > 0
    again = api.run(beam(loading={"stop_samples": 3}), out_dir=str(tmp_path / "part"),
                    restart=str(tmp_path / "part" / "checkpoint.h5"))
    for key in ("load", "deflection", "cmod"):
        assert np.array_equal(np.asarray(again.history[key]), np.asarray(whole.history[key])), key
    for key in ("stop_reason", "steps", "peak_load_N", "deflection_at_peak_m", "work_of_fracture_J", "state_sha256"):
        assert again.summary[key] == whole.summary[key], key
    # the gauge is the checkpoint's (a restart builds no assembly): other points are refused
    moved = beam(loading={"stop_samples": 3}, output={"cmod_points": [[0.05, 0.0], [0.07, 0.0]]})
    with pytest.raises(InputError, match=r"cmod_points = \[\[0.05, 0.0\], \[0.07, 0.0\]\] differ from the "
                                         r"checkpoint's gauge \(\[\[0.056, 0.0\], \[0.064, 0.0\]\]\)"):
        api.run(moved, restart=str(tmp_path / "part" / "checkpoint.h5"))
