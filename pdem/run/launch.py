"""A run of a job from start to finish: which set-up, the output folder, the writer, the
Simulation, the audit when asked for, the summary and the clean-up after a failure
(`run`), and the checks and figures of ``pdem validate`` (`validate`). `pdem.api` is the
public face of these functions.
"""

from __future__ import annotations

import os
import resource
import time
from dataclasses import dataclass

import numpy as np

from .. import __version__, memory
from ..errors import InputError, SimulationError
from ..io import outdir
from ..io.checkpoint_write import write_checkpoint
from ..io.restart import load_checkpoint
from ..io.results import ResultsWriter
from ..parallel import comm as mpi
from ..state import gauges
from .mesh_setup import distributed_setup, distributed_specimen
from .simulation import Simulation
from .tiled_check import check_tiled
from ..checks.model import time_step_errors
from .validate import check_model, figures


@dataclass
class RunResult:
    summary: dict
    history: dict
    out_dir: str | None


BYTES_NEEDED_PER_BLOCK = 4096  # about four frames and two checkpoints of one block


def _audit():
    """`pdem.parallel.audit` when PDEM_AUDIT=1 asks for it, else None: nothing of it is imported
    otherwise (docs/parallel.md)."""
    if os.environ.get("PDEM_AUDIT", "") in ("", "0"):
        return None
    from ..parallel import audit  # imported only when asked for
    return audit


class OutputError(SimulationError):
    """The output could not be written (disk full, ...): exit status 3. On several ranks
    the rank that meets it ends the job (the others may be waiting in a collective)."""

    abort_all = True


def _abandon_output(sim, writer, out_dir: str, message: str, output_failed: bool):
    """After an exception in the run or its output, on the rank(s) that met it: close
    what can be closed without the other ranks, remove half-written files, put back the
    results.h5 of the run a restart continued, and leave a summary.json that says what
    happened. checkpoint.h5, the last good checkpoint, is not touched.

    After a failed write (``output_failed``) HDF5 cannot close results.h5.part (it would
    write again, and may crash): the file is truncated, to give its space back at once,
    and removed, and its handle is left to the end of the process (`pdem.cli` then exits
    without the interpreter's clean-up)."""
    if sim.size == 1 and writer.h5 is not None and not output_failed:
        try:
            writer.h5.close()
        except Exception:  # noqa: BLE001 - the file is abandoned either way
            pass
        writer.h5 = None
    outdir.discard_half_written(out_dir)
    outdir.restore_previous(out_dir, writer.previous)
    summary = {}
    if sim.size == 1:
        try:
            summary = _summary(sim, None, message)
        except Exception:  # noqa: BLE001 - a short summary will do
            summary = {}
    summary.update({"pdem_version": __version__, "job": sim.job.source, "n_ranks": sim.size,
                    "steps": sim.step_count, "restarted_from_step": sim.start_step, "stop_reason": "error",
                    "error": message, "results": outdir.present(out_dir, outdir.RESULTS),
                    "checkpoint": outdir.present(out_dir, outdir.CHECKPOINT)})
    if sim.rank != 0 and outdir.present(out_dir, outdir.SUMMARY):
        return  # rank 0's account (it met the error too) comes first
    try:
        outdir.write_summary(out_dir, summary, part=outdir.part_name(outdir.SUMMARY, sim.rank))
    except OSError:
        pass  # the part file is gone; the error itself is reported by the caller


def _phase_memory(sim) -> dict:
    """Peak RSS per rank, per phase and in all (collective): `pdem.memory`, docs/output.md."""
    ph = getattr(sim, "phases", memory.NO_PHASES)
    mine = (ph.snapshot(), int(ph.process_peak) or resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
            int(getattr(sim, "start_rss", 0)), bool(ph.exact))
    per_rank = mpi.allgather(sim.comm, mine)
    names = [p for p in memory.PHASES if any(p in r[0] for r in per_rank)]
    n = max(sim.n_global, 1)
    by_phase = {p: [int(r[0].get(p, 0)) for r in per_rank] for p in names}
    return {
        "peak_rss_bytes_per_rank": [r[1] for r in per_rank],
        "start_rss_bytes_per_rank": [r[2] for r in per_rank],
        "peak_rss_bytes_per_rank_by_phase": by_phase,
        "rss_bytes_per_block_by_phase": {p: sum(v) / n for p, v in by_phase.items()},
        # the same above each rank's RSS at the start of the run (the interpreter and its libraries)
        "rss_above_start_bytes_per_block_by_phase": {
            p: sum(max(0, x - r[2]) for x, r in zip(v, per_rank)) / n for p, v in by_phase.items()},
        "rss_by_phase_exact": all(r[3] for r in per_rank),
    }


