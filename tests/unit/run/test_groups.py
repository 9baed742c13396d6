"""[[groups]]: parsing and validation, and the three conditions on the two-square assembly.

Blocks A = [0, 1]^2 (gid 0) and B = [1, 2] x [0, 1] (gid 1), as in conftest.py; the
groups select them with ``near`` their centroids (0.5, 0.5) and (1.5, 0.5).
"""

import math

import numpy as np
import pytest

from pdem.config import build_job, tomllib
from pdem.errors import InputError
from pdem.run.simulation import Simulation

from conftest import two_squares

BASE = {"loading": {"test": "none", "ramp_time": 0.0}, "solver": {"damping": 0.0}}


def job_with(groups, **sections):
    data = {k: dict(v) for k, v in BASE.items()}
    for name, vals in sections.items():
        data.setdefault(name, {}).update(vals)
    data["groups"] = groups
    return build_job(data, source="g.toml")


def A(**cond):
    return {"name": "a", "near": [0.5, 0.5], **cond}


def B(**cond):
    return {"name": "b", "near": [1.5, 0.5], **cond}


def run(job, steps, bonded=True):
    sim = Simulation(job, assembly=two_squares(bonded=bonded))
    for _ in range(steps):
        sim.step()
    return sim


# ------------------------------------------------------------------ job file
def test_groups_parse_and_round_trip():
    job = job_with([A(fixed=True), B(velocity=[1e-3, 0.0]),
                    {"name": "top-load", "region": [0, 0.9, 2, 2], "force": [0, -5.0]}])
    assert [g.kind for g in job.groups] == ["fixed", "velocity", "force"]
    again = build_job(tomllib.loads(job.to_toml()), source="again")
    assert again.groups == job.groups


@pytest.mark.parametrize("groups, expected", [
    ([A(fixed=True), B(velocity=[1.0, 2.0, 3.0])], "g.toml: groups[1].velocity = [1.0, 2.0, 3.0]: expected a list of two"),
    ([A()], "g.toml: groups[0]: no condition; expected exactly one of fixed = true"),
    ([A(fixed=True, force=[1.0, 0.0])], "g.toml: groups[0]: both fixed and force"),
    ([{"name": "a", "region": [0, 0, 1, 1], "near": [0, 0], "fixed": True}], "groups[0]: both region and near"),
    ([{"name": "a", "region": [1, 0, 0, 1], "fixed": True}], "groups[0].region = [1.0, 0.0, 0.0, 1.0]: expected"),
    ([A(fixed=True, veloctiy=[0, 0])], "groups[0].veloctiy: unknown key; did you mean 'velocity'?"),
    ([A(fixed=True), A(fixed=True)], "groups[1].name = 'a': already the name of groups[0]"),
    ([{"near": [0, 0], "fixed": True}], "groups[0]: no name"),
    ([{"name": "a b", "near": [0, 0], "fixed": True}], "groups[0].name = 'a b': expected letters"),
    ({"name": "a"}, "groups = "),
])
def test_group_errors_name_the_table_and_key(groups, expected):
    with pytest.raises(InputError) as exc:
        job_with(groups)
    assert any(m.startswith(expected) or expected in m for m in exc.value.messages), exc.value.messages


def test_empty_or_overlapping_selection_is_an_error():
    with pytest.raises(InputError, match=r"groups\[0\]\.region = \[5\.0, 5\.0, 6\.0, 6\.0\]: selects no block"):
        Simulation(job_with([{"name": "a", "region": [5, 5, 6, 6], "fixed": True}]), assembly=two_squares())
    with pytest.raises(InputError, match=r"groups\[1\].*already in groups\[0\]"):
        Simulation(job_with([A(fixed=True), {"name": "b", "region": [0, 0, 2, 1], "fixed": True}]),
                   assembly=two_squares())


# ------------------------------------------------------------------ conditions
def test_fixed_group_does_not_move_and_velocity_group_moves_v_t():
    v = (2e-3, -1e-3)
    sim = run(job_with([A(fixed=True), B(velocity=list(v))]), 200)
    b = sim.model.blocks
    t = sim.time
    assert np.array_equal(b.position[0], [0.5, 0.5]) and b.angle[0] == 0.0
    assert np.allclose(b.position[1], [1.5 + v[0] * t, 0.5 + v[1] * t], rtol=0, atol=1e-13)  # 200 roundings of x += dt v at |x| = 1.5
    assert b.angle[1] == 0.0 and b.angular_velocity[1] == 0.0
    s = sim.sample()
    assert math.isclose(s["group_b_ux"], v[0] * t, rel_tol=1e-5) and s["group_a_ux"] == 0.0  # x - x0 at |x| = 1.5
    # the stretched bond pulls B back (-x) and A forward: the supports hold against it
    assert s["group_b_fx"] > 0 and s["group_a_fx"] < 0
    assert abs(s["energy_error"]) < 1e-4  # the leapfrog work of a stiff bond, O(1/steps)


