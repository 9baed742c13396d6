"""The output folder of a run: its file names, preparing it, atomic writes, clean-up.

A folder holds ``results.h5`` and ``results.xdmf`` (`pdem.io.results`), ``summary.json``
(`pdem.api`), ``checkpoint.h5`` and, after a run that blew up, ``checkpoint-error.h5``
(`pdem.io.checkpoint`), and ``checkpoint-events.bin``, the crack events up to the last
checkpoint (`pdem.io.events`). Each is written under its `PARTS` name (``X.part``) and renamed
into place when complete, so a file under its own name is always whole (the events file,
once in place, only grows: a checkpoint says how many of its rows are its own); a ``.part`` file
is what a killed or failed run left half-written, and `discard_half_written` (on an error,
on a second Ctrl-C) and `prepare_output` (before the next run) remove it.

Nothing here is collective: the callers decide which rank does what.
"""

from __future__ import annotations

import errno
import glob
import json
import os
import re
import tempfile

from ..errors import InputError

RESULTS = "results.h5"
XDMF = "results.xdmf"
SUMMARY = "summary.json"
CHECKPOINT = "checkpoint.h5"
ERROR_CHECKPOINT = "checkpoint-error.h5"
EVENTS = "checkpoint-events.bin"  # the crack events up to the last checkpoint (`pdem.io.events`)
VTU_FOLDER, VTU_SERIES = "vtu", "frames.pvd"  # `pdem export`: DIR/vtu/frame_<k>.vtu and their time series
FILES = (RESULTS, XDMF, SUMMARY, CHECKPOINT, ERROR_CHECKPOINT, EVENTS)
PART = ".part"
PARTS = tuple(name + PART for name in FILES)  # the half-written files a run can leave
BEFORE_RESTART = RESULTS + ".before-restart"  # results.h5 of the run a restart continues


def part_name(path: str, tag=None) -> str:
    """The temporary name ``path`` is written under before its rename: ``path.part``, or
    ``path.<tag>.part`` where several writers (ranks, processes) may write it at once."""
    return path + PART if tag is None else f"{path}.{tag}{PART}"


def present(out_dir: str, name: str) -> str | None:
    """``name`` if that file is in ``out_dir``, else None (as summary.json reports files)."""
    return name if os.path.exists(os.path.join(out_dir, name)) else None


def remove_quietly(path: str):
    """Remove a file if it can be removed; a missing file or a refusal is not an error."""
    try:
        os.remove(path)
    except OSError:
        pass


