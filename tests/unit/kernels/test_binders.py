"""Each kernel's binder (`bind_*`, next to the kernel) gives the arguments a step does not pass
itself, in the order and under the names of the kernel's signature, and binds the state's own
arrays (not copies), so the kernel writes into the state."""

import inspect

import numpy as np
import pytest

from pdem.config import default_job
from pdem.kernels.contacts import compute_contact_forces, compute_crack_contacts
from pdem.kernels.motion import advance_blocks
from pdem.kernels.springs import compute_interface_forces
from pdem.run.simulation import Simulation

# kernel, the bound tuple's key in Simulation.bound, the arguments a step passes before it
KERNELS = [
    (compute_interface_forces, "interfaces", ("k0", "k1", "platen_vmid", "out_energy")),
    (compute_contact_forces, "contacts", ("c0", "c1")),
    (compute_crack_contacts, "cracks", ("cracked",)),
    (advance_blocks, "motion", ("platen_vel", "platen_vmid", "pscale", "first_step", "tally_force", "tally_torque",
                                "tally_platen")),
]


@pytest.fixture(scope="module")
def sim():
    return Simulation(default_job(["specimen.n_blocks=120", "specimen.width=0.06", "specimen.height=0.12"]))


def parameters(kernel) -> list:
    return list(inspect.signature(getattr(kernel, "py_func", kernel)).parameters)


@pytest.mark.parametrize("kernel, key, per_call", KERNELS, ids=[k[1] for k in KERNELS])
def test_binder_matches_the_kernel_signature(sim, kernel, key, per_call):
    bound = sim.bound[key]
    names = parameters(kernel)
    assert len(per_call) + len(bound) == len(names)
    assert list(per_call) + list(bound.names) == names


def test_bound_arrays_are_the_state_arrays(sim):
    b, f, c = sim.model.blocks, sim.model.ifaces, sim.contacts
    spring = dict(zip(sim.bound["interfaces"].names, sim.bound["interfaces"]))
    assert spring["position"] is b.position and spring["failed"] is f.failed and spring["out_force"] is sim.local.pair_force
    assert spring["platen_level"] is sim.model.platens.level
    contact = dict(zip(sim.bound["contacts"].names, sim.bound["contacts"]))
    assert contact["ca"] is c.ia and contact["amax"] is c.amax and contact["hints"] is c.hint
    motion = dict(zip(sim.bound["motion"].names, sim.bound["motion"]))
    assert motion["c_force"] is c.force and motion["ref_position"] is sim.ref_position
    assert motion["moved"] is sim.local.moved and motion["n_owned"] == b.n_owned


def test_a_rebuild_rebinds(sim):
    old = sim.bound["contacts"]
    sim.rebuild_candidates()
    new = dict(zip(sim.bound["contacts"].names, sim.bound["contacts"]))
    assert sim.bound["contacts"] is not old and new["ca"] is sim.contacts.ia
    assert isinstance(new["gap"], np.ndarray) and len(new["gap"]) == sim.contacts.n
