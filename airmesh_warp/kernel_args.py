"""The structs that kernels take (kernels/constraints.py, integrate.py, block.py), filled on the host."""

from __future__ import annotations

import warp as wp

from .kernels import constraints as ck
from .kernels import friction as fk
from .kernels import integrate as ik
from .kernels.particle_state import Particles, Rows


def fill(struct, **fields):
    """``struct`` with ``fields`` set."""
    for name, value in fields.items():
        setattr(struct, name, value)
    return struct


def xpbd_of(rest, compliance, lambdas, inv_dt_sq: float) -> ck.Xpbd:
    """XPBD parameters as kernels read them (see ck.Xpbd)."""
    return fill(ck.Xpbd(), rest=rest, compliance=compliance, lambdas=lambdas, inv_dt_sq=inv_dt_sq)


def xpbd_params(cs, inv_dt_sq: float) -> ck.Xpbd:
    """An XPBD constraint set's parameters as its kernels read them."""
    return xpbd_of(cs.rest, cs.compliance, cs.lambdas, inv_dt_sq)


def rows_of(incidence) -> Rows:
    """An Incidence's rows (incidence.py) as kernels read them."""
    return rows_at(incidence.start, incidence.codes)


def rows_at(start, codes) -> Rows:
    """Incidence rows from their two arrays (for StructMemo, which keys on arrays)."""
    return fill(Rows(), start=start, codes=codes)


def launch_of(order, ranges, first: int, stop: int, accumulate: int) -> ck.Launch:
    """One launch of a constraint kernel over ``order`` (see ck.Launch)."""
    return fill(ck.Launch(), layout=fill(ck.Layout(), order=order, ranges=ranges), first=first, stop=stop, accumulate=accumulate)


def kinematics_of(kinematics, xforms) -> ik.Kinematics:
    """A model's scripted particles (model.kinematics) with the per-substep body transforms ``xforms``."""
    return fill(ik.Kinematics(), particle=kinematics.particle, local=kinematics.local, body=kinematics.body, xforms=xforms)


def drivers_of(drivers) -> ik.Drivers:
    """A model's spin drivers (model.drivers) as kernels read them."""
    return fill(ik.Drivers(), start=drivers.start, count=drivers.count, omega=drivers.omega, strength=drivers.strength)


def particles_of(solver, state) -> Particles:
    """``state``'s particles with ``solver``'s per-particle buffers (solver.py), the air's pushes recorded where
    Coulomb friction (collider_friction, object_friction) reads them."""
    return fill(Particles(), x=state.x, v=state.v, x_prev=state.x_prev, inv_mass=solver.model.inv_mass, push=solver._air_push(),
                net_push=solver._net_push if solver.settings.object_friction > 0.0 else solver._no_net_push,
                delta=solver._delta, count=solver._count, dv_coulomb=solver._dv_coulomb, count_coulomb=solver._count_coulomb)


def particles_with(p: Particles, **changes) -> Particles:
    """A copy of ``p`` with ``changes`` (e.g. other Jacobi buffers)."""
    return fill(Particles(), **{**{name: getattr(p, name) for name in Particles.vars}, **changes})


def unilateral_of(c_min, mass_ratio: float, push) -> ck.Unilateral:
    """The air's constraint (or the object triangles' minimum) as its kernels read it; ``push`` empty: no
    pushes recorded."""
    return fill(ck.Unilateral(), c_min=c_min, mass_ratio=mass_ratio, push=push)


def friction_of(solver, contact_factor: float, dt: float) -> fk.Friction:
    """``solver``'s contact friction settings and buffers for a substep of length dt."""
    s = solver.settings
    return fill(fk.Friction(), on=int(s.air_friction > 0.0 or solver.coulomb), owner=solver._owner,
                rows=rows_of(solver.air_incidence), target=solver._contact_target, contact=solver._contact, factor=contact_factor,
                strength=s.air_friction, mu_inv_dt=s.collider_friction / dt, mu_objects_inv_dt=s.object_friction / dt)


class StructMemo:
    """Structs built once per distinct fields: ``memo(make, *fields)`` is ``make(*fields)``, the same instance
    while the fields are (arrays by identity: the memo keeps them alive, so no id is reused while cached).
    A launch then costs no struct filling on the host. The cached structs are read, never changed."""

    def __init__(self, limit: int = 512):
        self._cache: dict = {}
        self.limit = limit

    def __call__(self, make, *fields):
        key = (make, *(id(f) if isinstance(f, wp.array) else f for f in fields))
        hit = self._cache.get(key)
        if hit is None:
            if len(self._cache) >= self.limit:
                self._cache.clear()  # topologies come and go (remeshing): start afresh rather than grow
            hit = self._cache[key] = (fields, make(*fields))
        return hit[1]
