"""pdem/parallel/audit.py on one process: the walk over a run's objects, the bytes booked
per call, and the rules `findings` judges a report by."""

import numpy as np
import pytest

from pdem.parallel import audit


class Holder:
    def __init__(self):
        self.blocks = np.zeros((50, 2))
        self.more = {"a": [np.zeros(7), (np.zeros((3, 4)),)], "list": list(range(100))}
        self.me = self


def test_the_walk_finds_every_array_once():
    book = audit.Book()
    book.phase = "run"
    audit.walk(book, Holder(), "sim")
    rows = {w: r for w, (r, _) in book.arrays["run"].items()}
    assert rows == {"sim.blocks": 50, "sim.more['a'][0]": 7, "sim.more['a'][1][0]": 3, "sim.more['list']": 100}


def test_a_buffer_is_booked_by_its_counts_and_an_object_by_its_pickle():
    mpi4py = pytest.importorskip("mpi4py")
    from mpi4py import MPI
    assert mpi4py
    book = audit.Book()
    comm = audit.wrap(MPI.COMM_SELF, book)
    book.phase = "setup"
    row = MPI.BYTE.Create_contiguous(24).Commit()
    send, recv = np.zeros(240, np.uint8), np.zeros(240, np.uint8)
    comm.Alltoallv([send, (np.array([10], np.int32), np.array([0], np.int32)), row],
                   [recv, (np.array([10], np.int32), np.array([0], np.int32)), row])
    row.Free()
    got = comm.allgather(list(range(1000)))
    assert got == [list(range(1000))]
    calls = {m: c for (p, m), c in book.calls.items() if p == "setup"}
    assert calls["Alltoallv"][:3] == [1, 240, 240]
    assert calls["allgather"][1] == calls["allgather"][2] > 1000


def report(n, p, rows, message):
    return {"n_blocks": n, "n_ranks": p, "block_row_bytes": 100.0,
            "per_rank": [{"arrays": {"run": [{"where": w, "rows": r, "bytes": 0} for w, r in rows.items()]},
                          "messages": {"run": {"Alltoallv": {"calls": 1, "max_sent_bytes": message,
                                                             "max_received_bytes": 0}}}}]}


def test_findings_judge_each_array_against_the_one_rank_run():
    one = report(1000, 1, {"x": 1000, "verts": 6000}, 0)
    fine = report(1000, 4, {"x": 300, "verts": 1800, "only-here": 2000}, 1000 / 4 * 100 * 1.5)
    assert audit.findings(fine, one, c=2.0) == []
    bad = report(1000, 4, {"x": 1000, "verts": 1800, "only-here": 3000}, 1000 / 4 * 100 * 3)
    found = audit.findings(bad, one, c=2.0)
    assert len(found) == 3 and found[0].startswith("run: x: 1000 rows") and "only-here" in found[1]
    assert "Alltoallv" in found[2]
    assert len(audit.findings(bad, one, c=2.0, allowance={"x": 1.0})) == 2
