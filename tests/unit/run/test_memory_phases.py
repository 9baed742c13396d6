"""pdem.memory: peak RSS per phase, each phase its own (the high-water mark reset between them)."""

import numpy as np
import pytest

from pdem import memory

MB = 1 << 20


def touch(nbytes):
    a = np.ones(nbytes // 8)
    return float(a[::4096].sum())  # every page written; freed on return


def test_each_phase_has_its_own_peak():
    ph = memory.Phases()
    if not ph.exact:
        pytest.skip("this system cannot reset the resident high-water mark")
    base = memory.interpreter_bytes()
    with ph("setup"):
        touch(200 * MB)
    with ph("run"):
        touch(20 * MB)
        with ph("frame"):
            touch(120 * MB)
        touch(20 * MB)
    # setup held 200 MB more than the process, the frame 120 MB, the run itself only 20 MB
    assert ph.peaks["setup"] > base + 180 * MB
    assert base + 100 * MB < ph.peaks["frame"] < ph.peaks["setup"]
    assert ph.peaks["run"] < base + 80 * MB
    assert ph.process_peak >= ph.peaks["setup"]


def test_a_phase_entered_again_keeps_its_largest_peak():
    ph = memory.Phases()
    if not ph.exact:
        pytest.skip("this system cannot reset the resident high-water mark")
    base = memory.interpreter_bytes()
    for n in (30, 150, 30):
        with ph("frame"):
            touch(n * MB)
    assert ph.peaks["frame"] > base + 120 * MB
    assert set(ph.snapshot()) == {"frame"}


def test_peak_is_at_least_the_present_rss():
    assert memory.peak_bytes() >= memory.interpreter_bytes() > 0


def test_a_run_reports_its_peak_rss_per_phase(tmp_path):
    """summary.json's memory: each phase's peak per rank (set-up, run, frames, checkpoints), the
    whole run's peak at least as large as every phase's, the RSS at the start below them."""
    import os

    from pdem import api
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
    job = api.load_job(os.path.join(root, "jobs", "paper-tension.toml"),
                       overrides=["specimen.n_blocks=60", "solver.max_steps=400", "output.checkpoint_every=200"])
    # a process whose heap has free holes between live arrays (as after earlier work): the
    # start counts what the process holds, not the holes a phase's trim gives back
    held = [np.ones(1000) for _ in range(30000)][1::2]
    mem = api.run(job, out_dir=str(tmp_path / "o")).summary["memory"]
    del held
    by = mem["peak_rss_bytes_per_rank_by_phase"]
    assert list(by) == ["setup", "run", "frame", "checkpoint"]
    start, peak = mem["start_rss_bytes_per_rank"][0], mem["peak_rss_bytes_per_rank"][0]
    assert all(start <= v[0] <= peak for v in by.values())
    assert peak == max(v[0] for v in by.values()) or not mem["rss_by_phase_exact"]
    assert mem["rss_bytes_per_block_by_phase"]["run"] == by["run"][0] / 60


def _rss():
    return memory.interpreter_bytes()


def test_zeros_are_zeros_of_the_shape_and_type_asked():
    for shape, dtype in (((5,), np.int8), ((3, 2), float), ((300_000, 2), np.float64), ((2_000_000,), np.int32),
                         ((0, 4), float), ((10_000, 0), float)):
        a = memory.zeros(shape, dtype)
        assert a.shape == shape and a.dtype == np.dtype(dtype) and a.flags.c_contiguous and a.flags.writeable
        assert not a.any()
        if a.size:
            a.reshape(-1)[-1] = 1  # writable through to the end
            assert a.sum() == 1
    assert memory.zeros(7).shape == (7,)


def test_large_zeros_take_memory_only_where_written():
    if not memory.Phases().exact:
        pytest.skip("no /proc/self/status here")
    n = 64 * MB
    before = _rss()
    a = memory.zeros(n, np.uint8)
    assert not a[::4096].any()  # read: the system's zero pages, none of this process's
    read = _rss()
    a[: n // 2] = 1  # half written: half resident
    half = _rss()
    assert read - before < 8 * MB
    assert half - before > 24 * MB
    del a
    assert _rss() - before < 8 * MB  # unmapped whole when freed
    assert memory.zeros(1000).base is None  # an ordinary np.zeros below the bound
