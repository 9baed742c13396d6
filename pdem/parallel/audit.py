"""An opt-in audit of what each rank sends and holds (``PDEM_AUDIT=1``): the check that
every phase of a run is O(N/P) per rank (docs/parallel.md, "Auditing O(N/P)").

With the variable set, `pdem.api.run` wraps its communicator in an `AuditComm` and books
its phases (set-up or restart, run, frame, checkpoint: `pdem.memory.PHASES`) in an
`AuditPhases`; without it nothing here is imported or called, so a run pays nothing.

- **Messages.** `AuditComm` is the run's communicator (the same MPI handle, an
  ``mpi4py.MPI.Intracomm`` subclass, so h5py's ``mpio`` driver takes it too) whose every
  call pdem makes (`pdem.parallel.comm`, the ghost exchange of `pdem.parallel.strips`, the
  ``Alltoall`` of `pdem.parallel.rows`) books the bytes this rank sends and receives:
  buffers by their size (an ``Alltoallv`` by its counts times its datatype's extent, the
  rows a rank keeps included), the object calls (``allgather``, ``bcast``, ...) by the
  size of their pickles. Per phase and method: the number of calls, the largest one's bytes
  sent and received, and where in pdem it was called from.
- **Arrays.** At the end of each phase the objects of the `Simulation` are walked (every
  NumPy array reachable through attributes, dicts, lists and tuples, each object once), and
  while a phase runs a profile hook looks at the local variables (and the return value) of
  every pdem function as it returns: the transient arrays of the set-up, the placement, a
  frame or a checkpoint. Per phase the largest arrays by leading dimension (rows), with
  their bytes and where they were seen.

`report` gathers every rank's book (collective); `pdem.api` puts it in summary.json under
``"audit"``. The audit costs time (the hook sees every Python call, the object calls are
pickled twice): it is for tests and checks, not for production runs.
"""

from __future__ import annotations

import os
import pickle
import sys
import traceback

import numpy as np

from .. import memory

ENV = "PDEM_AUDIT"
KEEP = 40  # the largest arrays kept per phase and rank
_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # the pdem package
_HERE = os.path.abspath(__file__)
_SKIP_MODULES = ("h5py", "mpi4py", "numba", "meshio", "matplotlib")
# the hook does not look into these: this module, and the communication layer (its buffers
# are booked as messages; its byte views would count bytes as rows)
_UNSEEN = (_HERE, os.path.join(_ROOT, "parallel", "comm.py"))
_PARALLEL = os.path.join(_ROOT, "parallel") + os.sep


def enabled() -> bool:
    """True when ``PDEM_AUDIT`` is set (to anything but "" or "0")."""
    return os.environ.get(ENV, "") not in ("", "0")


class Book:
    """One rank's record: messages and largest arrays per phase."""

    def __init__(self):
        self.phase = "start"
        self.calls: dict = {}  # (phase, method) -> [calls, max sent, max received, where of the max, total sent]
        self.arrays: dict = {}  # phase -> {where: (rows, bytes)}
        self.paused = 0

    def message(self, method: str, sent: int, received: int) -> None:
        if self.paused:
            return
        c = self.calls.setdefault((self.phase, method), [0, 0, 0, "", 0])
        c[0] += 1
        c[4] += int(sent)
        if max(sent, received) > max(c[1], c[2]):
            c[3] = _caller()
        c[1], c[2] = max(c[1], int(sent)), max(c[2], int(received))

    def array(self, where: str, a) -> None:
        if isinstance(a, np.ndarray):
            rows, size = (a.shape[0] if a.ndim else 1), a.nbytes
        else:  # a list or a tuple of numbers
            rows, size = len(a), 8 * len(a)
        book = self.arrays.setdefault(self.phase, {})
        if rows > book.get(where, (-1, 0))[0]:
            book[where] = (int(rows), int(size))
            if len(book) > 4 * KEEP:  # keep the largest only
                top = sorted(book.items(), key=lambda kv: -kv[1][0])[:KEEP]
                book.clear()
                book.update(top)


