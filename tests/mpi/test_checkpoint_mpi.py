"""checkpoint.h5 under MPI: run under ``mpirun -n P python -m pytest tests/mpi``.

A checkpoint written on P ranks, collectively (mpio) or through the serial fallback, is the
one a single rank writes, dataset by dataset (only the ``n_ranks`` and ``writer``
attributes differ), and so is its checkpoint-events.bin; a restart 1 -> P and P -> 1 ends
bitwise where the uninterrupted run ends, events included; every chunk of rows is checked
when it is read, and a corrupted one is refused with one line on every rank. Collectives
come before any rank-local assertion.
"""

import os
import shutil
import tempfile

import numpy as np
import pytest

mpi4py = pytest.importorskip("mpi4py")
h5py = pytest.importorskip("h5py")
from mpi4py import MPI  # noqa: E402

from pdem.config import default_job  # noqa: E402
from pdem.errors import InputError  # noqa: E402
from pdem.io import checkpoint  # noqa: E402
from pdem.parallel import rows  # noqa: E402
from pdem.io.checkpoint import read_checkpoint
from pdem.io.checkpoint_write import write_checkpoint  # noqa: E402
from pdem.io.events import RECORD  # noqa: E402
from pdem.io.restart import load_checkpoint  # noqa: E402
from pdem.run.simulation import Simulation  # noqa: E402

COMM = MPI.COMM_WORLD
# a fast frictional compression: springs fail from about step 1300, cracks follow
JOB = ["specimen.n_blocks=240", "specimen.width=0.09", "specimen.height=0.18", "loading.platens='frictional'",
       "contact.friction_model='spring'", "loading.strain_rate=5.0", "loading.stop_fraction=0",
       "output.history_every=50"]
HALF, FULL = 2000, 2600
TINY = 7  # rows per chunk: 35 block chunks, many interface chunks
INFO = {"n_ranks", "writer"}


def job(steps):
    return default_job(JOB + [f"solver.max_steps={steps}"])


def inject_contacts(sim):
    """History on some candidate pairs (every copy of a pair gets the same, by its key), so
    that the contact tables are not empty: the runs here end before blocks that share no
    interface touch."""
    c = sim.contacts
    pick = c.key % 5 == 0
    c.amax[pick] = 1e-12 * (c.key[pick] % 97 + 1)
    c.fnmax[pick] = 1.0 + c.key[pick] % 13
    c.ut[pick, 0] = 1e-9 * (c.key[pick] % 7)  # (m, 1) under friction_model = 'spring'


def contact_history(sim):
    """(key, amax, fnmax, ut) of every touching pair, over all ranks, by key (collective)."""
    c, no = sim.contacts, sim.model.blocks.n_owned
    own = (c.amax > 0) & (c.ia < no)
    parts = COMM.allgather(tuple(a[own] for a in (c.key, c.amax, c.fnmax, c.ut))) if sim.comm else \
        [tuple(a[own] for a in (c.key, c.amax, c.fnmax, c.ut))]
    cat = [np.concatenate([p[i] for p in parts]) for i in range(4)]
    order = np.argsort(cat[0])
    return [a[order] for a in cat]


@pytest.fixture(scope="module")
def folder():
    path = COMM.bcast(tempfile.mkdtemp(prefix="pdem-ckpt-") if COMM.rank == 0 else None)
    yield path
    COMM.Barrier()
    if COMM.rank == 0:
        shutil.rmtree(path, ignore_errors=True)


def where(folder, name):
    d = os.path.join(folder, name)
    if COMM.rank == 0:
        os.makedirs(d, exist_ok=True)
    COMM.Barrier()
    return os.path.join(d, "checkpoint.h5")


