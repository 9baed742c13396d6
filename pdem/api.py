"""The Python API beside the CLI: load a job, run it on a communicator, read results back,
run and read sweeps. Each name here is the function of the floor that owns it.

Example::

    from pdem import api
    job = api.load_job("jobs/paper-compression-lubricated.toml", overrides=["specimen.n_blocks=300"])
    result = api.run(job, out_dir="results/small", overwrite=True)
    print(result.summary["peak_stress_Pa"], result.summary["state_sha256"])
    res = api.read_results("results/small")
    strain, stress = res.history["strain"], res.history["stress"]

    table = api.sweep("studies/cohesion.toml", out_dir="results/cohesion", parallel=2)
    table = api.read_sweep("results/cohesion")         # later, without running
    print(table.column("material.cohesion"), table.column("peak_stress_Pa"))
"""

from __future__ import annotations

import os

from .config import build_job, default_job, load_job
from .io.outdir import prepare_output
from .io.reader import Results, read_results
from .run.launch import OutputError, RunResult, run, validate
from .study.sweep import load_sweep, read_sweep
from .study.sweep_run import Runner

__all__ = ["build_job", "default_job", "load_job", "prepare_output", "Results", "read_results", "OutputError",
           "RunResult", "run", "validate", "sweep", "read_sweep"]


def sweep(sweep_file: str, out_dir: str, parallel: int = 1, ranks: int = 1, mpirun: str | None = None,
          log=None):
    """Run (or resume) every point of a sweep file into ``out_dir``, ``parallel`` points at
    a time, each as a ``pdem run`` subprocess on ``ranks`` ranks (through ``mpirun``,
    default $MPIRUN or "mpirun"), and return the table (`pdem.study.sweep.SweepTable`: one row
    per point with its status, swept values and summary numbers). Raises `InputError`,
    before anything runs, for a bad sweep file or point. See docs/sweeps.md."""
    mpirun = mpirun or os.environ.get("MPIRUN", "mpirun")
    return Runner(load_sweep(sweep_file), out_dir, parallel, ranks, mpirun,
                  log=log or (lambda m: None)).run()