def _caller() -> str:
    """The pdem functions (innermost first, at most three) outside this module that made the call."""
    out = []
    for fr in reversed(traceback.extract_stack(limit=24)):
        if fr.filename.startswith(_ROOT) and os.path.abspath(fr.filename) != _HERE:
            out.append(f"{os.path.relpath(fr.filename, os.path.dirname(_ROOT))}:{fr.lineno} {fr.name}")
            if len(out) == 3:
                break
    return " < ".join(out) or "?"


def _pickled(obj) -> int:
    return len(pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))


def _buffer_bytes(spec) -> int:
    """Bytes of an mpi4py buffer argument: an array, [array, datatype] or
    [array, (counts, displacements), datatype] (then the sum of the counts times the extent)."""
    if spec is None:
        return 0
    if isinstance(spec, (list, tuple)):
        buf = spec[0]
        if len(spec) == 3 and isinstance(spec[1], (list, tuple)) and hasattr(spec[2], "Get_extent"):
            return int(np.sum(np.asarray(spec[1][0], dtype=np.int64))) * int(spec[2].Get_extent()[1])
        return _buffer_bytes(buf)
    try:
        return memoryview(spec).nbytes
    except TypeError:
        return 0


def _comm_class():
    from mpi4py import MPI

    class AuditComm(MPI.Intracomm):
        """The run's communicator, booking each call's bytes in ``book`` (module docstring)."""

        book: Book

        # buffer calls
        def Alltoallv(self, sendbuf, recvbuf):
            self.book.message("Alltoallv", _buffer_bytes(sendbuf), _buffer_bytes(recvbuf))
            return super().Alltoallv(sendbuf, recvbuf)

        def Alltoall(self, sendbuf, recvbuf):
            self.book.message("Alltoall", _buffer_bytes(sendbuf), _buffer_bytes(recvbuf))
            return super().Alltoall(sendbuf, recvbuf)

        def Allreduce(self, sendbuf, recvbuf, op=MPI.SUM):
            n = _buffer_bytes(sendbuf)
            self.book.message("Allreduce", n, n)
            return super().Allreduce(sendbuf, recvbuf, op)

        def Send(self, buf, dest, tag=0):
            self.book.message("Send", _buffer_bytes(buf), 0)
            return super().Send(buf, dest, tag)

        def Recv(self, buf, source=MPI.ANY_SOURCE, tag=MPI.ANY_TAG, status=None):
            self.book.message("Recv", 0, _buffer_bytes(buf))
            return super().Recv(buf, source, tag, status)

        def Isend(self, buf, dest, tag=0):
            self.book.message("Isend", _buffer_bytes(buf), 0)
            return super().Isend(buf, dest, tag)

        def Irecv(self, buf, source=MPI.ANY_SOURCE, tag=MPI.ANY_TAG):
            self.book.message("Irecv", 0, _buffer_bytes(buf))
            return super().Irecv(buf, source, tag)

        def Barrier(self):
            self.book.message("Barrier", 0, 0)
            return super().Barrier()

        # pickled calls
        def allgather(self, sendobj):
            out = super().allgather(sendobj)
            self.book.message("allgather", _pickled(sendobj), sum(_pickled(x) for x in out))
            return out

        def gather(self, sendobj, root=0):
            out = super().gather(sendobj, root=root)
            self.book.message("gather", 0 if self.rank == root else _pickled(sendobj),
                              sum(_pickled(x) for x in out) if self.rank == root else 0)
            return out

        def bcast(self, obj, root=0):
            out = super().bcast(obj, root=root)
            n = _pickled(out)
            self.book.message("bcast", n if self.rank == root else 0, 0 if self.rank == root else n)
            return out

        def alltoall(self, sendobj):
            out = super().alltoall(sendobj)
            self.book.message("alltoall", sum(_pickled(x) for x in sendobj), sum(_pickled(x) for x in out))
            return out

        def allreduce(self, sendobj, op=MPI.SUM):
            out = super().allreduce(sendobj, op=op)
            self.book.message("allreduce", _pickled(sendobj), _pickled(out))
            return out

        def exscan(self, sendobj, op=MPI.SUM):
            out = super().exscan(sendobj, op=op)
            self.book.message("exscan", _pickled(sendobj), _pickled(out))
            return out

    return AuditComm