@pytest.fixture(scope="module")
def written(folder):
    """Checkpoints at step HALF: of one rank (on rank 0) and of P ranks, plain and with
    contact history injected, through each writer and with tiny chunks."""
    ser = Simulation(job(HALF))
    ser.run()
    par = Simulation(job(HALF), comm=COMM)
    par.run()
    paths = {name: where(folder, name) for name in ("one", "par", "one-inj", "par-inj", "serial-inj", "one-tiny",
                                                    "par-tiny", "one-pieces", "par-pieces", "serial-pieces")}
    if COMM.rank == 0:
        write_checkpoint(ser.snapshot(), paths["one"])
    write_checkpoint(par.snapshot(), paths["par"])
    inject_contacts(ser)
    inject_contacts(par)
    if COMM.rank == 0:
        write_checkpoint(ser.snapshot(), paths["one-inj"])
        write_checkpoint(ser.snapshot(), paths["one-tiny"], chunk_rows=TINY)
    write_checkpoint(par.snapshot(), paths["par-inj"])
    write_checkpoint(par.snapshot(), paths["serial-inj"], writer="serial")
    write_checkpoint(par.snapshot(), paths["par-tiny"], chunk_rows=TINY)
    old, rows.PIECE_ROWS = rows.PIECE_ROWS, 2 * TINY  # routed two chunks at a time
    try:
        if COMM.rank == 0:
            write_checkpoint(ser.snapshot(), paths["one-pieces"], chunk_rows=TINY)
        write_checkpoint(par.snapshot(), paths["par-pieces"], chunk_rows=TINY)
        write_checkpoint(par.snapshot(), paths["serial-pieces"], chunk_rows=TINY, writer="serial")
    finally:
        rows.PIECE_ROWS = old
    COMM.Barrier()
    return paths, contact_history(ser), len(ser.events["step"])