def test_force_group_accelerates_a_free_block_at_f_over_m():
    f = (3.0e8, -1.0e8)
    sim = run(job_with([B(force=list(f))]), 100, bonded=False)
    b = sim.model.blocks
    m, t = b.mass[1], sim.time
    assert np.allclose(b.position[1] - [1.5, 0.5], 0.5 * np.array(f) / m * t * t, rtol=1e-7, atol=0)
    assert np.array_equal(b.position[0], [0.5, 0.5])  # A feels nothing
    s = sim.sample()
    assert (s["group_b_fx"], s["group_b_fy"]) == pytest.approx(f, rel=1e-12)
    assert abs(s["energy_error"]) < 1e-9


def test_reaction_equals_the_bond_force_in_a_static_case():
    """B pulled by 1 MN, A held: at rest, A's reaction is the bond force, and equals -F."""
    F = 1.0e6
    sim = run(job_with([A(fixed=True), B(force=[F, 0.0])], solver={"damping": 2.0e4},
                           contact={"a1": 0.0, "a2": 0.0}), 3000)
    s = sim.sample()
    # A's reaction is minus the force of its interface on it, exactly
    assert s["group_a_fx"] == -sim.force[0, 0] and s["group_a_fy"] == -sim.force[0, 1]
    assert s["group_a_fx"] == pytest.approx(-F, rel=1e-6)
    assert abs(s["group_a_fy"]) < 1e-6 * F
    assert np.abs(sim.model.blocks.velocity[1]).max() < 1e-9


def test_roller_holds_one_component_only():
    """A roller (fixed, components = "y") under gravity [-2, -10]: slides along x at gx (away from B), y held."""
    g = (-2.0, -10.0)
    sim = run(job_with([A(fixed=True, components="y")], solver={"damping": 0.0, "gravity": list(g)}), 100,
              bonded=False)
    b = sim.model.blocks
    t = sim.time
    assert b.position[0, 1] == 0.5 and b.velocity[0, 1] == 0.0
    assert b.position[0, 0] - 0.5 == pytest.approx(0.5 * g[0] * t * t, rel=1e-6)
    s = sim.sample()
    assert s["group_a_fx"] == 0.0 and s["group_a_fy"] == pytest.approx(-b.mass[0] * g[1], rel=1e-12)
    assert abs(s["energy_error"]) < 1e-9
    with pytest.raises(InputError, match=r"groups\[0\]\.components = 'y': goes with fixed or velocity"):
        job_with([A(force=[1.0, 0.0], components="y")])


# ------------------------------------------------------------------ selection by imported cell data
def test_cell_data_selects_blocks_of_an_imported_mesh(tmp_path):
    """A 4 x 3 grid of quads with a `tag` cell field: the group tagged 2 is held fixed, and
    an unknown field or a generated specimen is refused with the group's key."""
    import meshio
    nx, ny, d = 4, 3, 0.02
    xs, ys = np.meshgrid(np.arange(nx + 1) * d, np.arange(ny + 1) * d, indexing="ij")
    pts = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)])
    vid = lambda i, j: i * (ny + 1) + j  # noqa: E731
    quads = np.array([[vid(i, j), vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)]
                      for i in range(nx) for j in range(ny)])
    tag = np.array([2 if i == 0 else 7 for i in range(nx) for j in range(ny)])  # the left column
    mesh_path = tmp_path / "grid.vtu"
    meshio.Mesh(pts, [("quad", quads)], cell_data={"tag": [tag]}).write(str(mesh_path))
    group = {"name": "left", "cell_data": "tag", "value": 2, "fixed": True}
    job = job_with([group], specimen={"file": str(mesh_path)},
                   solver={"gravity": [0.0, -9.81], "damping": 0.0})
    assert job.groups[0].cell_data == "tag" and job.groups[0].value == 2.0
    sim = Simulation(job)
    b = sim.model.blocks
    held = np.nonzero(b.fixed[:b.n_owned])[0]
    assert sorted(b.block_id[held]) == sorted(np.nonzero(tag == 2)[0])
    x0 = b.position.copy()
    for _ in range(20):
        sim.step()
    assert np.array_equal(b.position[held], x0[held])  # held
    assert not np.array_equal(b.position, x0)  # the rest falls
    with pytest.raises(InputError, match=r"groups\[0\]\.cell_data = 'colour': no such cell-data field in .*tag"):
        Simulation(job_with([dict(group, cell_data="colour")], specimen={"file": str(mesh_path)}))
    with pytest.raises(InputError, match=r"groups\[0\]\.cell_data = 'tag': no such cell-data field in the generated"):
        Simulation(job_with([group]), assembly=two_squares())
    with pytest.raises(InputError, match=r"groups\[0\]\.value = 2: value goes with cell_data"):
        job_with([A(fixed=True, value=2)])
