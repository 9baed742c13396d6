"""Peak memory per rank of a mesh's set-up: read whole (a .vtu) against converted (.h5).

    python -m scaling.mesh_memory --blocks 200000 --ranks 1 2 3

Makes a Voronoi specimen of that many blocks (0.2 x 0.1 m), writes it as a .vtu and
converts it (``pdem convert``) in a temporary folder; then for each rank count P runs
``mpirun -n P`` of a worker that builds the `Simulation` of a compression job on the mesh
(the whole read: `validate.check_model` on every rank, as `api.run` does; the converted
file: the distributed set-up, `pdem.run.mesh_setup`), runs 5 steps and prints the peak
RSS of every rank, the set-up's wall time and the state digest (the same for all runs).
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def worker(mode: str, path: str):
    from mpi4py import MPI
    from pdem.config import build_job
    from pdem.run.simulation import Simulation
    from pdem.run.validate import check_model
    comm = MPI.COMM_WORLD
    job = build_job({"specimen": {"file": path}, "loading": {"test": "compression", "platens": "fixed"}},
                    source="mesh-memory")
    t = time.perf_counter()
    if mode == "whole":
        sim = Simulation(job, comm=comm, model=check_model(job, ranks=comm.size).model)
    else:
        sim = Simulation(job, comm=comm)
    t = time.perf_counter() - t
    for _ in range(5):
        sim.step()
    sha = sim.state_sha256()
    peak = comm.gather(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, root=0)
    if comm.rank == 0:
        print(f"{mode:5s} P = {comm.size}: set-up {t:.1f} s, peak RSS per rank {[round(p) for p in peak]} MiB, "
              f"state_sha256 {sha[:16]}", flush=True)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--blocks", type=int, default=200000)
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--worker", nargs=2, metavar=("MODE", "FILE"), help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.worker:
        return worker(*a.worker)
    import warnings
    from pdem.config import build_job
    from pdem.io.meshfile import convert
    from pdem.specimen.generate import make_assembly
    from pdem.specimen.mesh import write_assembly
    folder = tempfile.mkdtemp(prefix="pdem-mesh-memory-")
    try:
        vtu, h5 = os.path.join(folder, "mesh.vtu"), os.path.join(folder, "mesh.h5")
        write_assembly(make_assembly(build_job({"specimen": {"width": 0.2, "height": 0.1, "n_blocks": a.blocks}},
                                               source="mesh-memory")), vtu)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            convert(vtu, h5)
        env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""),
                   PYTHONWARNINGS="ignore")
        for n in a.ranks:
            for mode, path in (("whole", vtu), ("h5", h5)):
                over = ["--oversubscribe"] if n > (os.cpu_count() or 1) else []
                subprocess.run([os.environ.get("MPIRUN", "mpirun"), *over, "-n", str(n), sys.executable, "-m",
                                "scaling.mesh_memory", "--worker", mode, path], env=env, cwd=ROOT, check=True)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
