"""Command line: ``pdem run | resume | sweep | validate | convert | info | export | plot``.

This is the one place that starts MPI. A user mistake prints one line per problem and
exits with status 2 (no traceback); a run that blows up exits with status 3 after writing
what it has, as does one whose output cannot be written (disk full: one line, the rank
that meets it ends the job); an unexpected error on any rank aborts every rank with that
rank's message. SIGTERM, SIGUSR1 and a first Ctrl-C stop the run cleanly with a
checkpoint; a second Ctrl-C stops it at once (docs/output.md, "Faults and safety").
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings

from . import __version__
from .errors import InputError, PdemError
from .io import outdir
from .parallel import comm as mpi

EPILOG = """exit status: 0 success (also after SIGTERM, SIGUSR1 or one Ctrl-C: stopped with a checkpoint),
2 bad input (job file, mesh, options, checkpoint, an output folder that is not writable or too full),
3 the run blew up (results written so far are kept) or its output could not be written (disk full;
the last checkpoint is kept), 1 internal error, 130 a second Ctrl-C."""

SWEEP_EPILOG = """exit status: 0 every point finished, 2 bad input (the sweep file or one of its points: nothing
ran), 3 one or more points failed (the others ran; their errors are in DIR/sweep.csv), 1 not every
point finished (stopped by a signal: run the same command again to go on)."""


CONVERT_EPILOG = """exit status: 0 written, 2 bad input (an unreadable or refused mesh, an output that cannot
be written: no file is left), 1 internal error."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pdem", description="2D polygon discrete element fracture code "
                                "(Lee, Rhie & Kim 2003), MPI-parallel.", epilog=EPILOG)
    p.add_argument("--version", action="version", version=f"pdem {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run a job file", epilog=EPILOG)
    r.add_argument("job", help="TOML job file")
    r.add_argument("--out", help="output folder (default: results/<job name>)")
    r.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a job key (repeatable); the value is read as TOML")
    r.add_argument("--overwrite", action="store_true", help="replace results already in the output folder")
    r.add_argument("--quiet", action="store_true", help="no progress bar (batch logs)")
    r.add_argument("--restart", metavar="CHECKPOINT", help="continue from a checkpoint.h5 (any rank count)")
    u = sub.add_parser("resume", help="continue the run in DIR from DIR/checkpoint.h5, with its own job")
    u.add_argument("dir")
    u.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a key of the saved job (loading, solver, output: e.g. a new max_strain)")
    u.add_argument("--quiet", action="store_true")
    w = sub.add_parser("sweep", help="a parameter study: run every point of a sweep file (resumable)",
                       description="Run every point of a sweep file (a job and a [sweep] table of keys and "
                       "value lists, combined as a Cartesian product; [sweep.zip] lists vary together) into "
                       "DIR/<point name>/, J points at a time, each on P ranks; write DIR/sweep.csv and "
                       "sweep.json. A finished point whose effective job is unchanged is skipped; a stopped "
                       "or killed one resumes from its checkpoint; a failed one is recorded and the others go "
                       "on. See docs/sweeps.md.", epilog=SWEEP_EPILOG)
    w.add_argument("sweep", help="TOML sweep file")
    w.add_argument("--out", help="output folder (default: results/<sweep file name>)")
    w.add_argument("--parallel", type=int, default=1, metavar="J", help="points run at once (default 1)")
    w.add_argument("--ranks", type=int, default=1, metavar="P", help="MPI ranks per point (default 1)")
    w.add_argument("--mpirun", default=os.environ.get("MPIRUN", "mpirun"), metavar="CMD",
                   help="launcher put before '-n P' for P > 1 (default: $MPIRUN or mpirun; 'srun' in SLURM)")
    w.add_argument("--dry-run", action="store_true", help="list the points, what each needs and its command")
    w.add_argument("--slurm", action="store_true",
                   help="write DIR/sweep.sbatch, a SLURM job array with one task per point, and print how to "
                   "submit it and collect the table")
    w.add_argument("--collect", action="store_true", help="only write the table from the point folders")
    w.add_argument("--point", type=int, default=None, metavar="I",
                   help="run point I only (0-based; what an array task of --slurm does)")
    v = sub.add_parser("validate", help="check a job file (and build its specimen) without running it",
                       epilog=EPILOG)
    v.add_argument("job")
    v.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    v.add_argument("--ranks", type=int, default=None, metavar="N",
                   help="also check that the specimen can be cut into N strips (the rank count of the run; "
                   "default: the processes of this command, 1 without mpirun)")
    v.add_argument("--batch-tiles", type=int, default=None, metavar="K",
                   help="a tiled specimen (specimen.generator = 'tiled') is built and checked K tiles at a time "
                   "on each process, in memory bounded by the batch (default: whole columns of tiles, up to about "
                   "131,000 blocks); under mpirun each process takes its tiles of the run's set-up")
    c = sub.add_parser("convert", help="check an imported mesh once and write it as HDF5 for a distributed set-up",
                       description="Read MESH (any mesh meshio reads: .vtu, .msh, ...), check and repair its cells "
                       "as a job would (docs/meshes.md: repairs are warned, problems refused, naming the cells by "
                       "their ids in MESH) and write them to OUT.h5: the cells in CSR form (vertex pointer, vertex "
                       "coordinates, point numbers), their ids in MESH, cell data. A job with specimen.file = "
                       "OUT.h5 is set up by every rank reading only its slab of cells.", epilog=CONVERT_EPILOG)
    c.add_argument("mesh", help="the mesh file to convert")
    c.add_argument("out", help="the HDF5 file to write (OUT.h5; written as OUT.h5.part, then renamed)")
    e = sub.add_parser("export", help="export frames of an output folder (VTU files for ParaView)")
    e.add_argument("dir")
    e.add_argument("--vtu", action="store_true", required=True,
                   help="write DIR/vtu/frame_<k>.vtu (blocks as polygons, interfaces as lines) and frames.pvd")
    e.add_argument("--frames", default=None, metavar="K,K,...",
                   help="frame numbers to export, negative from the end (default: all)")
    e.add_argument("--pieces", action="store_true",
                   help="write each frame as DIR/vtu/frame_<k>.pvtu with one .vtu piece per owner rank")
    i = sub.add_parser("info", help="summarise an output folder")
    i.add_argument("dir")
    i.add_argument("--json", action="store_true", help="print summary.json as it is")
    from .plot.command import add_parser as add_plot_parser
    add_plot_parser(sub)
    return p


