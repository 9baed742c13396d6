"""Job validation before any rank starts work: one line per problem, naming the file, the
key, the value and what was expected (config.load_job, config.rules.cross_key_errors,
validate.check_model, and the pre-run check of api.run)."""

from types import SimpleNamespace

import pytest

from pdem import api
from pdem.config import build_job, load_job
from pdem.errors import InputError
from pdem.run.simulation import Simulation
from pdem.specimen.generate import make_assembly
from pdem.run.validate import check_model

SMALL = ["specimen.n_blocks=150", "specimen.width=0.075", "specimen.height=0.15"]


def _messages(path, overrides=()):
    with pytest.raises(InputError) as err:
        load_job(str(path), overrides=overrides)
    msgs = err.value.messages
    assert str(err.value).splitlines() == msgs  # one line per problem
    return msgs


def _write(tmp_path, text, name="job.toml"):
    path = tmp_path / name
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    return path


# (job file text, what the single error line must say, besides the file name)
BAD_JOBS = [
    # TOML syntax, with its line and column
    ("[specimen\nwidth = 1\n", ["line 1, column", "not valid TOML", "Expected ']'"]),
    ("[material]\ndensity = 1.0\ndensity = 2.0\n", ["line 3, column", "not valid TOML"]),
    ("[solver]\ndamping =\n", ["line 2, column", "not valid TOML", "Invalid value"]),
    # unknown names, with a suggestion
    ("[materials]\ndensity = 1.0\n", ["[materials]: unknown section; did you mean [material]?", "expected one of"]),
    ("[nonsense]\nx = 1\n", ["[nonsense]: unknown section (expected one of specimen"]),
    ("[material]\nyoungs_modulus = 3e10\n", ["[material] youngs_modulus: unknown key; did you mean 'young_modulus'?",
                                            "known keys:"]),
    ("[specimen]\ndensity = 2400.0\n", ["[specimen] density: unknown key; did you mean [material] density?"]),
    ("width = 0.2\n", ["width = 0.2: a key outside any section; did you mean [specimen] width?"]),
    ("specimen = 3\n", ["specimen = 3: expected a [specimen] table"]),
    # wrong types
    ("[specimen]\nwidth = 'wide'\n", ["[specimen] width = 'wide': expected a number"]),
    ("[specimen]\nn_blocks = 10.5\n", ["[specimen] n_blocks = 10.5: expected an integer"]),
    ("[output]\nframes = 1\n", ["[output] frames = 1: expected true or false"]),
    ("[solver]\ngravity = [0.0]\n", ["[solver] gravity = [0.0]: expected a list of two numbers"]),
    ("[loading]\ntest = 'shear'\n", ["[loading] test = 'shear': expected one of 'compression', 'tension', 'none'"]),
    ("[solver]\ntime_step = 'fast'\n", ["[solver] time_step = 'fast': expected a number or 'auto'"]),
    ("[material]\ndensity = nan\n", ["[material] density = nan: expected a finite number"]),
    # ranges
    ("[solver]\ntime_step = 0.0\n", ["[solver] time_step = 0.0: must be > 0"]),
    ("[solver]\ndamping = -1.0\n", ["[solver] damping = -1.0: must be >= 0"]),
    ("[specimen]\naggregate_fraction = 1.0\n", ["[specimen] aggregate_fraction = 1.0: must be < 1"]),
    ("[specimen]\naggregate_fraction = 0.0\n", ["[specimen] aggregate_fraction = 0.0: must be > 0"]),
    ("[material]\nfriction = -0.1\n", ["[material] friction = -0.1: must be >= 0"]),
    ("[contact]\nfriction = -0.3\n", ["[contact] friction = -0.3: must be >= 0"]),
    ("[loading]\nplaten_friction = -1\n", ["[loading] platen_friction = -1: must be >= 0"]),
    ("[material]\npoisson_ratio = 0.5\n", ["[material] poisson_ratio = 0.5: must be < 0.5"]),
    ("[solver]\nsafety_factor = 1.5\n", ["[solver] safety_factor = 1.5: must be <= 1"]),
    # loading and platens
    ("[loading]\ntest = 'tension'\n", ["[loading] platens = 'lubricated' (the default): a tension test needs "
                                       "bonded platens; expected 'glued' or 'fixed'"]),
    ("[loading]\ntest = 'tension'\nplatens = 'frictional'\n", ["[loading] platens = 'frictional': a tension test"]),
    ("[contact]\na1 = 0.0\na2 = 0.0\n", ["[contact] a1 = 0: with a2 = 0 too the contact law carries no force",
                                         "lubricated platens", "expected a1 > 0 or a2 > 0"]),
    # Mohr-Coulomb line against the tension cut-off
    ("[material]\nfriction = 2.0\n", ["[material] tensile_strength = 6.9e+06: expected below cohesion / friction "
                                      "= 6.9e+06 Pa", "friction = 2"]),
    ("[material]\ntensile_strength = 5e7\n", ["[material] tensile_strength = 5e+07: expected below cohesion / "
                                              "friction = 4.6e+07 Pa"]),
    # specimen
    ("[specimen]\nmean_block_size = 1.0\n", ["[specimen] mean_block_size = 1: gives round(width * height / "
                                             "mean_block_size^2) = 0 blocks; expected at most 0.1732 m"]),
    ("[specimen]\nfile = 'wall.msh'\n", ["[specimen] file = 'wall.msh': no such mesh file (", "wall.msh)"]),
    ("[specimen]\nfile = '.'\n", ["[specimen] file = '.': is a directory, expected a mesh file"]),
    # output events that could never happen
    ("[output]\nframe_every = 75\n", ["[output] frame_every = 75: frames are decided at history samples; "
                                      "expected a multiple of output.history_every = 50 (or 0)"]),
    ("[output]\nframe_every = 10\n", ["[output] frame_every = 10:", "multiple of output.history_every = 50"]),
    ("[output]\ncheckpoint_every = 120\n", ["[output] checkpoint_every = 120: checkpoints are decided at history "
                                            "samples"]),
    ("[solver]\nmax_steps = 1000\n[output]\nframe_every = 1000\n",
     ["[output] frame_every = 1000: the run stops at solver.max_steps = 1000; expected below it (or 0)"]),
    ("[solver]\nmax_steps = 500\n[output]\ncheckpoint_every = 5000\n",
     ["[output] checkpoint_every = 5000: the run stops at solver.max_steps = 500; expected below it"]),
    ("[loading]\nmax_strain = 0.001\n[output]\nframe_strain = 0.002\n",
     ["[output] frame_strain = 0.002: the run stops at loading.max_strain = 0.001; expected below it (or 0)"]),
    ("[output]\ncheckpoint_minutes = -5.0\n", ["[output] checkpoint_minutes = -5.0: must be >= 0"]),
]


