"""Crack events under MPI (``mpirun -n P python -m pytest tests/mpi``): rows spread over the
ranks in any way (some ranks with none, all on one rank, ties) come out of the sample sort
in the order of one stable sort of them all, as contiguous slabs at their offsets;
checkpoint-events.bin and its digests, and the /events of results.h5 through either writer,
are those of one rank; a restart's ranks each check their share of the batches and read
their slab."""

import hashlib
import os
import tempfile

import numpy as np
import pytest

mpi4py = pytest.importorskip("mpi4py")
h5py = pytest.importorskip("h5py")
from mpi4py import MPI  # noqa: E402

from pdem.errors import InputError  # noqa: E402
from pdem.fields import EVENT_ORDER, EVENT_RECORD  # noqa: E402
from pdem.io import events as event_log  # noqa: E402
from pdem.io.results import ResultsWriter  # noqa: E402
from pdem.io.writer_choice import h5py_has_mpi  # noqa: E402
from pdem.parallel.rows import pack, pieces_to_root  # noqa: E402
from pdem.parallel.sort import sort_rows  # noqa: E402
from pdem.state.arrays import EVENT_KEYS  # noqa: E402
from pdem.state.events import EventBuffer  # noqa: E402

COMM = MPI.COMM_WORLD


@pytest.fixture(scope="module")
def folder():
    return COMM.bcast(tempfile.mkdtemp(prefix="pdem-events-") if COMM.rank == 0 else None, root=0)


