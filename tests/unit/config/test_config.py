"""Job files: schema validation, error reporting, overrides and the effective-config round trip."""

import dataclasses
import os
import subprocess
import sys
import tomllib

import pytest

from pdem.config import SCHEMA, build_job, default_job, dump_toml, load_job, parse_override, schema_markdown
from pdem.errors import InputError

SRC = "jobs/beam.toml"


def _errors(data, overrides=()):
    with pytest.raises(InputError) as err:
        build_job(data, source=SRC, overrides=overrides)
    return err.value.messages


def _one(data, *words):
    msgs = _errors(data)
    assert len(msgs) == 1, msgs
    for w in (SRC,) + words:
        assert w in msgs[0], (w, msgs[0])
    assert "\n" not in msgs[0]
    return msgs[0]


def test_defaults_are_the_schema_defaults():
    job = default_job()
    for section, keys in SCHEMA.items():
        sec = getattr(job, section)
        for k in keys:
            want = tuple(k.default) if isinstance(k.default, list) else k.default
            if (section, k.name) == ("specimen", "generator"):
                want = "whole"  # "auto" made concrete: 626 blocks
            assert getattr(sec, k.name) == want, (section, k.name)
    assert job.material.young_modulus == 20.7e9 and job.material.springs_per_interface == 4
    assert job.specimen.aggregate_fraction == 0.75 and job.contact.unloading_factor == 2.5


def test_job_is_frozen():
    job = default_job()
    with pytest.raises(dataclasses.FrozenInstanceError):
        job.material.young_modulus = 1.0


def test_unknown_key():
    msg = _one({"material": {"youngs_modulus": 3e10}}, "[material]", "youngs_modulus", "unknown key")
    assert "young_modulus" in msg  # the known keys are listed


def test_unknown_section():
    _one({"materials": {"young_modulus": 3e10}}, "[materials]", "unknown section")


@pytest.mark.parametrize("section,key,value,expect", [
    ("specimen", "n_blocks", "many", "integer"),
    ("specimen", "n_blocks", 10.5, "integer"),
    ("specimen", "width", "wide", "number"),
    ("specimen", "width", True, "number"),
    ("output", "frames", 1, "true or false"),
    ("specimen", "tessellation", "hexagons", "one of"),
    ("solver", "gravity", [0.0], "two numbers"),
    ("solver", "damping", "fast", "'auto'"),
    ("specimen", "file", 3, "string"),
])
def test_wrong_type(section, key, value, expect):
    _one({section: {key: value}}, f"[{section}]", key, expect)


@pytest.mark.parametrize("section,key,value,expect", [
    ("specimen", "width", 0.0, "> 0"),
    ("specimen", "width", -0.1, "> 0"),
    ("material", "poisson_ratio", 0.5, "< 0.5"),
    ("specimen", "aggregate_fraction", 1.0, "< 1"),
    ("material", "springs_per_interface", 17, "<= 16"),
    ("contact", "unloading_factor", 0.5, ">= 1"),
    ("specimen", "n_blocks", 1, ">= 2"),
])
def test_out_of_range(section, key, value, expect):
    _one({section: {key: value}}, f"[{section}]", key, expect)


def test_values_are_coerced():
    job = build_job({"specimen": {"n_blocks": 100.0, "width": 1}, "solver": {"gravity": [0, -9], "damping": 5}})
    assert job.specimen.n_blocks == 100 and isinstance(job.specimen.n_blocks, int)
    assert job.specimen.width == 1.0 and isinstance(job.specimen.width, float)
    assert job.solver.gravity == (0.0, -9.0)
    assert job.solver.damping == 5.0


@pytest.mark.parametrize("platens", ["lubricated", "frictional"])
def test_tension_needs_bonded_platens(platens):
    _one({"loading": {"test": "tension", "platens": platens}}, "[loading]", "platens", "tension")
    for ok in ("glued", "fixed"):
        assert build_job({"loading": {"test": "tension", "platens": ok}}).loading.platens == ok


def test_shear_limit_cross_check():
    _one({"material": {"friction": 2.0, "tensile_strength": 7e6, "cohesion": 13.8e6}}, "[material]", "friction")


def test_every_problem_is_reported_at_once():
    data = {
        "specimen": {"n_blocks": "many", "colour": "grey"},
        "material": {"poisson_ratio": 0.7},
        "loading": {"test": "tension"},
        "extras": {},
    }
    msgs = _errors(data)
    assert len(msgs) == 5, msgs
    assert all(m.startswith(SRC + ":") for m in msgs)
    joined = "\n".join(msgs)
    for words in ("[specimen] n_blocks", "[specimen] colour", "[material] poisson_ratio", "[loading] platens",
                  "[extras]"):
        assert sum(words in m for m in msgs) == 1, (words, joined)
    # the exception's text is the messages, one per line
    with pytest.raises(InputError) as err:
        build_job(data, source=SRC)
    assert str(err.value).splitlines() == msgs


def test_job_file_errors_name_the_file(tmp_path):
    path = tmp_path / "job.toml"
    path.write_text('[specimen]\nn_blocks = "x"\n\n[material]\ncohesion = -1.0\n')
    with pytest.raises(InputError) as err:
        load_job(str(path))
    msgs = err.value.messages
    assert len(msgs) == 2
    assert all(str(path) in m for m in msgs)
    assert any("[specimen] n_blocks" in m for m in msgs) and any("[material] cohesion" in m for m in msgs)