def _summary(sim, writer, error=None) -> dict:
    """The summary of a finished (or failed) run; collective, identical on every rank."""
    m = sim.model
    s = sim.record.last or {}
    b = m.blocks
    wall = getattr(sim, "wall", 0.0)
    local_bytes = sim.memory()
    phases = ("setup", "ghosts", "interfaces", "contacts", "detection", "migration", "integration", "output")
    mine = {k: float(sim.timers.get(k, 0.0)) for k in phases}
    top_iface = int(m.ifaces.interface_id.max()) if m.ifaces.n else -1
    local = (b.n_owned, mine, local_bytes, sim.strips.bytes_per_step, top_iface)
    per_rank = mpi.allgather(sim.comm, local)
    n = sim.n_global
    compute = np.array([sum(r[1][k] for k in ("interfaces", "contacts", "integration")) for r in per_rank])
    out = {
        "pdem_version": __version__,
        "job": sim.job.source,
        "n_blocks": int(n),
        "n_interfaces": max(r[4] for r in per_rank) + 1,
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
        "peak_stress_Pa": sim.record.peak_stress,
        "strain_at_peak": sim.record.strain_at_peak,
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
        "halo_bytes_per_step": int(sum(r[3] for r in per_rank)),
        "state_sha256": sim.state_sha256(),
        "time_per_phase_s": {k: sum(r[1][k] for r in per_rank) for k in phases},
        "time_per_phase_per_rank_s": [r[1] for r in per_rank],
        "memory": {
            "array_bytes_per_block": sum(sum(r[2].values()) for r in per_rank) / n,
            "array_bytes_per_block_by_part": {k: sum(r[2][k] for r in per_rank) / n for k in local_bytes},
            **_phase_memory(sim),
        },
        "output": {"writer": writer.mode if writer else "none", "frames": writer.n_frames if writer else 0,
                   "frame_bytes": writer.bytes_frames if writer else 0,
                   "seconds_per_frame": (mine["output"] / writer.n_frames) if writer and writer.n_frames else 0.0,
                   "bytes_per_frame": (writer.bytes_frames / writer.n_frames) if writer and writer.n_frames else 0},
    }
    out.update(gauges.summary(sim.job, sim.history, m.height))  # a group-loaded test: load, CMOD, G_F
    return out


def validate(job, comm=None, ranks: int | None = None, batch_tiles: int | None = None):
    """The checks and figures of ``pdem validate`` (`pdem.run.validate.Figures`), the same on any
    rank count of ``comm`` and the values a run of the job uses; collective. ``ranks``: the
    rank count whose strips are checked (default: the size of ``comm``).

    A tiled specimen (``specimen.generator = "tiled"``) is built ``batch_tiles`` tiles at a
    time (default: whole columns of tiles, up to about 131,000 blocks) on every rank, each its tiles of the run's set-up,
    and dropped batch by batch (`pdem.run.tiled_check`): memory bounded by the batch.
    Any other specimen is built whole, on rank 0. Raises `InputError` on every rank."""
    comm = mpi.normalise(comm)
    if job.specimen.generator == "tiled":
        return check_tiled(job, comm, ranks, batch_tiles)
    result = None
    if mpi.rank(comm) == 0:
        try:
            result = figures(check_model(job, ranks=mpi.size(comm) if ranks is None else ranks))
        except InputError as exc:
            result = exc.messages
    result = mpi.bcast(comm, result)
    if isinstance(result, list):
        raise InputError(result)
    return result