def datasets(path):
    out = {}
    with h5py.File(path, "r") as h5:
        out.update({f"@{k}": v for k, v in h5.attrs.items() if k not in INFO})
        h5.visititems(lambda name, obj: out.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
    return out


def test_the_file_does_not_depend_on_the_rank_count_or_the_writer(written):
    paths, _, n_events = written
    if COMM.rank == 0:
        for a, b in (("one", "par"), ("one-inj", "par-inj"), ("one-inj", "serial-inj"), ("one-tiny", "par-tiny"),
                     ("one-tiny", "one-pieces"), ("one-tiny", "par-pieces"), ("one-tiny", "serial-pieces")):
            da, db = datasets(paths[a]), datasets(paths[b])
            assert sorted(da) == sorted(db), (a, b)
            for key in da:
                assert np.array_equal(da[key], db[key]), (a, b, key)
            logs = [open(os.path.join(os.path.dirname(paths[x]), "checkpoint-events.bin"), "rb").read() for x in (a, b)]
            assert logs[0] == logs[1]
        one = datasets(paths["one-inj"])
        assert one["@events_count"] == n_events > 0
        assert one["@n_contacts"] == len(one["contacts/key"]) > 0
        assert len(logs[0]) == 16 + n_events * RECORD.itemsize
        with h5py.File(paths["par"], "r") as h5:
            assert h5.attrs["n_ranks"] == COMM.size
            assert h5.attrs["writer"] == ("mpio" if COMM.size > 1 and h5py.get_config().mpi else "serial")
        with h5py.File(paths["serial-inj"], "r") as h5:
            assert h5.attrs["writer"] == "serial"


def test_tiny_chunks_every_chunk_checked(written):
    paths, _, _ = written
    if COMM.rank == 0:
        ck = read_checkpoint(paths["par-tiny"])
        n, k = int(ck["attrs"]["n_blocks"]), int(ck["attrs"]["n_interfaces"])
        with h5py.File(paths["par-tiny"], "r") as h5:
            assert h5["digests/blocks"].shape == (-(-n // TINY), 32) and h5["digests/blocks"].shape[0] > 30
            assert h5["digests/interfaces"].shape == (-(-k // TINY), 32)
            assert h5["digests/contact_count"][()].sum() == ck["attrs"]["n_contacts"] > 0


@pytest.mark.parametrize("name", ["one-inj", "par-inj", "par-tiny"])
def test_contact_history_reaches_the_owners_of_both_blocks(written, name):
    """Every rank gets the history of the pairs with a block it owns (and only those)."""
    paths, expected, _ = written
    ck = load_checkpoint(paths[name], COMM, job(FULL))
    key = ck.contacts[0]
    n = ck.n_blocks
    b = ck.model.blocks
    owned = set(b.block_id[:b.n_owned].tolist())
    mine = np.array([(int(x) // n in owned) or (int(x) % n in owned) for x in expected[0]], dtype=bool)
    parts = COMM.allgather(tuple(ck.contacts))
    cat = [np.concatenate([p[i] for p in parts]) for i in range(4)]
    _, first = np.unique(cat[0], return_index=True)
    for a, got in zip(expected, cat):
        assert np.array_equal(a, got[first]), name
    assert np.array_equal(key, expected[0][mine])
    for a, got in zip(expected, ck.contacts):
        assert np.array_equal(a[mine], got)


@pytest.fixture(scope="module")
def reference():
    sim = Simulation(job(FULL))
    sim.run()
    ev, _ = sim.gathered_events(0, root_only=False)
    return sim.state_sha256(), sim.history, ev


@pytest.mark.parametrize("source, comm", [("one", COMM), ("par", None), ("par", COMM)],
                         ids=["1-to-P", "P-to-1", "P-to-P"])
def test_restart_is_bitwise(written, reference, source, comm):
    paths, _, _ = written
    sim = Simulation(job(FULL), comm=comm, checkpoint=paths[source])
    assert sim.step_count == HALF
    sim.run()
    sha = sim.state_sha256()
    ev, _ = sim.gathered_events(0, root_only=False)
    ref_sha, ref_hist, ref_ev = reference
    assert sha == ref_sha
    for key, values in ref_hist.items():
        assert np.array_equal(np.asarray(values), np.asarray(sim.history[key])), key
    assert len(ref_ev["step"]) > 0
    for key in ref_ev:
        assert np.array_equal(ref_ev[key], ev[key]), key


def spoil(paths, folder, name, change):
    """A copy of checkpoint ``name`` (and its events file) with ``change(h5)`` applied."""
    path = where(folder, f"spoilt-{name}-{change.__name__}")
    if COMM.rank == 0:
        shutil.copy(paths[name], path)
        shutil.copy(os.path.join(os.path.dirname(paths[name]), "checkpoint-events.bin"), os.path.dirname(path))
        with h5py.File(path, "r+") as h5:
            change(h5)
    COMM.Barrier()
    return path


def block_in_chunk_5(h5):
    h5["blocks/position"][5 * TINY + 3, 1] += 1e-12


def interface_in_chunk_9(h5):
    h5["interfaces/failed"][9 * TINY] ^= 1


def a_contact(h5):
    h5["contacts/fnmax"][0] *= 1.0 + 1e-15


@pytest.mark.parametrize("change, expect", [
    (block_in_chunk_5, f"chunk 5 of /blocks, block rows {5 * TINY} to {6 * TINY - 1}, does not match its sha256"),
    (interface_in_chunk_9, f"chunk 9 of /interfaces, interface rows {9 * TINY} to {10 * TINY - 1}"),
    (a_contact, "of /contacts"),
])
def test_a_corrupted_chunk_is_refused_on_every_rank(written, folder, change, expect):
    paths, _, _ = written
    path = spoil(paths, folder, "par-tiny", change)
    with pytest.raises(InputError) as err:
        load_checkpoint(path, COMM, job(FULL))
    lines = str(err.value).splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{path}: corrupted checkpoint (") and expect in lines[0], lines


def test_a_missing_or_changed_events_file_is_refused(written, folder):
    paths, _, _ = written
    path = where(folder, "no-events")
    if COMM.rank == 0:
        shutil.copy(paths["par"], path)
    COMM.Barrier()
    with pytest.raises(InputError, match=r"checkpoint-events.bin: missing; it holds the \d+ crack events"):
        load_checkpoint(path, COMM, job(FULL))
    if COMM.rank == 0:
        log = os.path.join(os.path.dirname(path), "checkpoint-events.bin")
        shutil.copy(os.path.join(os.path.dirname(paths["par"]), "checkpoint-events.bin"), log)
        data = bytearray(open(log, "rb").read())
        data[-3] ^= 0xFF
        open(log, "wb").write(bytes(data))
    COMM.Barrier()
    with pytest.raises(InputError, match="corrupted events file"):
        load_checkpoint(path, COMM, job(FULL))
