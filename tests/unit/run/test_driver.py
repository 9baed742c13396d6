"""The driver's seams: a model built beforehand is used as given, and the layers below the
driver (state, kernels, parallel, io) never import it."""

import ast
import os

import pdem
from pdem.config import default_job
from pdem.state.model import build_model
from pdem.run.simulation import Simulation

SMALL = ["specimen.n_blocks=120", "specimen.width=0.06", "specimen.height=0.12", "solver.max_steps=50"]


def test_a_given_model_is_used_and_steps_as_a_built_one():
    job = default_job(SMALL)
    model = build_model(job)
    given = Simulation(job, model=model)
    assert given.model is model
    built = Simulation(job)
    for sim in (given, built):
        for _ in range(50):
            sim.step(tally=False)
    assert given.state_sha256() == built.state_sha256()


def test_lower_layers_do_not_import_the_driver():
    root = os.path.dirname(pdem.__file__)
    lower = [os.path.join(root, d, f) for d in ("state", "kernels", "parallel", "io")
             for f in sorted(os.listdir(os.path.join(root, d))) if f.endswith(".py")]
    for path in lower:
        tree = ast.parse(open(path).read())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                name = "." * node.level + (node.module or "")
                assert not any(part in ("simulation", "run", "api", "cli", "study", "plot") for part in name.split(".")), (path, name)
