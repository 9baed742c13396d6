"""Sweep files (pdem/study/sweep.py) without running anything: the product, zipped keys, names, named points."""

import os

import pytest

from pdem.errors import InputError
from pdem.study.sweep import load_sweep, named_points, point_names, point_state

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
TENSION = os.path.join(ROOT, "jobs", "paper-tension.toml")


def write(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return str(p)


def test_product_with_a_zip_axis_in_file_order(tmp_path):
    s = load_sweep(write(tmp_path, f"""job = "{TENSION}"
[sweep]
"material.cohesion" = [10e6, 20e6]
"specimen.seed" = [1, 2, 3]
[sweep.zip]
"loading.strain_rate" = [0.1, 0.2]
"solver.max_steps" = [4000, 2000]
"""))
    assert len(s.points) == 2 * 3 * 2
    assert s.keys == ["material.cohesion", "specimen.seed", "loading.strain_rate", "solver.max_steps"]
    assert s.points[0].values == {"material.cohesion": 10e6, "specimen.seed": 1, "loading.strain_rate": 0.1,
                                  "solver.max_steps": 4000}
    assert s.points[1].values["loading.strain_rate"] == 0.2 and s.points[1].values["solver.max_steps"] == 2000
    assert s.points[-1].name == "cohesion=2e7_seed=3_strain_rate=0.2_max_steps=2000"
    assert len({p.effective for p in s.points}) == 12


def test_inline_job_sections(tmp_path):
    s = load_sweep(write(tmp_path, """[specimen]
n_blocks = 60
[loading]
test = "tension"
platens = "glued"
[sweep]
"specimen.seed" = [1, 2]
"""))
    assert [p.name for p in s.points] == ["seed=1", "seed=2"]
    assert s.points[0].data["specimen"] == {"n_blocks": 60, "seed": 1}


def test_names():
    # two varied keys of one name keep their sections; constants are left out
    assert point_names(["a.x", "b.x", "c.y"], [(1, 2, 3), (2, 3, 3)]) == ["a-x=1_b-x=2", "a-x=2_b-x=3"]
    assert point_names(["a.x", "b.x"], [(1, 2), (1, 3)]) == ["x=2", "x=3"]
    assert point_names(["a.x"], [(1,)]) == ["base"]
    assert point_names(["a.s"], [("a/b",), ("a b",)]) == ["p000-s=a-b", "p001-s=a-b"]  # clash: numbered


def test_named_points_and_their_state(tmp_path):
    s = named_points({"one": (TENSION, {}), "two": (TENSION, {"specimen.seed": 2})})
    assert [p.name for p in s.points] == ["one", "two"] and s.keys == ["specimen.seed"]
    assert point_state(str(tmp_path), s.points[0]) == "run"
    with pytest.raises(InputError) as e:
        named_points({"bad": (TENSION, {"specimen.n_blocks": 1})}, "paper")
    assert e.value.messages[0].startswith("paper [point bad]: [specimen] n_blocks = 1")


def test_a_stopped_point_resumes_only_from_a_checkpoint_this_pdem_can_read(tmp_path):
    """A point stopped with a checkpoint resumes; one whose checkpoint is of another format (an
    earlier pdem's) starts afresh instead of failing on the resume."""
    import json

    import h5py

    from pdem import __version__
    from pdem.io.checkpoint import FORMAT
    from pdem.study.sweep import STAMP
    s = named_points({"one": (TENSION, {})})
    p = s.points[0]
    folder = tmp_path / "one"
    folder.mkdir()
    (folder / STAMP).write_text(json.dumps({"effective": p.effective, "status": "stopped"}))
    assert point_state(str(tmp_path), p) == "run"  # no checkpoint
    for fmt, version, state in ((FORMAT, __version__, "resume"), (FORMAT - 1, __version__, "run"),
                                (FORMAT, "0.0.1", "run")):
        with h5py.File(folder / "checkpoint.h5", "w") as h5:
            h5.attrs["format"], h5.attrs["pdem_version"] = fmt, version
        assert point_state(str(tmp_path), p) == state
    (folder / "checkpoint.h5").write_bytes(b"not HDF5")
    assert point_state(str(tmp_path), p) == "run"
