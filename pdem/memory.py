"""Peak resident memory (RSS) of this process per phase of a run: set-up, run, frame, checkpoint, restart.

The kernel keeps one high-water mark of a process's resident set (``VmHWM`` of
/proc/self/status), and on Linux writing ``5`` to /proc/self/clear_refs sets it back to the
present RSS. `Phases` uses that to give each phase its own peak: entering a phase books the
peak so far to the phase it interrupts and resets the mark; leaving it books the phase's peak
and resets the mark again, so the interrupted phase goes on from there. A phase entered
several times (every frame) keeps the largest of its peaks. Where the mark cannot be reset
(not Linux, or /proc not writable) the peaks are those of the process so far
(``getrusage``'s ``ru_maxrss``), an upper bound, and ``exact`` says so.

Example::

    phases = Phases()
    with phases("setup"):
        ...
    with phases("run"):
        for step in ...:
            with phases("frame"):
                ...
    phases.peaks  # {"setup": bytes, "run": bytes, "frame": bytes}

`release` gives the heap's free memory back to the system (glibc's ``malloc_trim``) as a
phase begins and as it ends (the set-up, a frame, a checkpoint allocate much and free it),
so that a phase starts from what the process holds, not from what the steps or the last
phase left in the allocator: at 250,000 blocks per rank a checkpoint then peaks about
30 MiB lower.
"""

from __future__ import annotations

import mmap
import resource
from contextlib import contextmanager, nullcontext

import numpy as np

PHASES = ("setup", "restart", "run", "frame", "checkpoint")  # the phases a run books, in order
_STATUS = "/proc/self/status"
_CLEAR = "/proc/self/clear_refs"


def _status_bytes(key: str) -> int | None:
    try:
        with open(_STATUS) as fh:
            for line in fh:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) * 1024  # kB
    except OSError:
        return None
    return None


def peak_bytes() -> int:
    """The process's resident high-water mark [bytes] (since the last reset, where there is one)."""
    v = _status_bytes("VmHWM")
    return v if v is not None else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _reset() -> bool:
    try:
        with open(_CLEAR, "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


class Phases:
    """Peak RSS per named phase of this process (see the module's text)."""

    def __init__(self):
        self.peaks: dict[str, int] = {}
        self._stack: list[str] = []
        self.exact = _status_bytes("VmHWM") is not None and _reset()
        self.process_peak = peak_bytes()

    def _book(self, name: str) -> None:
        p = peak_bytes()
        self.process_peak = max(self.process_peak, p)
        self.peaks[name] = max(self.peaks.get(name, 0), p)

    def begin(self, name: str) -> None:
        """Enter phase ``name`` (the phase running so far is booked and resumes at `end`; the
        heap's free memory is given back first, `release`)."""
        if self._stack:
            self._book(self._stack[-1])
        release()
        if self.exact:
            _reset()
        self._stack.append(name)

    def end(self) -> None:
        """Leave the phase entered last (and give what it freed back to the system, `release`)."""
        self._book(self._stack.pop())
        release()
        if self.exact:
            _reset()

    @contextmanager
    def __call__(self, name: str):
        self.begin(name)
        try:
            yield
        finally:
            self.end()

    def snapshot(self) -> dict[str, int]:
        """The peaks so far, the phase that is running included (its peak up to now)."""
        out = dict(self.peaks)
        now = peak_bytes()
        self.process_peak = max(self.process_peak, now)
        if self._stack:
            cur = self._stack[-1]
            out[cur] = max(out.get(cur, 0), now)
        return out


_TRIM = []


def release() -> None:
    """Return the allocator's free memory to the system (glibc ``malloc_trim(0)``; nothing
    elsewhere)."""
    if not _TRIM:
        try:
            import ctypes
            _TRIM.append(ctypes.CDLL("libc.so.6").malloc_trim)
        except (OSError, AttributeError):
            _TRIM.append(None)
    if _TRIM[0] is not None:
        _TRIM[0](0)


ZERO_PAGES_BYTES = 1 << 20  # `zeros` of this size and more get a mapping of their own
HUGE_PAGES_BYTES = 1 << 22  # and from this size it may be backed by huge pages (NumPy's own bound)


def zeros(shape, dtype=float) -> np.ndarray:
    """An array of zeros that holds memory only where it is written: from
    `ZERO_PAGES_BYTES` up, an anonymous mapping of its own (the system's zero page until a
    page is written; unmapped whole when the array is freed), smaller ones ``np.zeros``.
    ``np.zeros`` of a large array gives the same only when the allocator has no free chunk
    to reuse; in a heap a set-up has fragmented, it writes every page."""
    dtype = np.dtype(dtype)
    shape = (shape,) if np.isscalar(shape) else tuple(int(v) for v in shape)
    nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    if nbytes == 0 or nbytes < ZERO_PAGES_BYTES or not hasattr(mmap, "MAP_PRIVATE"):
        return np.zeros(shape, dtype)
    buf = mmap.mmap(-1, nbytes, flags=mmap.MAP_PRIVATE)  # (a shared one would be shmem: pages even when read)
    if nbytes >= HUGE_PAGES_BYTES and hasattr(mmap, "MADV_HUGEPAGE"):
        buf.madvise(mmap.MADV_HUGEPAGE)  # as NumPy asks for its own large arrays (fewer TLB misses in the step)
    return np.ndarray(shape, dtype=dtype, buffer=buf)


def interpreter_bytes() -> int:
    """This process's present RSS [bytes] (for the interpreter's share: read it before the model exists)."""
    v = _status_bytes("VmRSS")
    return v if v is not None else 0


class _NoPhases:
    """A `Phases` that books nothing (a `Simulation` outside `api.run`)."""

    peaks: dict = {}
    exact = False
    process_peak = 0

    def __call__(self, name: str):
        return nullcontext()

    def begin(self, name: str) -> None:
        pass

    def end(self) -> None:
        pass

    def snapshot(self) -> dict:
        return {}


NO_PHASES = _NoPhases()

__all__ = ["PHASES", "Phases", "NO_PHASES", "peak_bytes", "interpreter_bytes"]