def test_unreadable_job_files(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[specimen\nwidth = 1\n")
    with pytest.raises(InputError) as err:
        load_job(str(bad))
    assert str(bad) in str(err.value) and "TOML" in str(err.value)
    with pytest.raises(InputError) as err:
        load_job(str(tmp_path / "missing.toml"))
    assert "missing.toml" in str(err.value)


# ----------------------------------------------------------------------------- overrides

@pytest.mark.parametrize("text,expect", [
    ("solver.damping=0", ("solver", "damping", 0)),
    ("material.young_modulus=3e10", ("material", "young_modulus", 3e10)),
    ("output.frames=false", ("output", "frames", False)),
    ("solver.gravity=[0, -9.81]", ("solver", "gravity", [0, -9.81])),
    ('specimen.tessellation="delaunay-dual"', ("specimen", "tessellation", "delaunay-dual")),
    ("specimen.tessellation=delaunay-dual", ("specimen", "tessellation", "delaunay-dual")),
    (" loading.test = none ", ("loading", "test", "none")),
    ("specimen.n_blocks=1_000", ("specimen", "n_blocks", 1000)),
])
def test_override_values_are_toml(text, expect):
    got = parse_override(text)
    assert got == expect
    assert type(got[2]) is type(expect[2])


@pytest.mark.parametrize("text", ["solver", "damping=0", "=3"])
def test_malformed_override(text):
    with pytest.raises(InputError) as err:
        parse_override(text)
    assert "section.key=value" in str(err.value)


def test_overrides_apply_over_the_file(tmp_path):
    path = tmp_path / "job.toml"
    path.write_text("[specimen]\nn_blocks = 300\nwidth = 0.2\n\n[solver]\ndamping = 10.0\n")
    job = load_job(str(path), overrides=["specimen.n_blocks=50", "solver.gravity=[0.0, -9.81]",
                                         "loading.test=none"])
    assert job.specimen.n_blocks == 50 and job.specimen.width == 0.2
    assert job.solver.gravity == (0.0, -9.81) and job.solver.damping == 10.0
    assert job.loading.test == "none"
    with pytest.raises(InputError) as err:
        load_job(str(path), overrides=["solver.dampnig=1", "specimen.n_blocks=-4"])
    assert len(err.value.messages) == 2
    assert any("dampnig" in m for m in err.value.messages)


# ----------------------------------------------------------------------------- round trip

def test_dump_toml_round_trips_the_effective_config():
    job = default_job(overrides=[
        "specimen.width=0.1", "specimen.n_blocks=1234", "solver.gravity=[0.5, -9.81]", "solver.damping=12.5",
        "loading.ramp_time=1e-05", "material.young_modulus=3.1e10", 'specimen.file="dir/a \\"b\\" \\\\c.vtu"',
        "output.frames=false", "contact.a2=1.5e-300",
    ])
    assert job.specimen.file == 'dir/a "b" \\c.vtu'
    text = job.to_toml()
    data = tomllib.loads(text)
    again = build_job(data, source="effective.toml")
    assert again.as_dict() == job.as_dict()
    assert again.to_toml() == text
    # every key is written, and only schema keys
    assert set(data) == set(SCHEMA)
    for section, keys in SCHEMA.items():
        assert set(data[section]) == {k.name for k in keys}
    # floats survive bit for bit
    assert again.loading.ramp_time == 1e-05 and again.contact.a2 == 1.5e-300


def test_dump_toml_of_defaults_parses_to_defaults():
    job = default_job()
    assert build_job(tomllib.loads(dump_toml(job.as_dict()))).as_dict() == job.as_dict()


# ----------------------------------------------------------------------------- docs/jobs.md

def test_jobs_md_reference_is_what_the_schema_generates():
    """docs/jobs.md ends with the output of `python -m pdem.config --markdown` (after its marker)."""
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
    marker = "<!-- everything below is the output of `python -m pdem.config --markdown` (tests/unit/config/test_config.py) -->\n"
    with open(os.path.join(root, "docs", "jobs.md")) as fh:
        text = fh.read()
    assert text.count(marker) == 1
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")])))
    out = subprocess.run([sys.executable, "-m", "pdem.config", "--markdown"], cwd=root, env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout == schema_markdown() + "\n"
    assert text.split(marker, 1)[1] == out.stdout, (
        "docs/jobs.md is out of date: replace what follows its marker with `python -m pdem.config --markdown`")


@pytest.mark.parametrize("specimen, output, expected", [
    ({}, {}, "whole"),  # the paper's 626 blocks
    ({"n_blocks": 1_000_000}, {}, "whole"),  # up to the threshold
    ({"n_blocks": 1_000_001}, {}, "tiled"),
    ({"width": 1.0, "height": 1.0, "mean_block_size": 0.0005}, {}, "tiled"),  # 4 x 10^6 blocks by size
    ({"n_blocks": 2_000_000, "tessellation": "delaunay-dual"}, {}, "whole"),  # not what tiles build
    ({"n_blocks": 2_000_000, "outline": "disc", "diameter": 1.0}, {}, "whole"),
    ({"n_blocks": 2_000_000}, {"cmod_points": [[0.01, 0.0], [0.02, 0.0]]}, "whole"),
    ({"n_blocks": 2_000_000, "generator": "whole"}, {}, "whole"),  # a choice is kept
    ({"generator": "tiled"}, {}, "tiled"),
])
def test_auto_generator_tiles_large_rectangles_only(specimen, output, expected):
    job = build_job({"specimen": specimen, "output": output}, source=SRC)
    assert job.specimen.generator == expected
    again = build_job(tomllib.loads(dump_toml(job.as_dict())), source=SRC)  # the effective job keeps the choice
    assert again.specimen.generator == expected
