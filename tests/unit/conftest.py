"""Shared fixtures of the serial unit tests: small hand-made assemblies and kernel drivers.

The workhorse is a pair of unit squares, A = [0, 1] x [0, 1] and B = [1, 2] x [0, 1], that
share the edge P = (1, 0), Q = (1, 1). Everything about it (cores, paste area, spring
stiffness, masses, modes) can be worked out by hand.
"""

from __future__ import annotations

import inspect
from types import SimpleNamespace

import numpy as np
import pytest

from pdem.config import default_job
from pdem.kernels.springs import LAWS, compute_interface_forces
from pdem.run.simulation import Simulation
from pdem.specimen.assembly import Assembly

# a free assembly: no platens, no damping
FREE = ('loading.test="none"', "solver.damping=0")


def square(x0, y0, side=1.0):
    """CCW square with lower-left corner (x0, y0)."""
    return np.array([[x0, y0], [x0 + side, y0], [x0 + side, y0 + side], [x0, y0 + side]], dtype=float)


def rotate(points, angle, about=(0.0, 0.0)):
    """Rotate points (..., 2) by ``angle`` [rad] about ``about``."""
    c, s = np.cos(angle), np.sin(angle)
    p = np.asarray(points, dtype=float) - about
    return np.stack([c * p[..., 0] - s * p[..., 1], s * p[..., 0] + c * p[..., 1]], axis=-1) + about


def two_squares(bonded=True, fixed=None, polys=None):
    """The two-square assembly; ``bonded=False`` gives no interface (contact only)."""
    polys = [square(0.0, 0.0), square(1.0, 0.0)] if polys is None else polys
    if bonded:
        pairs = np.array([[0, 1]], dtype=np.int64)
        edges = np.array([[[1.0, 0.0], [1.0, 1.0]]])
    else:
        pairs = np.zeros((0, 2), dtype=np.int64)
        edges = np.zeros((0, 2, 2))
    fx = None if fixed is None else np.asarray(fixed, dtype=np.int8)
    allv = np.vstack(polys)
    bounds = (*allv.min(axis=0), *allv.max(axis=0))
    return Assembly.from_polygons(polys, pairs, edges, bounds=bounds, fixed=fx)


@pytest.fixture
def pair_sim():
    """Factory: a Simulation of the two-square assembly with extra ``section.key=value`` overrides."""

    def make(*overrides, bonded=True, fixed=None, polys=None):
        job = default_job(overrides=FREE + tuple(overrides))
        return Simulation(job, assembly=two_squares(bonded=bonded, fixed=fixed, polys=polys))

    return make


def call_kernel(fn, values):
    """Call a numba kernel with its arguments picked by name from ``values``."""
    py = getattr(fn, "py_func", fn)  # the plain function when NUMBA_DISABLE_JIT=1
    names = list(inspect.signature(py).parameters)
    for lo, hi, arr in (("k0", "k1", "ia"), ("c0", "c1", "ca")):  # the pairs to compute: all of them
        if lo in names and lo not in values:
            values = dict(values, **{lo: 0, hi: len(values[arr])})
    if "first_step" in names and "first_step" not in values:
        values = dict(values, first_step=False)
    missing = [n for n in names if n not in values]
    if missing:
        raise KeyError(f"{py.__name__}: no test value for argument(s) {missing}")
    return fn(**{n: values[n] for n in names})


def set_state(sim, position=None, angle=None, velocity=None, angular_velocity=None):
    """Put the blocks of ``sim`` in a given state (keeps derived caches consistent)."""
    b = sim.model.blocks
    if position is not None:
        b.position[:] = position
    if angle is not None:
        b.angle[:] = angle
    if velocity is not None:
        b.velocity[:] = velocity
    if angular_velocity is not None:
        b.angular_velocity[:] = angular_velocity
    # the driver caches (cos, sin) of the angles, on the blocks or on itself
    for holder in (b, sim):
        rot = getattr(holder, "rot", None)
        if isinstance(rot, np.ndarray) and rot.shape == (b.n, 2):
            rot[:, 0] = np.cos(b.angle)
            rot[:, 1] = np.sin(b.angle)
    sim.rebuild_candidates()


def interface_forces(sim, position=None, angle=None, failed=None):
    """Evaluate the interface kernel of ``sim`` at a given block state, without touching sim.

    Returns dict(force (k,2) on B, torque_a, torque_b, energy, failed, mode, fres, n_new).
    """
    m, job = sim.model, sim.job
    b, f = m.blocks, m.ifaces
    k = f.n
    position = b.position.copy() if position is None else np.ascontiguousarray(position, dtype=float)
    angle = b.angle.copy() if angle is None else np.ascontiguousarray(angle, dtype=float)
    failed = f.failed.copy() if failed is None else np.asarray(failed, dtype=np.int32).copy()
    mat = job.material
    v = dict(ia=f.ia, ib=f.ib, rho_a=f.rho_a, rho_b=f.rho_b, tangent=f.tangent, width=f.width, kn=f.kn,
             ks=f.ks, breakable=f.breakable, failed=failed, interface_mode=f.interface_mode.copy(), fres=f.fres.copy(),
             fres_pending=f.fres_pending.copy(), position=position, angle=angle,
             rot=np.column_stack([np.cos(angle), np.sin(angle)]), platen_level=m.platens.level.copy(),
             platen_vmid=np.zeros(2), springs_per_interface=sim.nsp, thickness=job.specimen.thickness,
             tensile_strength=mat.tensile_strength, cohesion=mat.cohesion, strength_factor=f.strength_factor.copy(),
             friction=mat.friction, dt=m.dt,
             out_force=np.zeros((k, 2)), out_torque_a=np.zeros(k), out_torque_b=np.zeros(k),
             out_energy=np.zeros(k), platen_work=np.zeros(len(position)), fracture_energy=np.zeros(k),
             new_failed=np.zeros(k, dtype=np.uint16), new_shear=np.zeros(k, dtype=np.uint16),
             law=LAWS[mat.interface_law], yielded=f.yielded.copy(), inelastic=f.inelastic.copy(),
             plastic_normal=f.plastic_normal.copy(), plastic_shear=f.plastic_shear.copy(),
             plastic_slip=f.plastic_slip.copy(),
             g_tension=mat.fracture_energy, g_shear=mat.shear_fracture_energy)
    n_new = call_kernel(compute_interface_forces, v)
    return dict(force=v["out_force"], torque_a=v["out_torque_a"], torque_b=v["out_torque_b"],
                energy=v["out_energy"], failed=v["failed"], mode=v["interface_mode"], fres=v["fres"],
                fres_pending=v["fres_pending"], fracture_energy=v["fracture_energy"], n_new=n_new)


@pytest.fixture
def iface_eval():
    return interface_forces


@pytest.fixture
def shapes():
    """Plain helpers: square, rotate, two_squares, call_kernel, set_state."""
    return SimpleNamespace(square=square, rotate=rotate, two_squares=two_squares, call_kernel=call_kernel,
                           set_state=set_state)
