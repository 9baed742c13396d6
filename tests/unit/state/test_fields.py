"""The table of fields (pdem/fields.py) is the one list of names: of the state's
dataclasses, of the writer's datasets and of docs/output.md's tables."""

import dataclasses
import os
import re

import h5py
import numpy as np
import pytest

from pdem import fields
from pdem.api import run
from pdem.config import default_job
from pdem.state.arrays import Blocks, Interfaces

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
# state arrays that are not fields: the CSR shapes and the local indices, rebuilt locally
NOT_FIELDS = {Blocks: ("shape_ptr", "shape_xy", "n_owned", "n_ghost"), Interfaces: ("ia", "ib")}


@pytest.mark.parametrize("cls, table", [(Blocks, fields.BLOCK_FIELDS), (Interfaces, fields.INTERFACE_FIELDS)],
                         ids=["blocks", "interfaces"])
def test_the_dataclasses_hold_the_fields_of_the_table(cls, table):
    names = [f.name for f in dataclasses.fields(cls) if f.name not in NOT_FIELDS[cls]]
    assert names == [f.name for f in table]


def test_the_state_has_the_table_dtypes_and_shapes():
    from pdem.run.simulation import Simulation
    for extra in ([], ["material.interface_law='softening'", "material.fracture_energy=100",
                       "material.shear_fracture_energy=1000", "material.strength_spread=0.2",
                       "contact.friction_model='spring'"]):
        job = default_job(["specimen.n_blocks=60", "specimen.width=0.05", "specimen.height=0.1", *extra])
        sim = Simulation(job)
        feats = fields.features_of(job)
        for obj, table in ((sim.model.blocks, fields.BLOCK_FIELDS), (sim.model.ifaces, fields.INTERFACE_FIELDS)):
            for f in table:
                a = getattr(obj, f.name)
                assert a.dtype == np.dtype(f.dtype) and a.shape[1:] == fields.trailing(f, feats), f.name
                # a field of a feature the job does not use takes no memory
                optional = any(isinstance(d, fields.FeatureDim) for d in f.shape)
                assert (a.nbytes > 0 or not len(a)) if extra else (a.nbytes == 0 or not optional), f.name
        assert sim.contacts.ut.shape == (sim.contacts.n, 1 if extra else 0)


def test_a_job_has_the_optional_fields_of_the_features_it_uses():
    feats = fields.job_features("softening", 0.0, "velocity", 4)
    shape = {f.name: fields.trailing(f, feats) for f in fields.INTERFACE_FIELDS + fields.BLOCK_FIELDS}
    assert shape["plastic_normal"] == (4,) and shape["yielded"] == (1,)
    assert shape["strength_factor"] == (0,) and shape["contact_ut"] == (0,) and shape["platen_ut"] == (0,)
    feats = fields.job_features("brittle", 0.1, "spring", 4)
    shape = {f.name: fields.trailing(f, feats) for f in fields.INTERFACE_FIELDS + fields.BLOCK_FIELDS}
    assert shape["plastic_normal"] == (0,) and shape["yielded"] == (0,)
    assert shape["strength_factor"] == (1,) and shape["contact_ut"] == (1,) and shape["platen_ut"] == (2,)
    assert fields.trailing(fields.FIELDS["position"]) == (2,)


def test_docs_tables_are_those_of_the_table():
    with open(os.path.join(ROOT, "docs", "output.md")) as fh:
        text = fh.read()
    found = dict(re.findall(r"<!-- fields:(\w+) -->\n(.*?)\n<!-- /fields -->", text, re.S))
    assert set(found) == set(fields.DOC_SECTIONS)
    for section, rows in found.items():
        assert rows == fields.markdown_table(section), f"docs/output.md, section {section}: regenerate it"


def test_the_writer_writes_the_fields_of_the_table(tmp_path):
    job = default_job(["specimen.n_blocks=60", "specimen.width=0.05", "specimen.height=0.1", "solver.max_steps=20"])
    run(job, out_dir=str(tmp_path))
    with h5py.File(tmp_path / "results.h5", "r") as h5:
        groups = {"blocks": (fields.BLOCK_STATIC, {"shape_ptr", "shape_xy"}),
                  "interfaces": (fields.IFACE_STATIC, set())}
        frame = h5["frames"][sorted(h5["frames"])[0]]
        for name, (table, extra) in groups.items():
            assert set(h5[name]) == {f.h5_name for f in table} | extra, name
            for f in table:
                assert h5[name][f.h5_name].dtype == np.dtype(f.dtype) and h5[name][f.h5_name].shape[1:] == f.shape
        table = fields.BLOCK_FRAME + fields.IFACE_FRAME
        assert {k for k in frame if k != "xdmf"} == {f.h5_name for f in table}
        for f in table:
            assert frame[f.h5_name].dtype == np.dtype(f.dtype) and frame[f.h5_name].shape[1:] == f.shape
        assert list(h5["events"]) == sorted(fields.EVENT_KEYS)
        assert all(h5["events"][k].dtype == np.dtype(fields.EVENT_TYPES[k]) for k in fields.EVENT_KEYS)


def test_each_field_has_one_name():
    names = [f.name for f in fields.BLOCK_FIELDS + fields.INTERFACE_FIELDS]
    assert len(names) == len(set(names))
    for written in (fields.BLOCK_STATIC + fields.IFACE_STATIC, fields.BLOCK_FRAME + fields.IFACE_FRAME):
        assert len({f.h5_name for f in written}) == len(written)


@pytest.mark.parametrize("generator", ["whole", "tiled"])
def test_the_fields_that_start_at_zero_are_zero_in_a_fresh_specimen(generator, monkeypatch):
    """`fields.STARTS_ZERO`: a set-up moves no rows of them, and makes them as zeros where the
    rows land; every other field holds something the set-up computed. With every feature on,
    so that no field is zero-width, and zeros as mappings of their own from one byte up."""
    from pdem import memory
    from pdem.run import setup as tiled
    from pdem.run.simulation import Simulation
    assert fields.STARTS_ZERO <= set(fields.FIELDS)
    monkeypatch.setattr(memory, "ZERO_PAGES_BYTES", 1)
    job = default_job([f"specimen.generator='{generator}'", "specimen.n_blocks=400", "specimen.width=0.1",
                       "specimen.height=0.2", "material.interface_law='softening'", "material.fracture_energy=100",
                       "material.shear_fracture_energy=1000", "material.strength_spread=0.2",
                       "contact.friction_model='spring'"])
    left_out = {}
    own_rows = tiled.own_rows

    def spy(*args, **kwargs):
        out = own_rows(*args, **kwargs)
        rows = out[0]
        left_out.update(blocks=set(rows["blocks"]), ifaces=set(rows["ifaces"]))
        return out

    monkeypatch.setattr(tiled, "own_rows", spy)
    m = Simulation(job).model
    for obj, table in ((m.blocks, fields.BLOCK_FIELDS), (m.ifaces, fields.INTERFACE_FIELDS)):
        for f in table:
            a = getattr(obj, f.name)
            if f.name in fields.STARTS_ZERO:
                assert a.size and not a.any(), f.name
    if generator == "tiled":  # the rows moved hold none of them
        assert left_out["blocks"] & fields.STARTS_ZERO == set()
        assert left_out["ifaces"] & fields.STARTS_ZERO == set()
        assert set(fields.BLOCK_ARRAYS) - fields.STARTS_ZERO <= left_out["blocks"]
        assert set(fields.IFACE_ARRAYS) - fields.STARTS_ZERO <= left_out["ifaces"]