@pytest.mark.parametrize("text, expect", BAD_JOBS, ids=[f"bad{i:02d}" for i in range(len(BAD_JOBS))])
def test_bad_job_gives_one_line(tmp_path, text, expect):
    path = _write(tmp_path, text)
    msgs = _messages(path)
    assert len(msgs) == 1, msgs
    assert msgs[0].startswith(f"{path}: "), msgs[0]
    for words in expect:
        assert words in msgs[0], (words, msgs[0])


@pytest.mark.parametrize("text", [
    "[loading]\ntest = 'tension'\nplatens = 'glued'\n",
    "[loading]\ntest = 'tension'\nplatens = 'fixed'\n",
    "[loading]\ntest = 'none'\n[contact]\na1 = 0.0\na2 = 0.0\n",  # a free assembly needs no contact law
    "[loading]\nplatens = 'glued'\n[contact]\na1 = 0.0\na2 = 0.0\n",  # nor one held by bonded platens
    "[material]\nfriction = 0.0\ntensile_strength = 1e9\n",  # no friction: the shear line never reaches zero
    "[output]\nframe_every = 100\ncheckpoint_every = 5000\n",
    "[loading]\nmax_strain = 0.001\n[output]\nframe_strain = 0.002\nframes = false\n",
    "[loading]\ntest = 'none'\nmax_strain = 0.001\n[output]\nframe_strain = 0.002\n",
    "[loading]\nmax_strain = 0.0001\n",  # the default frame_strain is not the user's doing
    "[specimen]\nmean_block_size = 0.01\n",
])
def test_consistent_jobs_pass(tmp_path, text):
    load_job(str(_write(tmp_path, text)))