_SIGNALLED = []
_OUT = []  # the output folder of the run, for a second Ctrl-C


def _stop_at_once(rank: int):
    """The second Ctrl-C: leave no half-written file and a summary that says so, and exit
    now with status 130 (an exception raised here could land in a destructor, where Python
    drops it). checkpoint.h5 is always complete: it is the last one written."""
    out = _OUT[0] if _OUT else None
    if out:
        outdir.discard_half_written(out)
        if rank == 0:
            s = {"pdem_version": __version__, "stop_reason": "error", "error": "interrupted at once (second Ctrl-C)",
                 "results": outdir.present(out, outdir.RESULTS),
                 "checkpoint": outdir.present(out, outdir.CHECKPOINT)}
            try:
                outdir.write_summary(out, s)
            except OSError:
                pass
    print("pdem: interrupted at once; checkpoint.h5, if any, is the last one written", file=sys.stderr, flush=True)
    os._exit(130)


def _install_signal_handlers(rank: int = 0):
    """SIGTERM / SIGUSR1 (what batch schedulers send before the wall-time kill) and SIGINT
    (Ctrl-C): finish the current sampling interval, write results and a checkpoint, and
    stop. A second SIGINT stops at once (`_stop_at_once`)."""
    import signal

    def handler(signum, frame):
        if signum == signal.SIGINT and signal.SIGINT in _SIGNALLED:
            _stop_at_once(rank)
        _SIGNALLED.append(signum)
        if signum == signal.SIGINT and rank == 0:
            print("pdem: interrupted: stopping with a checkpoint at the end of this sampling interval "
                  "(Ctrl-C again to stop at once)", file=sys.stderr, flush=True)

    for sig in (signal.SIGTERM, signal.SIGUSR1, signal.SIGINT):
        signal.signal(sig, handler)


