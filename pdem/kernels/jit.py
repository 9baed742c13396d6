"""The one place where numba's compile options are set.

Every kernel is compiled with on-disk caching (a second run pays no JIT), without
fastmath (results are bitwise reproducible), and with numpy's error model (a division by
zero gives inf/nan that the driver's checks catch, never an exception inside a kernel).

numba invalidates a cached kernel only when its own source file changes, not when a
kernel it calls from another file does. pdem therefore keeps its cache in a folder named
after a hash of all kernel sources and of pdem/fields.py, whose integer codes the kernels
compile in as constants (``$NUMBA_CACHE_DIR`` or ``~/.cache/pdem/numba``, then
``<hash>/``), so an edited or upgraded kernel is never served stale.
"""

import functools
import glob
import hashlib
import inspect
import os

import numba

OPTIONS = dict(cache=True, nogil=True, fastmath=False, error_model="numpy", boundscheck=False)

_PKG = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_SOURCES = sorted(glob.glob(os.path.join(_PKG, "kernels", "*.py"))
                  + [os.path.join(_PKG, "specimen", name) for name in ("seeds.py", "cells.py")]
                  + [os.path.join(_PKG, "parallel", "reduce.py"), os.path.join(_PKG, "fields.py")])


def _cache_dir() -> str:
    h = hashlib.sha256()
    for path in _SOURCES:
        with open(path, "rb") as fh:
            h.update(fh.read())
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "pdem", "numba")
    return os.path.join(base, h.hexdigest()[:16])


numba.config.CACHE_DIR = _cache_dir()


class Bound(tuple):
    """A kernel's arguments that stay the same from one step to the next (the state's and the
    scratch arrays, the parameters), in the order of its signature after the per-call ones,
    with their ``names``. Built by the kernel's binder at localisation and at each rebuild,
    when the arrays are replaced; a step passes ``*bound`` after the per-call arguments."""

    def __new__(cls, args: dict):
        self = super().__new__(cls, args.values())
        self.names = tuple(args)
        return self


def kernel(fn):
    """Compile ``fn`` as a pdem kernel."""
    return numba.njit(**OPTIONS)(fn)


def inline_kernel(fn):
    """Compile ``fn`` as a pdem kernel that is inlined into the kernels calling it (numba IR
    inlining): for small functions called once per pair, whose call would cost more than
    their body (a dozen array arguments, each passed as a struct and reference counted)."""
    return numba.njit(inline="always", **OPTIONS)(fn)


def specialised(factory, values, argument: str, key=None):
    """Kernels compiled once per value of a job constant, and the function that calls the right one.

    ``factory(value)`` returns a kernel in which ``value`` is a closure constant, so numba folds
    the branches on it away (a branch per pair on a loop-invariant flag is not free: it keeps
    the other case's values alive and its code in the loop). The result has the kernels'
    signature and docstring and calls the kernel of ``key(<its argument named argument>)``
    (tests and scripts call it so); ``.kernels`` maps each value to its kernel, which is what a
    step calls, picked once per job. Each kernel is compiled (and cached) when first called.
    """
    key = key or (lambda v: v)
    kernels = {v: factory(v) for v in values}
    first = kernels[values[0]]
    py = getattr(first, "py_func", first)  # the plain function under NUMBA_DISABLE_JIT=1
    position = list(inspect.signature(py).parameters).index(argument)

    @functools.wraps(py)
    def call(*args, **kwargs):
        value = kwargs[argument] if argument in kwargs else args[position]
        return kernels[key(value)](*args, **kwargs)

    call.kernels = kernels
    return call