def wrap(comm, book: Book):
    """``comm`` as an `AuditComm` booking into ``book`` (None stays None: one rank, no messages)."""
    if comm is None:
        return None
    audited = _comm_class()(comm)
    audited.book = book
    return audited


def walk(book: Book, obj, where: str = "sim", depth: int = 10, seen=None, objects: bool = True) -> None:
    """Book every array (and long list of numbers) reachable from ``obj`` through dicts,
    lists, tuples and (with ``objects``) attributes, each object once."""
    seen = set() if seen is None else seen
    if id(obj) in seen or depth < 0:
        return
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        book.array(where, obj)
        return
    if isinstance(obj, (str, bytes, int, float, bool, complex, type(None), type)) or callable(obj):
        return
    mod = type(obj).__module__ or ""
    if mod.split(".")[0] in _SKIP_MODULES:
        return
    if isinstance(obj, dict):
        for k, v in list(obj.items()):
            walk(book, v, f"{where}[{k!r}]", depth - 1, seen, objects)
        return
    if isinstance(obj, (list, tuple)):
        if len(obj) > 64 and not isinstance(obj[0], (np.ndarray, dict, list)) and not hasattr(obj[0], "__dict__"):
            book.array(where, obj)  # a list of numbers (or of small tuples): its length
            return
        for i, v in enumerate(obj):
            walk(book, v, f"{where}[{i}]", depth - 1, seen, objects)
        return
    if not objects:
        return
    fields = getattr(obj, "__dict__", None)
    if fields is None and hasattr(obj, "__slots__"):
        fields = {k: getattr(obj, k) for k in obj.__slots__ if hasattr(obj, k)}
    for k, v in (fields or {}).items():
        walk(book, v, f"{where}.{k}", depth - 1, seen, objects)


def _hook(book: Book):
    """A profile function: the arrays in the locals (and the return value) of each pdem
    function as it returns."""
    def profile(frame, event, arg):
        if event != "return":
            return
        code = frame.f_code
        if not code.co_filename.startswith(_ROOT) or code.co_filename in _UNSEEN:
            return
        name = f"{os.path.relpath(code.co_filename, os.path.dirname(_ROOT))}:{code.co_name}"
        if code.co_filename.startswith(_PARALLEL):  # and the caller outside the parallel layer
            up = frame.f_back
            while up is not None and up.f_code.co_filename.startswith(_PARALLEL):
                up = up.f_back
            if up is not None and up.f_code.co_filename.startswith(_ROOT):
                name += f" < {os.path.relpath(up.f_code.co_filename, os.path.dirname(_ROOT))}:{up.f_code.co_name}"
        book.paused += 1
        try:
            seen: set = set()
            for k, v in list(frame.f_locals.items()):
                if isinstance(v, (np.ndarray, dict, list, tuple)):
                    walk(book, v, f"{name} {k}", 2, seen, objects=False)
            if isinstance(arg, (np.ndarray, dict, list, tuple)):
                walk(book, arg, f"{name} (returned)", 2, seen, objects=False)
        finally:
            book.paused -= 1
    return profile


class AuditPhases(memory.Phases):
    """`memory.Phases` that also books the audit's messages and arrays per phase."""

    def __init__(self, book: Book):
        super().__init__()
        self.book = book
        self.sim = None
        self._names: list = []
        sys.setprofile(_hook(book))

    def begin(self, name: str) -> None:
        super().begin(name)
        self._names.append(name)
        self.book.phase = name

    def end(self) -> None:
        self._names.pop()
        if self.sim is not None:  # what the run holds at the end of the phase (booked to it)
            self.book.paused += 1
            try:
                walk(self.book, self.sim, "sim")
            finally:
                self.book.paused -= 1
        self.book.phase = self._names[-1] if self._names else "summary"
        super().end()

    def stop(self) -> None:
        """Remove the profile hook (at the end of the run)."""
        sys.setprofile(None)


