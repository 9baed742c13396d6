"""The distributed set-up of a converted mesh under MPI (pdem/run/mesh_setup.py): run under
``mpirun -n P python -m pytest tests/mpi`` (P = 2, 3, ...).

Every rank reads only its slab of the .h5 file that ``pdem convert`` wrote; the specimen,
and the run on it, must be bit for bit those of the same mesh read whole on one rank (the
.vtu it was converted from). Collectives come before any rank-local assertion.
"""

import os
import shutil
import tempfile

import numpy as np
import pytest

mpi4py = pytest.importorskip("mpi4py")
from mpi4py import MPI  # noqa: E402

from pdem.config import build_job  # noqa: E402
from pdem.errors import InputError  # noqa: E402
from pdem.run.simulation import Simulation  # noqa: E402
from setup_helpers import job_of, run  # noqa: E402

COMM = MPI.COMM_WORLD


@pytest.fixture(scope="module")
def meshes():
    """(folder, the .vtu of a 600-cell Voronoi specimen with cell data, its converted .h5),
    made by rank 0."""
    folder = None
    if COMM.rank == 0:
        from pdem.io.meshfile import convert
        from pdem.specimen.generate import make_assembly
        from pdem.specimen.mesh import write_assembly
        import meshio
        folder = tempfile.mkdtemp(prefix="pdem-mesh-mpi-")
        asm = make_assembly(build_job({"specimen": {"width": 0.2, "height": 0.1, "n_blocks": 600, "seed": 3}},
                                      source="mesh-mpi"))
        vtu = os.path.join(folder, "wall.vtu")
        write_assembly(asm, vtu)
        mesh = meshio.read(vtu)  # a cell-data field for a group: the cells left of x = 0.03
        left = [(asm.centroid[ids, 0] < 0.03).astype(np.int64) for ids in mesh.cell_data["block_id"]]
        mesh.cell_data["left"] = left
        mesh.write(vtu)
        convert(vtu, os.path.join(folder, "wall.h5"))
    folder = COMM.bcast(folder)
    yield folder, os.path.join(folder, "wall.vtu"), os.path.join(folder, "wall.h5")
    COMM.barrier()
    if COMM.rank == 0:
        shutil.rmtree(folder, ignore_errors=True)


def job(path, **sections):
    return job_of({"file": path}, "mesh-mpi", **sections)


def test_converted_mesh_runs_as_the_mesh_read_whole_on_any_rank_count(meshes):
    _, vtu, h5 = meshes
    whole, par = run(job(vtu), None, 300), run(job(h5), COMM, 300)
    one = run(job(h5), None, 300)  # the distributed set-up on one rank
    same = whole.state_sha256() == par.state_sha256()  # collective
    owned = COMM.allreduce(par.model.blocks.n_owned)
    ifaces = COMM.allreduce(int(np.count_nonzero(np.isin(par.model.ifaces.block_a,
                                                         par.model.blocks.block_id[:par.model.blocks.n_owned]))))
    assert same and one.state_sha256() == whole.state_sha256()
    assert owned == par.n_global == 600
    assert par.model.dt_critical == whole.model.dt_critical
    assert ifaces >= whole.model.ifaces.n  # every interface is on the rank of its block a (and maybe of b)
    for key, values in whole.history.items():
        assert np.array_equal(np.asarray(values), np.asarray(par.history[key])), key
    assert whole.record.last["stress"] > 0


def test_converted_mesh_interfaces_have_the_ids_of_the_whole_mesh(meshes):
    _, vtu, h5 = meshes
    whole = Simulation(job(vtu), comm=None).model.ifaces
    f = Simulation(job(h5), comm=COMM).model.ifaces
    got = COMM.allgather((f.interface_id, f.block_a, f.block_b, f.kn, f.rho_a))
    ids = np.concatenate([g[0] for g in got])
    _, first = np.unique(ids, return_index=True)
    cols = [np.concatenate([g[k] for g in got])[first] for k in range(1, 5)]
    assert np.array_equal(np.unique(ids), whole.interface_id)
    for mine, theirs in zip(cols, (whole.block_a, whole.block_b, whole.kn, whole.rho_a)):
        assert np.array_equal(mine, theirs)


def test_cell_data_groups_select_the_same_blocks(meshes):
    _, vtu, h5 = meshes
    groups = [{"name": "left", "cell_data": "left", "value": 1, "fixed": True}]
    kw = {"loading": {"test": "none", "ramp_time": 1e-5}, "groups": groups}
    whole, par = run(job(vtu, **kw), None, 100), run(job(h5, **kw), COMM, 100)
    same = whole.state_sha256() == par.state_sha256()
    count = COMM.allreduce(int(np.count_nonzero(par.model.blocks.group[:par.model.blocks.n_owned] == 0)))
    assert same
    assert count == int(np.count_nonzero(whole.model.blocks.group == 0)) > 0
    assert par.model.groups[0].count == count


def test_an_edge_of_three_cells_is_refused_on_every_rank_naming_its_cells(meshes):
    folder = meshes[0]
    path = os.path.join(folder, "crowded.h5")
    if COMM.rank == 0:  # three triangles on the edge (0, 0)-(1, 0); written directly (convert refuses it)
        from pdem.io.meshfile import write_mesh_file
        from pdem.specimen.mesh import CheckedCells
        pts = np.array([[0, 0], [1, 0], [0.5, 1], [0.5, -1], [0.5, -2], [3, 0], [4, 0], [3.5, 1]], float)
        rings = [[0, 1, 2], [1, 0, 3], [1, 0, 4], [5, 6, 7]]
        xy = np.concatenate([pts[r] for r in rings])
        write_mesh_file(CheckedCells(np.array([0, 3, 6, 9, 12]), xy, np.concatenate(rings), np.array([4, 5, 6, 7]),
                                     np.zeros(4, np.int8), {}, []), path, "crowded.vtu")
    COMM.barrier()
    with pytest.raises(InputError) as err:
        Simulation(job(path, loading={"test": "none"}, solver={"time_step": 1e-8}), comm=COMM)
    assert "is shared by 3 cells (4, 5, 6)" in str(err.value)


def test_a_rank_without_cells_takes_part_in_every_collective(meshes):
    if COMM.size == 1:
        pytest.skip("needs a rank without cells")
    folder = meshes[0]
    path = os.path.join(folder, "one.h5")
    if COMM.rank == 0:  # one cell: rank 0's slab is empty
        from pdem.io.meshfile import write_mesh_file
        from pdem.specimen.mesh import CheckedCells
        xy = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
        write_mesh_file(CheckedCells(np.array([0, 4]), xy, np.array([0, 2, 3, 1]), np.array([0]),
                                     np.zeros(1, np.int8), {}, []), path, "one.vtu")
    COMM.barrier()
    with pytest.raises(InputError) as err:
        Simulation(job(path, loading={"test": "none"}, solver={"time_step": 1e-8}), comm=COMM)
    assert "strips are too narrow for the halo width" in str(err.value)
    one = Simulation(job(path, loading={"test": "none"}, solver={"time_step": 1e-8}), comm=None)
    assert one.n_global == 1 and one.model.ifaces.n == 0
