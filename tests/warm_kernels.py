"""The numba cache filled once, before the test processes that share it start.

Every pdem kernel is compiled with ``cache=True`` into one folder (pdem/kernels/jit.py).
`warm` compiles, in one process, what a run compiles: every interface law, friction model
and damping, cracks and their events, the tiled set-up, frames, checkpoints and a restart.
The pytest-xdist workers and the MPI ranks then load these kernels instead of each compiling
them at the same time (numba's cache has no lock between processes, numba/numba#4807;
tests/conftest.py). Left to compile: the kernels' calls with other argument types that only
tests make, and the ghost packing of a run on several ranks. A stamp in the cache folder,
named after numba's and Python's versions, makes a second call free.

``python tests/warm_kernels.py`` warms by hand; tests/conftest.py warms before pytest-xdist
starts its workers, tests/mpi/conftest.py on rank 0 before the ranks' tests.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time

# small specimens that crack in their first steps (a low tensile strength), a few steps each
SMALL = ("specimen.n_blocks=40", "specimen.width=0.04", "specimen.height=0.08", "material.tensile_strength=1e4",
         "material.cohesion=2e4", "loading.strain_rate=50", "loading.ramp_time=0", "loading.stop_fraction=0",
         "solver.max_steps=60", "output.history_every=10", "output.frame_every=30", "output.checkpoint_every=30")
JOBS = (
    ("loading.platens='lubricated'",),
    ("material.interface_law='yield'", "contact.friction_model='spring'", "solver.damping='local'",
     "loading.platens='frictional'"),
    ("material.interface_law='softening'", "material.fracture_energy=1", "material.shear_fracture_energy=5",
     "loading.platens='fixed'", "loading.control='lateral'", "loading.control_every=10"),
    ("specimen.generator='tiled'", "specimen.n_blocks=200", "specimen.width=0.1", "specimen.height=0.1"),
)


def stamp() -> str:
    """The file that says the cache folder of these kernel sources is warm."""
    import numba

    import pdem.kernels.jit  # noqa: F401  (sets numba's cache folder)
    py = "".join(map(str, sys.version_info[:2]))
    return os.path.join(numba.config.CACHE_DIR, f"warm-numba-{numba.__version__}-py{py}")


def warm(log=print) -> bool:
    """Compile the kernels of small runs (serial, in this process) into the numba cache
    unless it is warm already; True if it compiled."""
    if os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"):
        return False
    path = stamp()
    if os.path.exists(path):
        return False
    from pdem import api
    from pdem.config import default_job

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="pdem-warm-") as tmp:
        for i, extra in enumerate(JOBS):
            out = os.path.join(tmp, f"run-{i}")
            job = default_job(SMALL + extra)
            api.run(job, out_dir=out)
            more = default_job(SMALL + extra + ("solver.max_steps=90",))
            api.run(more, out_dir=out, overwrite=True, restart=os.path.join(out, "checkpoint.h5"))
    took = time.perf_counter() - t0
    with open(path, "w") as fh:
        fh.write(f"{took:.1f} s\n")
    log(f"numba cache warmed in {took:.0f} s: {os.path.dirname(path)}")
    return True


def warm_or_say_why(log=print):
    """`warm`, or one line on why it failed: the tests then compile what they call, and
    show what is wrong with it."""
    try:
        warm(log)
    except Exception as exc:  # noqa: BLE001
        log(f"numba cache not warmed ({type(exc).__name__}: {exc}); each test process compiles what it calls")


if __name__ == "__main__":
    if not warm():
        print(f"numba cache already warm: {os.path.dirname(stamp())}")