def catalogue(n, seed=1, steps=40):
    """n events with unique keys (step, interface, kind, spring), the same on every rank."""
    rng = np.random.default_rng(seed)
    keys = rng.choice(steps * 60 * 5, size=n, replace=False)
    out = np.zeros(n, dtype=EVENT_RECORD)
    out["step"] = 1 + keys // 300
    out["interface"] = (keys // 5) % 60
    out["spring"] = keys % 5 - 1
    out["kind"] = out["spring"] < 0
    out["time"] = 1e-7 * out["step"]
    out["x"], out["y"] = rng.random(n), rng.random(n)
    out["mode"] = rng.integers(0, 2, size=n)
    return out


def share(n, how, seed=2):
    """Which rank holds each of n rows: random, all on the last rank, or none on rank 0."""
    rng = np.random.default_rng(seed)
    if how == "last":
        return np.full(n, COMM.size - 1)
    if how == "not-0" and COMM.size > 1:
        return rng.integers(1, COMM.size, size=n)
    return rng.integers(0, COMM.size, size=n)


def mine_of(rows, owner, seed=3):
    """This rank's rows, in a shuffled order."""
    mine = rows[owner == COMM.rank]
    return mine[np.random.default_rng(seed + COMM.rank).permutation(len(mine))]


def canonical(rows):
    return rows[np.lexsort(tuple(rows[k] for k in reversed(EVENT_ORDER)))]


@pytest.mark.parametrize("how", ["random", "last", "not-0"])
@pytest.mark.parametrize("n", [0, 1, 7, 3000])
def test_sample_sort_gives_contiguous_slabs_of_the_canonical_order(n, how):
    every = catalogue(n)
    got, off, total = sort_rows(COMM, mine_of(every, share(n, how)), EVENT_ORDER)
    offs = COMM.allgather((off, len(got)))
    assert total == n and offs[0][0] == 0
    assert all(a + m == b for (a, m), (b, _) in zip(offs, offs[1:])) and offs[-1][0] + offs[-1][1] == n
    assert np.array_equal(got, canonical(every)[off:off + len(got)])
    if n >= 1000:  # near-even shares, whoever held the rows
        assert max(m for _, m in offs) <= 1.5 * n / COMM.size + 2 * COMM.size


def test_ties_keep_the_rank_order_of_one_stable_sort():
    # equal keys (not events: these never repeat) go to one rank in rank order
    n = 600
    rows = np.zeros(n, dtype=[("a", np.int64), ("b", np.int64), ("src", np.int64)])
    rng = np.random.default_rng(9)
    rows["a"], rows["b"] = rng.integers(0, 3, size=n), rng.integers(0, 4, size=n)
    owner = share(n, "random")
    rows["src"] = owner
    mine = rows[owner == COMM.rank]
    got, off, _ = sort_rows(COMM, mine, ("a", "b"))
    ref = rows[np.argsort(owner, kind="stable")]  # concatenated in rank order
    ref = ref[np.lexsort((ref["b"], ref["a"]))]
    assert np.array_equal(got, ref[off:off + len(got)])


def test_pieces_reach_rank_0_in_rank_order_at_their_positions():
    rows = pack({"v": np.arange(10 * COMM.rank, 10 * COMM.rank + 3 * COMM.rank)})
    seen = [(at, p["v"].tolist()) for at, p in pieces_to_root(COMM, rows)]
    if COMM.rank == 0:
        flat = [v for q in range(COMM.size) for v in range(10 * q, 10 * q + 3 * q)]
        assert sum((vals for _, vals in seen), []) == flat
        at = [a for a, _ in seen]
        assert at == sorted(at) and all(flat[a] == vals[0] for a, vals in seen)
    else:
        assert seen == []


def test_the_events_file_and_its_digests_do_not_depend_on_the_rank_count(folder):
    every = catalogue(2500, seed=4)
    batches = [every[every["step"] <= 10], every[(every["step"] > 10) & (every["step"] <= 11)],
               every[every["step"] > 11]]
    par, one = os.path.join(folder, f"par-{COMM.size}"), os.path.join(folder, f"one-{COMM.size}")
    if COMM.rank == 0:
        os.makedirs(par)
        os.makedirs(one)
    COMM.Barrier()
    buf, log = EventBuffer(), event_log.EventLog()
    for k, batch in enumerate(batches):
        buf.append(mine_of(batch, share(len(batch), ("random", "last", "not-0")[k], seed=k)))
        event_log.append(COMM, buf, log, os.path.join(par, "checkpoint-events.bin"))
    assert log.logged == len(buf) and log.rows == len(every)
    ref = None
    if COMM.rank == 0:
        buf1, ref = EventBuffer(), event_log.EventLog()
        for batch in batches:
            buf1.append(batch)
            event_log.append(None, buf1, ref, os.path.join(one, "checkpoint-events.bin"))
        data = [open(os.path.join(d, "checkpoint-events.bin"), "rb").read() for d in (par, one)]
        assert data[0] == data[1]
        assert data[0][16:] == b"".join(canonical(b).tobytes() for b in batches)
        assert ref.batch_sha256 == [hashlib.sha256(canonical(b).tobytes()).digest() for b in batches]
        ref = (ref.batch_end, ref.batch_sha256)
    ref = COMM.bcast(ref, root=0)
    assert (log.batch_end, log.batch_sha256) == ref
    # a restart on this rank count: each rank checks its batches and reads its slab
    path = os.path.join(par, "checkpoint-events.bin")
    got = event_log.read(path, log.rows, log.batch_end, log.batch_sha256, "ck", COMM.rank, COMM.size)
    lo, hi = event_log.slab(log.rows, COMM.rank, COMM.size)
    assert len(got) == hi - lo
    parts = COMM.allgather(got)
    assert np.array_equal(np.concatenate(parts), np.concatenate([canonical(b) for b in batches]))
    # a changed byte in the last batch is found by the rank that checks it, and named on all
    COMM.Barrier()
    if COMM.rank == 0:
        raw = bytearray(open(path, "rb").read())
        raw[-3] ^= 1
        open(path, "wb").write(bytes(raw))
    COMM.Barrier()
    msg = ""
    try:
        event_log.read(path, log.rows, log.batch_end, log.batch_sha256, "ck", COMM.rank, COMM.size)
    except InputError as exc:
        msg = str(exc)
    msgs = [m for m in COMM.allgather(msg) if m]
    assert len(msgs) == 1 and f"events {log.batch_end[1]} to {log.rows - 1} do not match" in msgs[0]


class Stub:
    """What the writer's event flush reads of a simulation."""

    def __init__(self):
        self.events = EventBuffer()


@pytest.mark.parametrize("kind", ["mpio", "serial"])
def test_results_events_are_those_of_one_rank_through_either_writer(folder, kind):
    if kind == "mpio" and not h5py_has_mpi():
        pytest.skip("h5py built without MPI")
    out = os.path.join(folder, f"results-{kind}-{COMM.size}")
    if COMM.rank == 0:
        os.makedirs(out)
    COMM.Barrier()
    writer = ResultsWriter(out, COMM, kind)
    if writer.io:
        kw = dict(driver="mpio", comm=COMM) if writer.collective else {}
        writer.h5 = h5py.File(writer.part, "w", **kw)
    group = writer.h5.create_group("events") if writer.io else None
    for key in EVENT_KEYS:
        writer._dataset(group, key, (0,), EVENT_RECORD[key].newbyteorder("="), chunk=64)
    every = catalogue(1500, seed=6)
    sim = Stub()
    batches = [every[every["step"] <= 5], every[:0], every[(every["step"] > 5) & (every["step"] <= 30)],
               every[every["step"] > 30]]
    for k, batch in enumerate(batches):
        sim.events.append(mine_of(batch, share(len(batch), ("random", "last", "not-0", "random")[k], seed=k)))
        writer._events(sim)
    assert writer.events_written == len(every)
    if writer.io:
        writer.h5.close()
    COMM.Barrier()
    if COMM.rank == 0:
        with h5py.File(writer.part, "r") as h5:
            ref = np.concatenate([canonical(b) for b in batches])
            for key in EVENT_KEYS:
                assert np.array_equal(h5["events"][key][()], ref[key]), key
