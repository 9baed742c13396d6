"""The Python API beside the CLI: load a job, run it on a communicator, read results back.

Example::

    from pdem import api
    job = api.load_job("jobs/paper-compression-lubricated.toml", overrides=["specimen.n_blocks=300"])
    result = api.run(job, out_dir="results/small", overwrite=True)
    print(result.summary["peak_stress_Pa"], result.summary["state_sha256"])
    res = api.read_results("results/small")
    strain, stress = res.history["strain"], res.history["stress"]
"""

from __future__ import annotations

import json
import os
import resource
import time
from dataclasses import dataclass

import numpy as np

from . import __version__
from .config import build_job, default_job, load_job  # noqa: F401  (re-exported)
from .errors import InputError, SimulationError


@dataclass
class RunResult:
    summary: dict
    history: dict
    out_dir: str | None


def prepare_output(out_dir: str, overwrite: bool):
    """Refuse to clobber results unless asked; check the folder can be written."""
    existing = [f for f in ("results.h5", "summary.json") if os.path.exists(os.path.join(out_dir, f))]
    if existing and not overwrite:
        raise InputError(f"{out_dir}: already holds {', '.join(existing)} (use --overwrite to replace)")
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{out_dir}: cannot create the output folder: {exc.strerror}") from None
    if not os.access(out_dir, os.W_OK):
        raise InputError(f"{out_dir}: the output folder is not writable")
    for f in existing:
        os.remove(os.path.join(out_dir, f))


def _summary(sim, writer, error=None) -> dict:
    """The summary of a finished (or failed) run; collective, identical on every rank."""
    m = sim.model
    s = sim.last_sample or {}
    b = m.blocks
    wall = getattr(sim, "wall", 0.0)
    arrays = [v for obj in (b, m.ifaces, sim) for v in vars(obj).values() if isinstance(v, np.ndarray)]
    local_bytes = sum(v.nbytes for v in arrays)
    phases = ("setup", "ghosts", "interfaces", "contacts", "detection", "migration", "integration", "output")
    mine = {k: float(sim.timers.get(k, 0.0)) for k in phases}
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    top_iface = int(m.ifaces.gid.max()) if m.ifaces.n else -1
    local = (b.n_owned, mine, local_bytes, rss, sim.strips.bytes_per_step, top_iface)
    per_rank = [local] if sim.comm is None else sim.comm.allgather(local)
    n = sim.n_global
    compute = np.array([sum(r[1][k] for k in ("interfaces", "contacts", "integration")) for r in per_rank])
    out = {
        "pdem_version": __version__,
        "job": sim.job.source,
        "n_blocks": int(n),
        "n_interfaces": max(r[5] for r in per_rank) + 1,
        "n_ranks": sim.size,
        "blocks_per_rank": [int(r[0]) for r in per_rank],
        "steps": sim.step_count,
        "time_step_s": m.dt,
        "critical_time_step_s": m.dt_critical,
        "damping_alpha_per_s": m.alpha,
        "simulated_time_s": sim.time,
        "wall_s": wall,
        "block_steps_per_s": (n * (sim.step_count - sim.start_step) / wall) if wall > 0 else 0.0,
        "restarted_from_step": sim.start_step,
        "peak_stress_Pa": sim.peak_stress,
        "strain_at_peak": sim.strain_at_peak,
        "final_stress_Pa": s.get("stress", 0.0),
        "final_strain": s.get("strain", 0.0),
        "failed_springs": int(s.get("failed_springs", 0)),
        "cracked_interfaces": int(s.get("cracked_interfaces", 0)),
        "crack_events": int(writer.events_written) if (writer and sim.rank == 0) else None,
        "energy_balance_error": s.get("energy_error", 0.0),
        "stop_reason": "error" if error else sim.stop_reason,
        "error": error or "",
        "candidate_rebuilds": sim.rebuilds,
        "rebalances": sim.rebalances,
        "load_imbalance": float(compute.max() / compute.mean()) if compute.mean() > 0 else 1.0,
        "halo_bytes_per_step": int(sum(r[4] for r in per_rank)),
        "state_sha256": sim.state_sha256(),
        "time_per_phase_s": {k: sum(r[1][k] for r in per_rank) for k in phases},
        "time_per_phase_per_rank_s": [r[1] for r in per_rank],
        "memory": {
            "array_bytes_per_block": sum(r[2] for r in per_rank) / n,
            "peak_rss_bytes_per_rank": [int(r[3]) for r in per_rank],
        },
        "output": {"writer": writer.mode if writer else "none", "frames": writer.n_frames if writer else 0,
                   "frame_bytes": writer.bytes_frames if writer else 0,
                   "seconds_per_frame": (mine["output"] / writer.n_frames) if writer and writer.n_frames else 0.0,
                   "bytes_per_frame": (writer.bytes_frames / writer.n_frames) if writer and writer.n_frames else 0},
    }
    return out