def test_shipped_jobs_pass():
    import glob
    import os
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
    jobs = sorted(glob.glob(os.path.join(root, "jobs", "*.toml")))
    assert jobs
    for path in jobs:
        load_job(path)


def test_missing_and_unreadable_files(tmp_path):
    (msg,) = _messages(tmp_path / "nope.toml")
    assert msg == f"{tmp_path / 'nope.toml'}: no such job file"
    (msg,) = _messages(tmp_path)
    assert "is a directory, expected a TOML job file" in msg
    (msg,) = _messages(_write(tmp_path, b"\xff\xfe[specimen]\n", "latin.toml"))
    assert msg.startswith(str(tmp_path / "latin.toml")) and "not valid TOML: not UTF-8 text (byte 0)" in msg


def test_every_problem_at_once(tmp_path):
    path = _write(tmp_path, "[specimen]\nn_blok = 10\naggregate_fraction = 1.5\n[material]\nfriction = -1.0\n"
                            "[loading]\ntest = 'tension'\n[output]\nframe_every = 75\n")
    msgs = _messages(path)
    assert len(msgs) == 5, msgs
    assert all(m.startswith(f"{path}: ") for m in msgs)
    for words in ("[specimen] n_blok: unknown key; did you mean 'n_blocks'?", "[specimen] aggregate_fraction = 1.5",
                  "[material] friction = -1.0: must be >= 0", "a tension test needs bonded platens",
                  "[output] frame_every = 75"):
        assert sum(words in m for m in msgs) == 1, (words, msgs)


def test_a_wrong_key_does_not_set_off_rules_that_read_it(tmp_path):
    # history_every = 0 is wrong by itself; the frame_every rule, which reads it, stays quiet
    (msg,) = _messages(_write(tmp_path, "[output]\nhistory_every = 0\nframe_every = 75\n"))
    assert "[output] history_every = 0: must be >= 1" in msg
    # a wrong platen choice: no tension rule about it
    (msg,) = _messages(_write(tmp_path, "[loading]\ntest = 'tension'\nplatens = 'sticky'\n"))
    assert "[loading] platens = 'sticky': expected one of" in msg


def test_overrides_are_named_as_such(tmp_path):
    path = _write(tmp_path, "[solver]\ndamping = 10.0\n")
    msgs = _messages(path, overrides=["solver.dampnig=1", "solver", "loading.test='tension'"])
    assert len(msgs) == 3, msgs
    assert f"{path} (--set): [solver] dampnig: unknown key; did you mean 'damping'?" in msgs[1]
    assert msgs[0] == "--set solver: expected section.key=value"
    # the platens come from the file's defaults, the test from --set: the rule names the key it blames
    assert msgs[2].startswith(f"{path}: [loading] platens = 'lubricated'")
    (msg,) = _messages(path, overrides=["solver.time_step=-1e-9"])
    assert msg.startswith(f"{path} (--set): [solver] time_step = -1e-09: must be > 0")


def test_dictionaries_do_not_look_for_mesh_files():
    """A job built from a dictionary (a checkpoint's config, the API) may be run elsewhere."""
    job = build_job({"specimen": {"file": "elsewhere/wall.msh"}}, source="saved.toml")
    with pytest.raises(InputError) as err:
        check_model(job)
    assert err.value.messages == [f"saved.toml: [specimen] file = 'elsewhere/wall.msh': no such mesh file "
                                  f"({job.specimen_file})"]