def _quiet_hdf5_aftermath():
    """After a failed HDF5 write (disk full), h5py reports again, for every object of that
    file freed later, "Exception ignored ... file write failed": pdem's own one-line error
    says it once."""
    unraisable, excepthook = sys.unraisablehook, sys.excepthook

    def quiet_unraisable(u):
        if "file write failed" not in str(u.exc_value):
            unraisable(u)

    def quiet_excepthook(kind, value, tb):  # h5py's deallocators print through this too
        if "file write failed" not in str(value):
            excepthook(kind, value, tb)

    sys.unraisablehook, sys.excepthook = quiet_unraisable, quiet_excepthook


def cmd_run(args, comm) -> int:
    from . import api
    from .run.progress import Progress
    rank = 0 if comm is None else comm.rank
    restart = getattr(args, "restart", None)
    if args.command == "resume":
        restart = os.path.join(args.dir, outdir.CHECKPOINT)
        if not os.path.exists(restart):
            raise InputError(f"{args.dir}: no checkpoint.h5 here to resume from")
        from .io.checkpoint import read_header
        from .config import build_job, tomllib
        saved = tomllib.loads(read_header(restart)["attrs"]["config"])
        # the saved job has every default filled in: the rules about keys the user set
        # look only at what this resume changes (the run already passed them)
        job = build_job(saved, source=restart, overrides=args.set, given=())
        out, overwrite = args.dir, True
    else:
        job = api.load_job(args.job, overrides=args.set)
        out = args.out or os.path.join("results", os.path.splitext(os.path.basename(args.job))[0])
        overwrite = args.overwrite or restart is not None
    _OUT[:] = [out]
    _install_signal_handlers(rank)
    _quiet_hdf5_aftermath()
    progress = Progress(job, enabled=(rank == 0 and not args.quiet and sys.stderr.isatty()))
    try:
        result = api.run(job, comm=comm, out_dir=out, overwrite=overwrite, progress=progress, restart=restart,
                         stop_requested=lambda: bool(_SIGNALLED))
    finally:
        progress.close()
    s = result.summary
    if rank == 0:
        print(f"pdem: {s['n_blocks']} blocks, {s['steps']} steps in {s['wall_s']:.1f} s "
              f"({s['block_steps_per_s'] / 1e6:.2f} M block-steps/s), {_peak_text(s, job)}, "
              f"{s['cracked_interfaces']} cracks, stop: {s['stop_reason']}; "
              f"results in {out} (writer: {s['output']['writer']})")
    return 0


def _peak_text(s: dict, job) -> str:
    """'peak 31.2 MPa at strain 1.2e-03', or for a group-loaded test 'peak load 37.3 kN (thickness
    1 m) at deflection 7.10 um, CMOD 3.20 um, G_F 95.1 J/m^2'."""
    if "peak_load_N" not in s:
        return f"peak {s['peak_stress_Pa'] / 1e6:.2f} MPa at strain {s['strain_at_peak']:.3e}"
    text = (f"peak load {s['peak_load_N'] / 1e3:.4g} kN (thickness {job.specimen.thickness:g} m) at deflection "
            f"{s['deflection_at_peak_m'] * 1e6:.4g} um")
    if s.get("cmod_at_peak_m") is not None:
        text += f", CMOD {s['cmod_at_peak_m'] * 1e6:.4g} um"
    gf = s["specific_fracture_energy_J_per_m2"]
    return text + (f", G_F {gf:.4g} J/m^2" if s["separated"] else
                   f", G_F > {gf:.4g} J/m^2 (not separated: the load did not stay below "
                   f"loading.stop_fraction = {job.loading.stop_fraction:g} of its peak)")