def run(job, comm=None, out_dir: str | None = None, overwrite: bool = False, progress=None, restart=None,
        stop_requested=None) -> RunResult:
    """Run a job on ``comm`` (None: serial). Writes results.h5, summary.json and
    checkpoint.h5 to out_dir.

    ``restart``: a checkpoint.h5 to continue from (on any rank count); into the folder it
    came from, the earlier frames are carried over. ``stop_requested``: a callable that
    returns True when the run should stop cleanly (signals). Raises `InputError` for bad
    input and `SimulationError` for a run that blew up; in the latter case the results
    written so far (and a last frame) are kept, and the last checkpoint is left as it was.
    """
    from .io.checkpoint import check_compatible, read_checkpoint, write_checkpoint
    from .io.results import ResultsWriter
    from .simulation import Simulation

    rank = 0 if comm is None else comm.rank
    ck = None
    if restart is not None:
        ck = read_checkpoint(restart)
        check_compatible(ck, job, restart)
    # before any output or step: the time step, and the strips at this rank count (every
    # rank finds the same; a restart re-checks the strips on the restored positions). Only
    # the assembly is kept, for the simulation to reuse.
    from .checks import check_model
    assembly = check_model(job, ranks=1 if comm is None else comm.size, strips=ck is None).model.asm
    previous = None
    if out_dir is not None:
        problem = None
        if rank == 0:
            try:
                old = os.path.join(out_dir, "results.h5")
                if ck is not None and os.path.exists(old):
                    previous = old + ".before-restart"
                    os.replace(old, previous)
                    if os.path.exists(os.path.join(out_dir, "summary.json")):
                        os.remove(os.path.join(out_dir, "summary.json"))
                prepare_output(out_dir, overwrite)
            except InputError as exc:
                problem = str(exc)
        if comm is not None and comm.size > 1:
            problem = comm.bcast(problem, root=0)
        if problem:
            raise InputError(problem)
    writer = ResultsWriter(out_dir, comm, job.output.writer) if out_dir is not None else None
    if writer is not None:
        writer.previous = previous
    sim = Simulation(job, comm=comm, writer=writer, progress=progress, checkpoint=ck,
                     assembly=assembly)
    sim.stop_requested = stop_requested
    ckpt_path = os.path.join(out_dir, "checkpoint.h5") if out_dir is not None else None
    if ckpt_path:
        sim.checkpointer = lambda s: write_checkpoint(s, ckpt_path)
    error = None
    t0 = time.perf_counter()
    try:
        sim.run()
    except SimulationError as exc:
        error = str(exc)
        sim.wall = time.perf_counter() - t0
    if writer is not None:
        if sim.last_sample is not None:
            writer.frame(sim, sim.last_sample)
        summary = _summary(sim, writer, error)
        writer.close(sim, summary)
        if not error:
            write_checkpoint(sim, ckpt_path)
        if rank == 0:
            tmp = os.path.join(out_dir, "summary.json.part")
            with open(tmp, "w") as fh:
                json.dump(summary, fh, indent=2)
            os.replace(tmp, os.path.join(out_dir, "summary.json"))
    else:
        summary = _summary(sim, None, error)
    if error:
        raise SimulationError(error)
    return RunResult(summary, getattr(sim, "history", {}), out_dir)


class Results:
    """Read access to an output folder (results.h5 + summary.json)."""

    def __init__(self, out_dir: str):
        self.out_dir = out_dir
        path = os.path.join(out_dir, "results.h5")
        if not os.path.exists(path):
            raise InputError(f"{out_dir}: no results.h5 here")
        import h5py
        with h5py.File(path, "r") as h5:
            self.attrs = dict(h5.attrs)
            self.history = {k: v[()] for k, v in h5["history"].items()}
            self.events = {k: v[()] for k, v in h5["events"].items()}
            self.frame_names = sorted(h5["frames"].keys())
        sp = os.path.join(out_dir, "summary.json")
        self.summary = json.load(open(sp)) if os.path.exists(sp) else {}

    def frame(self, k: int) -> dict:
        import h5py
        with h5py.File(os.path.join(self.out_dir, "results.h5"), "r") as h5:
            g = h5["frames"][self.frame_names[k]]
            out = {key: v[()] for key, v in g.items() if isinstance(v, h5py.Dataset)}
            out.update(dict(g.attrs))
        return out


def read_results(out_dir: str) -> Results:
    return Results(out_dir)