def test_message_lines_never_break():
    err = InputError(["a.toml: cannot read the mesh: first line\n  second line", "b"])
    assert err.messages == ["a.toml: cannot read the mesh: first line second line", "b"]
    assert str(err).splitlines() == err.messages


# ----------------------------------------------------------------- checks on the built model

@pytest.fixture(scope="module")
def small():
    """A 150-block job and its assembly (built once)."""
    job = build_job({}, source="small.toml", overrides=SMALL)
    return job, make_assembly(job)


def _model_errors(job, asm, ranks=1):
    with pytest.raises(InputError) as err:
        check_model(job, ranks=ranks, assembly=asm)
    return err.value.messages


def _with(job, *overrides):
    return build_job({}, source=job.source, overrides=SMALL + list(overrides))


def test_explicit_time_step_above_the_stable_limit(small):
    job, asm = small
    ok = check_model(job, assembly=asm)
    crit = ok.model.dt_critical
    assert ok.dt == pytest.approx(job.solver.safety_factor * crit)
    (msg,) = _model_errors(_with(job, f"solver.time_step={1.5 * crit!r}"), asm)
    assert msg.startswith(f"small.toml: [solver] time_step = {1.5 * crit:g}: above the stable limit {crit:.3g} s")
    assert f"expected <= {crit:.3g} s" in msg and f"'auto' gives {0.3 * crit:.3g} s" in msg
    # a step just below the limit passes, and is the step used
    below = check_model(_with(job, f"solver.time_step={0.99 * crit!r}"), assembly=asm)
    assert below.dt == 0.99 * crit and below.model.dt_critical == crit


def test_too_many_ranks_names_the_usable_count(small):
    job, asm = small
    usable = check_model(job, assembly=asm).usable_ranks
    assert usable >= 2
    check_model(job, ranks=usable, assembly=asm)
    (msg,) = _model_errors(job, asm, ranks=usable + 1)
    assert msg.startswith(f"small.toml: ranks = {usable + 1}: the strips along y would be narrower than the halo "
                          "width")
    assert msg.endswith(f"use at most {usable} ranks for this specimen")
    (msg,) = _model_errors(job, asm, ranks=10 * usable)
    assert f"ranks = {10 * usable}:" in msg and f"use at most {usable} ranks" in msg


def test_usable_count_agrees_with_the_decomposition(small):
    """The count run/validate.py reports is the one Simulation.decompose accepts (its own check,
    run with a stand-in communicator that only has a size)."""
    job, asm = small
    usable = check_model(job, assembly=asm).usable_ranks
    with pytest.raises(InputError, match="too narrow"):
        Simulation(job, comm=SimpleNamespace(size=usable + 1, rank=0), assembly=asm)
    try:
        Simulation(job, comm=SimpleNamespace(size=usable, rank=0), assembly=asm)
    except InputError as exc:  # pragma: no cover - the failure this test is for
        pytest.fail(f"{usable} ranks refused by the decomposition: {exc}")
    except AttributeError:
        pass  # past the strip check, into collectives the stand-in does not have


def test_time_step_and_ranks_reported_together(small):
    job, asm = small
    crit = check_model(job, assembly=asm).model.dt_critical
    msgs = _model_errors(_with(job, f"solver.time_step={2 * crit!r}"), asm, ranks=1000)
    assert len(msgs) == 2
    assert "[solver] time_step" in msgs[0] and "ranks = 1000" in msgs[1]


def test_run_checks_before_any_output(small, tmp_path):
    job, _ = small
    out = tmp_path / "out"
    with pytest.raises(InputError) as err:
        api.run(_with(job, "solver.time_step=1e-3"), out_dir=str(out))
    assert "[solver] time_step = 0.001: above the stable limit" in str(err.value)
    with pytest.raises(InputError) as err:
        api.run(job, comm=SimpleNamespace(size=1000, rank=0), out_dir=str(out))
    assert "ranks = 1000:" in str(err.value) and "use at most" in str(err.value)
    assert not out.exists()
