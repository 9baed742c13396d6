"""The tiled set-up on any rank count builds the same specimen: digests of the assembly, the
model and the time step at P = 1, 2, 3, 4, 7 (and any others), compared.

    python -m scaling.invariance --blocks 20000 200000 --ranks 1 2 3 4 7

For each (N, P), one `mpirun -n P` process (``--oversubscribe`` above the core count) builds
the tiled specimen of a 1 x 2 prism with N blocks of the paper's size (`scaling.memory`'s
prism; fixed platens, so the platen bonds are built too, and a strength spread, so every
interface draws its own factor), makes the `Simulation` of step 0 and writes its checkpoint
(`pdem.io.checkpoint`, every table in global-id order, digested per chunk of 65,536 rows
whatever P is). From the file and the run it takes:

- ``assembly``: the SHA-256 of the checkpoint's block-chunk digests (every block field:
  position, angle, mass, inertia, radius, groups, gauge, ..., and the vertices, by block id);
- ``model``: the SHA-256 of its interface-chunk digests (ids, block ends, anchors, widths,
  lengths, kn, ks, strength factors, spring states, ..., by interface id) and of its
  contact-chunk digests (none at step 0);
- ``time_step``: the critical and the run's time step and the mean block size, as hex floats;
- ``header_sha256``: the checkpoint's digest of its attributes and small datasets (the
  effective job, the run's scalars, the specimen's constants, the platens);
- ``state_sha256``: the run's state digest at step 0 (`pdem.run.gather`);

and each rank's peak RSS and set-up seconds. Writes ``results/invariance.json``: every
digest, and ``all_agree``, True when every digest of every N is the same at every P.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

from .memory import prism_job
from .study import RESULTS, launcher, machine

DIGESTS = ("assembly", "model", "time_step", "header_sha256", "state_sha256", "n_interfaces")


def point(n: int, out: str) -> None:
    """Under mpirun: build the tiled specimen of n blocks, write its step-0 checkpoint into a
    temporary folder and, on rank 0, the digests to ``out`` (JSON)."""
    import h5py
    from mpi4py import MPI

    from pdem import memory
    from pdem.config import build_job
    from pdem.run.setup import tiled_setup
    from pdem.io.checkpoint_write import write_checkpoint
    from pdem.run.simulation import Simulation

    import tomllib
    comm = MPI.COMM_WORLD
    data = tomllib.loads(prism_job(n, "tiled", 0))
    data["loading"]["platens"] = "fixed"
    data["material"] = {"strength_spread": 0.2}
    data["solver"] = {"max_steps": 1}
    data["output"] = {"history_every": 1, "frame_every": 0, "checkpoint_every": 0}
    job = build_job(data, source=f"invariance-{n}")
    t0 = time.perf_counter()
    setup = tiled_setup(job, comm)
    sim = Simulation(job, comm=comm, model=setup.model, setup=setup)
    t_setup = time.perf_counter() - t0
    state = sim.state_sha256()
    folder = comm.bcast(tempfile.mkdtemp(prefix="pdem-invariance-") if comm.rank == 0 else None)
    path = os.path.join(folder, "checkpoint.h5")
    write_checkpoint(sim.snapshot(), path)
    per_rank = comm.gather({"peak_rss_bytes": memory.peak_bytes(), "setup_s": t_setup,
                            "blocks": int(sim.model.blocks.n_owned)})
    if comm.rank == 0:
        with h5py.File(path, "r") as h5:
            def of(*names):
                h = hashlib.sha256()
                for name in names:
                    h.update(h5["digests"][name][()].tobytes())
                return h.hexdigest()
            a = h5.attrs
            result = {
                "blocks": n, "ranks": comm.size,
                "assembly": of("blocks", "vertex_count"),
                "model": of("interfaces", "contacts", "contact_count"),
                "time_step": {"dt_critical": float(a["dt_critical"]).hex(), "dt": float(sim.model.dt).hex(),
                              "mean_size": float(a["mean_size"]).hex()},
                "header_sha256": str(a["header_sha256"]),
                "state_sha256": state,
                "n_interfaces": int(h5["interfaces"]["interface_id"].shape[0]),
                "checkpoint_bytes": os.path.getsize(path),
                "per_rank": per_rank,
            }
        with open(out, "w") as fh:
            json.dump(result, fh)
        shutil.rmtree(folder, ignore_errors=True)
    comm.Barrier()


def run_point(n: int, ranks: int) -> dict:
    tmp = tempfile.mkdtemp(prefix="pdem-invariance-run-")
    try:
        out = os.path.join(tmp, "point.json")
        cmd = launcher() + (["--oversubscribe"] if ranks > (os.cpu_count() or 1) else []) + [
            "-n", str(ranks), sys.executable, "-m", "scaling.invariance", "--point", str(n), "--out", out]
        t0 = time.perf_counter()
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode != 0:
            raise SystemExit(f"scaling.invariance: {' '.join(cmd)} failed ({p.returncode}):\n{p.stderr[-3000:]}")
        with open(out) as fh:
            got = json.load(fh)
        got["process_wall_s"] = time.perf_counter() - t0
        return got
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m scaling.invariance", description=__doc__.split("\n\n")[0])
    ap.add_argument("--blocks", type=int, nargs="+", default=[20000, 200000])
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2, 3, 4, 7])
    ap.add_argument("--out", default=None, help="results file (default results/invariance.json); with --point, "
                                                "the point's JSON")
    ap.add_argument("--point", type=int, default=None, help=argparse.SUPPRESS)  # one point, under mpirun
    args = ap.parse_args(argv)
    if args.point is not None:
        point(args.point, args.out)
        return 0
    meta = {"machine": machine(), "command": "python -m scaling.invariance " + " ".join(sys.argv[1:])}
    cases = []
    for n in args.blocks:
        points = []
        for p in args.ranks:
            pt = run_point(n, p)
            print(f"N = {n:>9,d}  P = {p}: assembly {pt['assembly'][:12]}  model {pt['model'][:12]}  "
                  f"dt {pt['time_step']['dt']}  state {pt['state_sha256'][:12]}  "
                  f"peak RSS {max(r['peak_rss_bytes'] for r in pt['per_rank']) / 2 ** 20:.0f} MiB/rank "
                  f"({sum(r['peak_rss_bytes'] for r in pt['per_rank']) / 2 ** 20:.0f} MiB in all)", flush=True)
            points.append(pt)
        agree = {key: len({json.dumps(pt[key], sort_keys=True) for pt in points}) == 1 for key in DIGESTS}
        cases.append({"blocks": n, "ranks": args.ranks, "agree": agree, "all_agree": all(agree.values()),
                      "points": points})
    result = {**meta, "all_agree": all(c["all_agree"] for c in cases), "cases": cases}
    out = args.out or os.path.join(RESULTS, "invariance.json")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as fh:
        json.dump(result, fh, indent=1)
    print(f"all digests agree at every rank count: {result['all_agree']}; written to {out}")
    return 0 if result["all_agree"] else 1


if __name__ == "__main__":
    sys.exit(main())