def report(comm, book: Book, sim) -> dict:
    """Every rank's book, gathered (collective, not booked): per phase, the largest
    messages and arrays of each rank, and the unit they are judged in (docs/parallel.md)."""
    book.paused += 1
    try:
        b = sim.model.blocks
        nb = len(b.block_id)
        block_row = sum(v.nbytes for v in vars(b).values() if isinstance(v, np.ndarray)) / max(nb, 1)
        phases = sorted({p for p, _ in book.calls} | set(book.arrays))
        mine = {
            "messages": {p: {m: {"calls": c[0], "max_sent_bytes": c[1], "max_received_bytes": c[2],
                                 "largest_from": c[3], "total_sent_bytes": c[4]}
                             for (q, m), c in book.calls.items() if q == p} for p in phases},
            "arrays": {p: [{"where": w, "rows": r, "bytes": s} for w, (r, s) in
                           sorted(book.arrays.get(p, {}).items(), key=lambda kv: -kv[1][0])[:KEEP]]
                       for p in phases},
            "block_row_bytes": block_row,
        }
        per_rank = [mine] if comm is None else comm.allgather(mine)
    finally:
        book.paused -= 1
    return {"n_blocks": int(sim.n_global), "n_ranks": len(per_rank), "per_rank": per_rank,
            "block_row_bytes": max(r["block_row_bytes"] for r in per_rank)}


def largest(report: dict) -> tuple[dict, dict]:
    """From a `report`: per phase, the largest rows of each array (``where``) over the ranks,
    and per phase and method, the largest bytes of one call sent or received by one rank."""
    arrays: dict = {}
    messages: dict = {}
    for r in report["per_rank"]:
        for phase, rows in r["arrays"].items():
            book = arrays.setdefault(phase, {})
            for a in rows:
                book[a["where"]] = max(book.get(a["where"], 0), a["rows"])
        for phase, calls in r["messages"].items():
            book = messages.setdefault(phase, {})
            for method, c in calls.items():
                book[method] = max(book.get(method, 0), c["max_sent_bytes"], c["max_received_bytes"])
    return arrays, messages


def findings(report: dict, reference: dict, c: float, allowance: dict | None = None) -> list[str]:
    """What breaks the O(N/P) rules in ``report`` (a run on P ranks) against ``reference``
    (the same job's `report` on one rank, which holds the whole specimen), one line each:

    - an array of at least half the rows of the same array (``where``) on one rank, or, where
      the one-rank run has no such array, of the largest array of its phase (of any phase
      when it has not that phase either);
    - one call that sends or receives more than ``c`` x N/P x the bytes of a block's row
      (``block_row_bytes``: the bytes of the Blocks arrays per block held, vertices included).

    ``allowance``: {part of a ``where``: the fraction of the one-rank rows (above 1/2) that
    such arrays may reach, 1.0: all of them}."""
    n, p = report["n_blocks"], report["n_ranks"]
    arrays, messages = largest(report)
    ref, _ = largest(reference)
    overall = max((r for book in ref.values() for r in book.values()), default=1)
    limit = c * n / p * report["block_row_bytes"]
    out = []
    for phase, book in arrays.items():
        top = max(ref.get(phase, {}).values(), default=overall)
        for where, rows in book.items():
            fraction = max([0.5] + [f for part, f in (allowance or {}).items() if part in where])
            whole = ref.get(phase, {}).get(where, top)
            if (rows > fraction * whole) if fraction > 0.5 else (rows >= 0.5 * whole):
                of = "the one-rank run's" if where in ref.get(phase, {}) else "the largest one-rank array's"
                out.append(f"{phase}: {where}: {rows} rows on one rank, {rows / whole:.2f} of {of} {whole}")
    for phase, book in messages.items():
        for method, size in book.items():
            if size > limit:
                out.append(f"{phase}: {method}: {size} bytes in one call on one rank, "
                           f"{size / (n / p * report['block_row_bytes']):.2f} x N/P block rows")
    return out
