"""checkpoint-events.bin (`pdem.io.events`): batches appended at each checkpoint, read back
and checked, rows past a checkpoint's count cut off, a new folder started from the events
a run restored, and one-line refusals of a missing, short or changed file."""

import os

import numpy as np
import pytest

from pdem.errors import InputError
from pdem.io import events as ev
from pdem.fields import EVENT_RECORD as RECORD
from pdem.state.arrays import EVENT_KEYS
from pdem.state.events import EventBuffer


def recorded(n, step0=1):
    """An event buffer as `Simulation.events` holds it: n events, two per step."""
    steps = step0 + np.arange(n) // 2
    rows = np.zeros(n, dtype=RECORD)
    cols = {"step": steps, "time": 1e-7 * steps, "interface": np.arange(n)[::-1] % 9, "spring": np.arange(n) % 4,
            "x": np.linspace(0, 1, n), "y": np.ones(n), "mode": np.arange(n) % 2, "kind": np.zeros(n, dtype=int)}
    for k in EVENT_KEYS:
        rows[k] = cols[k]
    return EventBuffer(rows)


def grow(events, more):
    events.append(more.rows())


def test_batches_append_and_read_back_in_canonical_order(tmp_path):
    path = str(tmp_path / "checkpoint-events.bin")
    events, log = recorded(6), ev.EventLog()
    ev.append(None, events, log, path)
    first = (log.rows, list(log.batch_end))
    grow(events, recorded(4, step0=10))
    ev.append(None, events, log, path)
    ev.append(None, events, log, path)  # nothing new: no empty batch
    assert first == (6, [6]) and log.rows == 10 and log.batch_end == [6, 10] and log.logged == 10
    rows = ev.read(path, 10, log.batch_end, log.batch_sha256, "ck")
    assert np.array_equal(rows, ev.canonical(rows)) and list(rows["step"][:2]) == [1, 1]
    assert os.path.getsize(path) == len(ev.MAGIC) + 10 * ev.RECORD.itemsize == 16 + 500
    # the first checkpoint's view: its count and batches only
    assert len(ev.read(path, 6, log.batch_end[:1], log.batch_sha256[:1], "ck")) == 6


def test_rows_past_the_checkpoint_are_cut_off_and_a_new_folder_starts_from_the_restored(tmp_path):
    path = str(tmp_path / "checkpoint-events.bin")
    events, log = recorded(6), ev.EventLog()
    ev.append(None, events, log, path)
    # a later write that was killed left rows past the checkpoint's 6
    with open(path, "ab") as fh:
        fh.write(b"\x01" * 77)
    restored = ev.EventLog(path=path, rows=6, batch_end=list(log.batch_end), batch_sha256=list(log.batch_sha256),
                           logged=6)
    grow(events, recorded(2, step0=20))
    ev.append(None, events, restored, path)
    assert os.path.getsize(path) == 16 + 8 * ev.RECORD.itemsize
    assert len(ev.read(path, 8, restored.batch_end, restored.batch_sha256, "ck")) == 8
    # a restart into another folder: that folder's file starts with the restored events
    other = str(tmp_path / "other.bin")
    again = ev.EventLog(path=path, rows=8, batch_end=list(restored.batch_end),
                        batch_sha256=list(restored.batch_sha256), logged=8)
    grow(events, recorded(2, step0=30))
    ev.append(None, events, again, other)
    assert again.path == other and again.rows == 10
    assert np.array_equal(ev.read(other, 8, restored.batch_end, restored.batch_sha256, "ck"),
                          ev.read(path, 8, restored.batch_end, restored.batch_sha256, "ck"))
    assert not os.path.exists(other + ".part")


def test_missing_short_or_changed_files_are_refused_in_one_line(tmp_path):
    path = str(tmp_path / "checkpoint-events.bin")
    events, log = recorded(6), ev.EventLog()
    ev.append(None, events, log, path)
    assert len(ev.read(str(tmp_path / "nope"), 0, [], [], "ck")) == 0  # no events: no file needed
    with pytest.raises(InputError, match="missing; it holds the 6 crack events up to ck"):
        ev.read(str(tmp_path / "nope"), 6, log.batch_end, log.batch_sha256, "ck")
    with pytest.raises(InputError, match="5 crack events, ck needs 6"):
        os.truncate(path, 16 + 5 * ev.RECORD.itemsize)
        ev.read(path, 6, log.batch_end, log.batch_sha256, "ck")
    ev.append(None, recorded(6), ev.EventLog(), path)
    data = bytearray(open(path, "rb").read())
    data[40] ^= 1
    open(path, "wb").write(bytes(data))
    with pytest.raises(InputError, match="corrupted events file"):
        ev.read(path, 6, log.batch_end, log.batch_sha256, "ck")
    open(path, "wb").write(b"x" * 100)
    with pytest.raises(InputError, match="not a pdem events file"):
        ev.read(path, 1, [1], [b"0" * 32], "ck")