def cmd_sweep(args) -> int:
    from .study import sweep as sw
    from .study.sweep_run import Runner, dry_run
    if args.parallel < 1 or args.ranks < 1:
        raise InputError(f"--parallel {args.parallel} --ranks {args.ranks}: expected positive integers")
    sweep = sw.load_sweep(args.sweep)
    out = args.out or os.path.join("results", os.path.splitext(os.path.basename(args.sweep))[0])
    if args.point is not None and not 0 <= args.point < len(sweep.points):
        raise InputError(f"--point {args.point}: the sweep has points 0 to {len(sweep.points) - 1}")
    if args.dry_run:
        n = dry_run(sweep, out, args.ranks, args.mpirun)
        print(f"[sweep] {n} points, all valid; dry run: nothing ran")
        return 0
    if args.collect:
        os.makedirs(out, exist_ok=True)
        table = sw.collect(out, sweep)
        st = table.column("status")
        print(f"[sweep] {len(st)} points, {st.count('done')} done, {st.count('failed')} failed: table in "
              f"{os.path.join(out, sw.TABLE_CSV)} and {sw.TABLE_JSON}")
    elif args.slurm:
        from .study.sweep_slurm import write_array_script
        path, submit, collect = write_array_script(sweep, out, args.ranks, args.sweep)
        print(f"[sweep] {len(sweep.points)} points: wrote {path}\n  submit:  {submit}\n  then:    {collect}")
        return 0
    else:
        table = Runner(sweep, out, args.parallel, args.ranks, args.mpirun,
                       log=lambda m: print(m, flush=True)).run(only=args.point)
    st = table.column("status")
    return 0 if all(s == "done" for s in st) else (3 if "failed" in st else 1)


def cmd_validate(args, comm) -> int:
    from . import api
    from .config import load_job
    errors = [f"--{key.replace('_', '-')} {value}: expected a positive integer"
              for key, value in (("ranks", args.ranks), ("batch_tiles", args.batch_tiles))
              if value is not None and value < 1]
    try:
        job = load_job(args.job, overrides=args.set)
    except InputError as exc:
        raise InputError(errors + exc.messages) from None
    if args.batch_tiles is not None and job.specimen.generator != "tiled":
        errors.append(f"--batch-tiles {args.batch_tiles}: only for a tiled specimen (specimen.generator = 'tiled'); "
                      f"{args.job} has generator = {job.specimen.generator!r}")
    if errors:
        raise InputError(errors)
    f = api.validate(job, comm=comm, ranks=args.ranks, batch_tiles=args.batch_tiles)
    damping = f"local {f.local_damping:g}" if f.local_damping > 0 else f"{f.alpha:.3g} 1/s"
    if mpi.rank(comm) == 0:
        print(f"{args.job}: ok: {f.n_blocks} blocks, {f.n_interfaces} interfaces, time step {f.dt:.3g} s "
              f"(critical {f.dt_critical:.3g} s), damping {damping}, strips along {f.axis} for up to "
              f"{f.usable_ranks} ranks")
    return 0


def cmd_convert(args) -> int:
    from .io.meshfile import convert
    cells = convert(args.mesh, args.out)
    print(f"pdem: {args.out}: {len(cells.vert_ptr) - 1} cells, {len(cells.verts)} vertices"
          f"{f', {len(cells.notes)} kinds of repair' if cells.notes else ''} (from {args.mesh})")
    return 0