def _size(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return ""  # pragma: no cover


def prepare_output(out_dir: str, overwrite: bool, need_bytes: int = 0):
    """Refuse to clobber results unless asked; check, by writing a probe file, that the
    folder can be written, and that it has ``need_bytes`` free (counting the files an
    overwrite replaces); remove what a killed run left half-written (``*.part``).

    Raises `InputError` (one line naming the folder) when the run must not start."""
    existing = [f for f in (RESULTS, SUMMARY) if os.path.exists(os.path.join(out_dir, f))]
    if existing and not overwrite:
        raise InputError(f"{out_dir}: already holds {', '.join(existing)} (use --overwrite to replace)")
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{out_dir}: cannot create the output folder: {exc.strerror}") from None
    try:
        fd, probe = tempfile.mkstemp(prefix=".pdem-write-test-", dir=out_dir)
        os.close(fd)
        os.remove(probe)
    except OSError as exc:
        raise InputError(f"{out_dir}: the output folder is not writable: {exc.strerror}") from None
    if need_bytes:
        try:
            st = os.statvfs(out_dir)
            free = st.f_bavail * st.f_frsize + sum(os.path.getsize(os.path.join(out_dir, f)) for f in existing)
        except OSError:
            free = need_bytes  # cannot tell: do not refuse
        if free < need_bytes:
            raise InputError(f"{out_dir}: only {_size(free)} free on its disk; this run needs at least "
                             f"{_size(need_bytes)} (a few frames and checkpoints)")
    for f in existing:
        os.remove(os.path.join(out_dir, f))
    for path in half_written(out_dir):
        remove_quietly(path)


def prepare_restart_output(out_dir: str, overwrite: bool, need_bytes: int = 0) -> str | None:
    """`prepare_output` for a run that continues a checkpoint: the folder's results.h5 is
    set aside (as `BEFORE_RESTART`, its frames are carried over) and its summary.json
    removed first. If the run may not start, results.h5 is put back (the summary stays
    removed) and the `InputError` is raised.

    Returns the path of the set-aside results.h5, or None if there was none."""
    old = os.path.join(out_dir, RESULTS)
    previous = None
    if os.path.exists(old):
        previous = os.path.join(out_dir, BEFORE_RESTART)
        os.replace(old, previous)
        if os.path.exists(os.path.join(out_dir, SUMMARY)):
            os.remove(os.path.join(out_dir, SUMMARY))
    try:
        prepare_output(out_dir, overwrite, need_bytes)
    except InputError:
        if previous is not None:  # the run does not start: its results stay as they were
            os.replace(previous, old)
        raise
    return previous


def write_atomically(path: str, data: bytes | str, part: str | None = None, before_rename=None):
    """Write ``data`` to ``part`` (default ``path.part``), fsync it and rename it to ``path``,
    so a kill at any moment leaves either the old file or the new one.

    A failed write (disk full) removes the part file and raises an OSError that names it;
    any other exception removes it too. ``before_rename``: called between the complete
    part file and the rename (a test hook)."""
    tmp = part or part_name(path)
    try:
        with open(tmp, "wb") as fh:
            fh.write(data.encode() if isinstance(data, str) else data)
            fh.flush()
            os.fsync(fh.fileno())
    except OSError as exc:
        remove_quietly(tmp)
        raise OSError(exc.errno, exc.strerror, tmp) from None
    except BaseException:
        remove_quietly(tmp)
        raise
    if before_rename is not None:
        before_rename()
    try:
        os.replace(tmp, path)
    except BaseException:
        remove_quietly(tmp)
        raise


def write_summary(out_dir: str, summary: dict, part: str | None = None):
    """summary.json, atomically (`write_atomically`); ``part``: another temporary name
    (a rank other than 0 writing beside it)."""
    path = os.path.join(out_dir, SUMMARY)
    write_atomically(path, json.dumps(summary, indent=2), part=part and os.path.join(out_dir, part))


def half_written(out_dir: str) -> list[str]:
    """The paths of the half-written files in ``out_dir``: the `PARTS` files and the tagged
    ones of several writers (``X.<tag>.part``, `part_name`)."""
    tagged = [path for name in FILES
              for path in glob.glob(os.path.join(glob.escape(out_dir), glob.escape(name) + ".*" + PART))]
    return [path for path in (os.path.join(out_dir, name) for name in PARTS) if os.path.exists(path)] + sorted(tagged)


def discard_half_written(out_dir: str):
    """Remove every half-written file of ``out_dir`` (`half_written`), truncated first: a file another handle of
    this process still holds (HDF5 after a failed write) gives its space back at once."""
    for path in half_written(out_dir):
        if os.path.exists(path):
            try:
                os.truncate(path, 0)
            except OSError:
                pass
            remove_quietly(path)


def restore_previous(out_dir: str, previous: str | None):
    """Put back the results.h5 of the run a restart continued (`prepare_restart_output`),
    unless a new one is already in place."""
    results = os.path.join(out_dir, RESULTS)
    if previous and os.path.exists(previous) and not os.path.exists(results):
        try:
            os.replace(previous, results)
        except OSError:
            pass


def describe_output_error(exc: BaseException, out_dir: str, need_bytes: int) -> str | None:
    """For an exception that is a failed file operation (an OSError, or an HDF5 error that
    reports a system error), one line: the file and why ("disk full: " first if so)."""
    text = str(exc)
    code = re.search(r"errno = (\d+)", text)  # HDF5 names the file and the system error
    if not isinstance(exc, OSError) and code is None and "file write failed" not in text:
        return None
    code = int(code.group(1)) if code else getattr(exc, "errno", None)
    found = re.search(r"filename = '([^']*)'", text)
    path = getattr(exc, "filename", None) or (found.group(1) if found else f"in {out_dir}")
    found = re.search(r"error message = '([^']*)'", text)
    reason = found.group(1) if found else (getattr(exc, "strerror", None) or text)
    reason = re.sub(r"\s*\n\s*", " ", reason)
    full = code in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)
    if not full and code is None:  # MPI-IO does not pass the system error on: look at the disk
        try:
            st = os.statvfs(out_dir)
            full = st.f_bavail * st.f_frsize < max(need_bytes, 1 << 20)
        except OSError:
            pass
    return f"{'disk full: ' if full else ''}cannot write {path}: {reason}"
