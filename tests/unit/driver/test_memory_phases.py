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
    with ph("setup"):
        touch(200 * MB)
    with ph("run"):
        touch(20 * MB)
        with ph("frame"):
            touch(120 * MB)
        touch(20 * MB)
    base = memory.interpreter_bytes()
    # setup held 200 MB more than the process, the frame 120 MB, the run itself only 20 MB
    assert ph.peaks["setup"] > base + 180 * MB
    assert base + 100 * MB < ph.peaks["frame"] < ph.peaks["setup"]
    assert ph.peaks["run"] < base + 80 * MB
    assert ph.process_peak >= ph.peaks["setup"]


def test_a_phase_entered_again_keeps_its_largest_peak():
    ph = memory.Phases()
    if not ph.exact:
        pytest.skip("this system cannot reset the resident high-water mark")
    for n in (30, 150, 30):
        with ph("frame"):
            touch(n * MB)
    assert ph.peaks["frame"] > memory.interpreter_bytes() + 120 * MB
    assert set(ph.snapshot()) == {"frame"}


def test_peak_is_at_least_the_present_rss():
    assert memory.peak_bytes() >= memory.interpreter_bytes() > 0