def cmd_export(args) -> int:
    from .io.vtu import export_vtu
    frames = None
    if args.frames:
        try:
            frames = [int(x) for x in args.frames.split(",") if x.strip()]
        except ValueError:
            raise InputError(f"--frames {args.frames}: expected comma-separated frame numbers") from None
    files = export_vtu(args.dir, frames, pieces=args.pieces)
    kind = "VTU/PVTU" if args.pieces else "VTU"
    print(f"pdem: wrote {len(files) - 1} {kind} files and {files[-1]}")
    return 0


def cmd_info(args) -> int:
    path = os.path.join(args.dir, outdir.SUMMARY)
    if not os.path.exists(path):
        raise InputError(f"{args.dir}: no summary.json here (not a pdem output folder?)")
    with open(path) as fh:
        s = json.load(fh)
    if args.json:
        print(json.dumps(s, indent=2))
        return 0
    keys = ("job", "n_blocks", "n_interfaces", "n_ranks", "steps", "simulated_time_s", "wall_s",
            "block_steps_per_s", "peak_stress_Pa", "strain_at_peak", "final_stress_Pa", "load_group", "peak_load_N",
            "deflection_at_peak_m", "cmod_at_peak_m", "separated", "work_of_fracture_J", "ligament_area_m2",
            "specific_fracture_energy_J_per_m2", "failed_springs", "cracked_interfaces", "energy_balance_error",
            "stop_reason", "state_sha256")
    w = max([22] + [len(k) + 1 for k in keys if k in s])
    for k in keys:
        if k in s:
            print(f"{k:{w}s} {s[k]}")
    if s.get("error"):
        print(f"{'error':{w}s} {s['error']}")
    print(f"{'writer':{w}s} {s.get('output', {}).get('writer', '?')}")
    return 0


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    comm = None
    warnings.showwarning = lambda m, *_: (comm and comm.rank) or print(f"pdem: warning: {m}", file=sys.stderr)
    try:
        if args.command in ("run", "resume"):
            comm = mpi.world()
            return cmd_run(args, comm)
        if args.command == "validate":
            comm = mpi.normalise(mpi.world())
            return cmd_validate(args, comm)
        if args.command == "sweep":
            return cmd_sweep(args)
        if args.command == "export":
            return cmd_export(args)
        if args.command == "convert":
            return cmd_convert(args)
        if args.command == "plot":
            from .plot.command import main as cmd_plot
            return cmd_plot(args)
        return cmd_info(args)
    except PdemError as exc:
        rank, several = mpi.rank(comm), mpi.size(comm) > 1
        if getattr(exc, "abort_all", False):
            # an output that could not be written (disk full): met on this rank only, the
            # others may wait in a collective; and HDF5 may crash at exit on a file whose
            # close failed, so end here, past the interpreter's clean-up
            print(f"pdem: error: {f'rank {rank}: ' if several else ''}{exc}", file=sys.stderr, flush=True)
            sys.stdout.flush()
            mpi.abort(comm, exc.exit_status)
            os._exit(exc.exit_status)
        if rank == 0 or not isinstance(exc, InputError):
            for line in str(exc).splitlines():
                print(f"pdem: error: {line}", file=sys.stderr)
        if args.command == "validate" and several and isinstance(exc, InputError):
            # raised on every rank alike: none exits (and has mpirun end the others) before rank 0 has printed
            sys.stderr.flush()
            mpi.barrier(comm)
        return exc.exit_status
    except KeyboardInterrupt:
        print("pdem: interrupted at once; checkpoint.h5, if any, is the last one written", file=sys.stderr, flush=True)
        mpi.abort(comm, 130)
        return 130
    except Exception as exc:  # an internal error: end every rank, not just this one
        if mpi.size(comm) > 1:
            import traceback
            traceback.print_exc()
            print(f"pdem: rank {comm.rank}: internal error: {exc}; aborting all ranks", file=sys.stderr)
            sys.stderr.flush()
            mpi.abort(comm, 1)
        raise


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