def run(job, comm=None, out_dir: str | None = None, overwrite: bool = False, progress=None, restart=None,
        stop_requested=None) -> RunResult:
    """Run a job on ``comm`` (None: serial). Writes results.h5, summary.json and
    checkpoint.h5 to out_dir.

    ``restart``: a checkpoint.h5 to continue from (on any rank count); into the folder it
    came from, the earlier frames are carried over. ``stop_requested``: a callable that
    returns True when the run should stop cleanly (signals). Raises `InputError` for bad
    input (also an output folder that cannot be written or has too little free space) and
    `SimulationError` for a run that blew up; in the latter case the results written so
    far (and a last frame) are kept, and the last checkpoint is left as it was. Raises
    `OutputError` (a `SimulationError`) when an output cannot be written (disk full): the
    half-written files are removed, summary.json says what happened, and checkpoint.h5 is
    the last good one. After any other exception, too, no half-written file is left.
    """

    rank = 0 if comm is None else comm.rank
    t_setup = time.perf_counter()
    book = None
    memory.release()  # the start is what the process holds, not what its allocator kept of earlier work
    audit = _audit()
    if audit is not None:  # PDEM_AUDIT=1: book every message and the largest arrays (pdem/parallel/audit.py)
        book = audit.Book()
        comm = audit.wrap(mpi.normalise(comm), book)
        phases = audit.AuditPhases(book)
    else:
        phases = memory.Phases()
    start_rss = memory.interpreter_bytes()
    phases.begin("restart" if restart is not None else "setup")
    ck = setup = None
    # before any output or step: the time step, and the strips at this rank count (every
    # rank finds the same). The model checked is the model run. A restart reads this rank's
    # share of the checkpoint (checked, and cut into the strips of this rank count on the
    # restored positions) instead of building the specimen.
    if restart is not None:
        ck = load_checkpoint(restart, mpi.normalise(comm), job)
        errors = time_step_errors(job, ck.model)
        if errors:
            raise InputError(errors)
        model, n_blocks = ck.model, ck.n_blocks
    elif distributed_specimen(job):  # each rank builds its share (run/setup.py, run/mesh_setup.py)
        setup = distributed_setup(job, mpi.normalise(comm))
        model, n_blocks = setup.model, setup.n_blocks
    else:
        model = check_model(job, ranks=1 if comm is None else comm.size).model
        n_blocks = len(model.blocks.block_id)
    t_built = time.perf_counter()
    need_bytes = BYTES_NEEDED_PER_BLOCK * n_blocks
    previous = None
    if out_dir is not None:
        problem = None
        if rank == 0:
            try:
                if ck is not None:
                    previous = outdir.prepare_restart_output(out_dir, overwrite, need_bytes)
                else:
                    outdir.prepare_output(out_dir, overwrite, need_bytes)
            except InputError as exc:
                problem = str(exc)
        problem = mpi.bcast(mpi.normalise(comm), problem)
        if problem:
            raise InputError(problem)
    writer = ResultsWriter(out_dir, comm, job.output.writer) if out_dir is not None else None
    if writer is not None:
        writer.previous = previous
    memory.release()  # what the set-up freed, before the Simulation's arrays
    sim = Simulation(job, comm=comm, writer=writer, progress=progress, checkpoint=ck, model=model, setup=setup)
    sim.timers["setup"] += t_built - t_setup  # building (or reading) the model, before the Simulation
    if book is not None:
        phases.sim, sim.audit = sim, book
    phases.end()
    sim.phases, sim.start_rss = phases, start_rss
    sim.stop_requested = stop_requested
    ckpt_path = os.path.join(out_dir, outdir.CHECKPOINT) if out_dir is not None else None
    if ckpt_path:
        sim.checkpointer = lambda snap: write_checkpoint(snap, ckpt_path)
    error = None
    t0 = time.perf_counter()
    try:
        try:
            with phases("run"):
                sim.run()
        except SimulationError as exc:
            error = str(exc)
            sim.wall = time.perf_counter() - t0
        summary = _finish_output(sim, writer, out_dir, ckpt_path, error)
    except (Exception, KeyboardInterrupt) as exc:
        # an output that cannot be written (disk full), or an internal error: no half-written
        # file is left behind, and a summary says what happened
        if writer is None:
            raise
        message = outdir.describe_output_error(exc, out_dir, need_bytes)
        if message:
            if sim.size > 1 and sim.rank != 0:
                time.sleep(1.0)  # rank 0 speaks for the job (its abort ends this rank); else this one does
            _abandon_output(sim, writer, out_dir, message, output_failed=True)
            raise OutputError(message) from None
        what = "interrupted" if isinstance(exc, KeyboardInterrupt) else f"internal error: {type(exc).__name__}"
        _abandon_output(sim, writer, out_dir, f"{what}: {exc}".rstrip(": "), output_failed=False)
        raise
    if error:
        raise SimulationError(error)
    return RunResult(summary, getattr(sim, "history", {}), out_dir)


def _finish_output(sim, writer, out_dir, ckpt_path, error) -> dict:
    """The last frame, results.h5 moved into place, the final checkpoint, summary.json."""
    if writer is not None:
        if sim.record.last is not None:
            with sim.phases("frame"):
                writer.frame(sim.snapshot(), sim.record.last)
        summary = _summary(sim, writer, error)
        writer.close(sim.snapshot(), summary)
        with sim.phases("checkpoint"):
            if not error:
                write_checkpoint(sim.snapshot(), ckpt_path)
            else:  # the state at the failure, for inspection; checkpoint.h5 stays the last good one
                write_checkpoint(sim.snapshot(), os.path.join(out_dir, outdir.ERROR_CHECKPOINT))
                summary["error_checkpoint"] = outdir.ERROR_CHECKPOINT
        summary["memory"].update(_phase_memory(sim))  # with the final checkpoint's
        if getattr(sim, "audit", None) is not None:
            sim.phases.stop()
            summary["audit"] = _audit().report(sim.comm, sim.audit, sim)
        if sim.rank == 0:
            outdir.write_summary(out_dir, summary)
    else:
        summary = _summary(sim, None, error)
    return summary

