"""The performance model of scaling/model.py: exact at its calibration point, halo bytes as
pdem counts them, efficiency falling with the rank count, the halo limit on strips."""

from __future__ import annotations

import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))))
from scaling import model  # noqa: E402

# a one-rank point as scaling.steps prints it (50,000 blocks, bonded)
POINT = {"blocks": 50000, "ranks": 1, "regime": "bonded", "time_per_step_s": 0.0125,
         "phases_per_rank_s": [{"ghosts": 5e-6, "interfaces": 0.0085, "contacts": 0.0009, "integration": 0.003}]}


def test_reproduces_its_calibration_point():
    cal = model.calibrate(POINT)
    assert model.predict(50000, 1, cal)["time_per_step_s"] == pytest.approx(0.0125, rel=1e-12)


def test_halo_bytes_match_the_measured_two_rank_run():
    # scaling/results/strong-bonded-100000.json: 81,360 B per step at P = 2
    r = model.predict(100000, 2, model.calibrate(POINT))
    assert r["halo_bytes_per_step"] == pytest.approx(81360, rel=0.1)


def test_efficiency_falls_with_ranks_and_strips_stop_at_the_halo():
    cal = model.calibrate(POINT)
    curve = model.efficiency_curve(1e6, cal, {"alpha": 2e-6, "beta": 10e9, "call": 3e-6})
    eff = [e for p, e, _ in curve if p > 1]
    assert all(a > b for a, b in zip(eff, eff[1:]))
    pmax = model.max_ranks(1e6)
    assert model.predict(1e6, pmax, cal)["feasible"] and not model.predict(1e6, pmax + 1, cal)["feasible"]


def test_history_sampling_grows_with_log_p_at_fixed_blocks_per_rank():
    # the fixed-point allreduce: one round of alpha + 10.8 kB / beta per doubling of P
    cal, net = model.calibrate(POINT), {"alpha": 2e-6, "beta": 10e9, "call": 3e-6}
    every = 50
    sample = {p: model.predict(10000 * p, p, cal, net, history_every=every)["times"]["sampling"]
              for p in (1, 2, 1024, 2048)}
    local = 10000 * model.HOST["sample_values_per_block"] * model.HOST["sample_value_s"] + model.HOST["sample_round_s"]
    assert sample[1] * every == pytest.approx(local, rel=1e-12)
    one_round = (net["alpha"] + model.HOST["sample_bytes"] / net["beta"]) / every
    assert sample[2] - sample[1] == pytest.approx(one_round + net["call"] / every, rel=1e-9)
    assert sample[2048] - sample[1024] == pytest.approx(one_round, rel=1e-9)
    assert model.HOST["sample_bytes"] == 19 * 71 * 8  # 19 history columns of N_SLOTS int64


def test_outside_the_step_every_cost_is_per_block_of_the_rank():
    from scaling.model import OUTSIDE, outside_step
    a, b = outside_step(1e8, 1024), outside_step(1e8, 2048)
    assert b["setup_s"] == pytest.approx(a["setup_s"] / 2)
    # 68 GiB of checkpoint: the file system, not the ranks, sets its write and read
    assert a["restart_s"] == b["restart_s"] == pytest.approx(a["checkpoint_bytes"] / OUTSIDE["file_system_bytes_per_s"])
    base = OUTSIDE["interpreter_bytes"]
    for phase, peak in a["peak_bytes_per_rank"].items():
        assert peak - base == pytest.approx(2 * (b["peak_bytes_per_rank"][phase] - base))
    assert a["checkpoint_bytes"] == b["checkpoint_bytes"] > 2 ** 36  # 10^8 blocks: about 68 GiB
    # the measured 10^7-block run on 4 ranks: a 2.41-2.53 GiB set-up, a 2.68-2.69 GiB frame per rank
    m = outside_step(1e7, 4)["peak_bytes_per_rank"]
    assert 2.45 * 2 ** 30 < m["setup"] < 2.6 * 2 ** 30 and 2.62 * 2 ** 30 < m["frame"] < 2.75 * 2 ** 30
