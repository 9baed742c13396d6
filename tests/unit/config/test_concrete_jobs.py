"""The calibrated concrete is one parameter set: every jobs/concrete-*.toml is what
scripts/calibrate.py writes from the committed parameters, and each is a valid job."""

import importlib.util
import os

import pytest

from pdem import api

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))


def _calibrate():
    spec = importlib.util.spec_from_file_location("calibrate", os.path.join(ROOT, "scripts", "calibrate.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


CAL = _calibrate()
NAMES = list(CAL.JOB_SPECS) + ["concrete-three-point-bending"]


def test_every_concrete_job_is_in_jobs():
    have = sorted(f[:-5] for f in os.listdir(os.path.join(ROOT, "jobs")) if f.startswith("concrete-"))
    assert have == sorted(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_concrete_job_is_the_calibrated_set(name):
    params = CAL.committed_params()
    with open(os.path.join(ROOT, "jobs", f"{name}.toml")) as fh:
        assert fh.read() == CAL.job_text(name, params)
    job = api.load_job(os.path.join(ROOT, "jobs", f"{name}.toml"))
    assert job.material.interface_law == "softening"
    assert job.material.shear_fracture_energy == pytest.approx(CAL.SHEAR_RATIO * job.material.fracture_energy)
    assert job.contact.friction_model == "spring" and job.solver.damping == "local"


def test_update_scales_each_parameter_by_its_target():
    params = {"young_modulus": 5e9, "tensile_strength": 3e6, "cohesion": 5e6, "fracture_energy": 30.0}
    meas = {"E": 25e9, "ft": 2e6, "fc": 40e6, "G_F": 50.0}
    new = CAL.update(params, meas)
    assert new["young_modulus"] == pytest.approx(5e9 * 30 / 25)
    assert new["tensile_strength"] == pytest.approx(3e6 * 1.5)
    assert new["cohesion"] == pytest.approx(5e6 * 33 / 40)
    assert new["fracture_energy"] == pytest.approx(60.0)
    assert not CAL.converged(meas) and CAL.converged(dict(CAL.TARGETS))
