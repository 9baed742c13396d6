"""What every test process shares: the numba cache, filled before pytest-xdist starts its
workers (`warm_kernels`), and its writes made safe between processes.

numba saves a kernel's compiled signatures as an index file and numbered data files, the
index read, extended and written back without a lock (numba/numba#4807): two processes that
save two signatures of one kernel at once can both take data file 1, and the index can end
up naming the other's machine code. Every test process (the workers, each MPI rank) takes
an exclusive lock next to the index for the whole save, so the second saver reads the
first one's index. Loads take no lock: files are replaced atomically, and a new signature
gets a data file that no index names yet.
"""

from __future__ import annotations

import fcntl
import functools

import pytest


def _serialise_numba_cache_saves():
    try:
        from numba.core.caching import IndexDataCacheFile
    except ImportError:  # a numba without it: nothing to guard
        return
    save = IndexDataCacheFile.save
    if getattr(save, "locked", False) or not hasattr(IndexDataCacheFile, "_load_index"):
        return

    @functools.wraps(save)
    def locked_save(self, key, data):
        with open(f"{self._index_path}.lock", "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            return save(self, key, data)

    locked_save.locked = True
    IndexDataCacheFile.save = locked_save


def pytest_configure(config):
    _serialise_numba_cache_saves()


@pytest.hookimpl(tryfirst=True)
def pytest_sessionstart(session):
    """Before pytest-xdist starts its workers (its own sessionstart comes last): the kernels
    compiled once, here, rather than by each worker at the same time."""
    config = session.config
    if hasattr(config, "workerinput") or config.getoption("dist", "no") == "no":
        return  # a worker, or no workers
    from warm_kernels import warm_or_say_why

    reporter = config.pluginmanager.get_plugin("terminalreporter")
    warm_or_say_why(log=reporter.write_line if reporter else print)
