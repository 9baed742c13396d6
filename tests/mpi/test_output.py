"""results.h5 writers under MPI: the collective (mpio) writer, with every rank writing its
share and with ranks that own no blocks, gives the same file content as the serial writer
of a one-rank run, dataset by dataset (only the `writer` and `n_ranks` attributes and the
per-frame owner `rank` field may differ)."""

import os
import tempfile

import numpy as np
import pytest

mpi4py = pytest.importorskip("mpi4py")
h5py = pytest.importorskip("h5py")
from mpi4py import MPI  # noqa: E402

from pdem.config import default_job  # noqa: E402
from pdem.io.results import ResultsWriter  # noqa: E402
from pdem.io.writer_choice import h5py_has_mpi  # noqa: E402
from pdem.run.simulation import Simulation  # noqa: E402

COMM = MPI.COMM_WORLD
JOB = ["specimen.n_blocks=240", "specimen.width=0.09", "specimen.height=0.18", "loading.platens='frictional'",
       "loading.stop_fraction=0", "loading.max_strain=0.0009", "parallel.rebalance_threshold=0",
       "output.frame_every=400"]
SAME_EXCEPT = {"@writer", "@n_ranks"}


@pytest.fixture(scope="module")
def shared_dir():
    path = tempfile.mkdtemp(prefix="pdem-out-") if COMM.rank == 0 else None
    return COMM.bcast(path, root=0)


def write(out_dir, comm, kind, setup=None):
    if comm is None or comm.rank == 0:
        os.makedirs(out_dir, exist_ok=True)
    if comm is not None:
        comm.Barrier()
    job = default_job(JOB)
    writer = ResultsWriter(out_dir, comm, kind)
    sim = Simulation(job, comm=comm, writer=writer)
    if setup:
        setup(sim)
    sim.run()
    writer.frame(sim.snapshot(), sim.record.last)
    writer.close(sim.snapshot(), {"stop_reason": sim.stop_reason})
    return os.path.join(out_dir, "results.h5"), writer


def contents(path):
    out = {}

    def walk(g, pre):
        for k, v in g.attrs.items():
            out[pre + "@" + k] = v
        for k in g:
            if isinstance(g[k], h5py.Dataset):
                out[pre + "/" + k] = g[k][()]
            else:
                walk(g[k], pre + "/" + k)
    with h5py.File(path, "r") as h5:
        walk(h5, "")
    return out


def differences(a, b):
    bad = sorted(set(a) ^ set(b))
    for key in sorted(set(a) & set(b)):
        if key in SAME_EXCEPT or key.endswith("/xdmf/rank"):
            continue
        x, y = np.asarray(a[key]), np.asarray(b[key])
        if not (x.shape == y.shape and x.dtype == y.dtype
                and np.array_equal(x, y, equal_nan=x.dtype.kind == "f")):
            bad.append(key)
    return bad


@pytest.fixture(scope="module")
def reference(shared_dir):
    """The one-rank run, serial writer (written by rank 0 alone)."""
    path = None
    if COMM.rank == 0:
        path, _ = write(os.path.join(shared_dir, "one-rank"), None, "serial")
    return COMM.bcast(path, root=0)


def squeeze(sim):
    """Put every block on rank 0: the other ranks own nothing."""
    if sim.size > 1:
        sim.strips.cuts = np.full(sim.size - 1, 1e9)
        sim.rebuild()


# at 3 ranks, the collective writer (a slab per rank); the serial one sends its rows to rank 0
# as the pieces that test_events_mpi.py and test_checkpoint_mpi.py run at 3 ranks too
SERIAL_AT_2 = pytest.param("serial", marks=pytest.mark.ranks(2))


@pytest.mark.parametrize("kind", ["mpio", SERIAL_AT_2])
@pytest.mark.parametrize("empty_ranks", [False, True])
def test_writer_matches_one_rank_file(shared_dir, reference, kind, empty_ranks):
    if kind == "mpio" and not h5py_has_mpi():
        pytest.skip("h5py built without MPI")
    out_dir = os.path.join(shared_dir, f"{kind}-{int(empty_ranks)}")
    path, writer = write(out_dir, COMM, kind, squeeze if empty_ranks else None)
    if COMM.rank == 0:
        a, b = contents(reference), contents(path)
        bad = differences(a, b)
        modes = b["@writer"], int(b["@n_ranks"])
        ranks = b["/frames/00001/xdmf/rank"][:len(b["/blocks/block_id"])]
        frames = sum(1 for k in b if k.endswith("/block_id") and k.startswith("/frames/"))
    else:
        bad, modes, ranks, frames = None, None, None, None
    bad, modes, ranks, frames = COMM.bcast((bad, modes, ranks, frames), root=0)
    assert bad == []
    assert frames >= 3
    assert modes[1] == COMM.size
    if COMM.size > 1:
        assert modes[0].startswith(kind)
        assert writer.collective == (kind == "mpio")
        expect = {0} if empty_ranks else set(range(COMM.size))
        assert set(np.unique(ranks).astype(int)) == expect


@pytest.mark.parametrize("kind", ["mpio", SERIAL_AT_2])
def test_frames_in_pieces_match_one_rank_file(shared_dir, reference, kind, monkeypatch):
    """Every column, the static ones and the topology included, routed a few ids at a time
    (`pdem.parallel.rows.pieces`) lands where a frame of one piece puts it."""
    if kind == "mpio" and not h5py_has_mpi():
        pytest.skip("h5py built without MPI")
    from pdem.parallel import rows
    monkeypatch.setattr(rows, "PIECE_ROWS", 40)
    out_dir = os.path.join(shared_dir, f"{kind}-pieces")
    path, _ = write(out_dir, COMM, kind)
    bad = differences(contents(reference), contents(path)) if COMM.rank == 0 else None
    assert COMM.bcast(bad, root=0) == []
