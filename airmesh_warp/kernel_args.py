"""The structs that kernels take (kernels/constraints.py, kernels/block.py), filled on the host."""

from __future__ import annotations

from .kernels import constraints as ck


def fill(struct, **fields):
    """``struct`` with ``fields`` set."""
    for name, value in fields.items():
        setattr(struct, name, value)
    return struct


def xpbd_params(cs, inv_dt_sq: float) -> ck.Xpbd:
    """An XPBD constraint set's parameters as its kernels read them."""
    return fill(ck.Xpbd(), rest=cs.rest, compliance=cs.compliance, lambdas=cs.lambdas, inv_dt_sq=inv_dt_sq)


def rows_of(incidence) -> ck.Rows:
    """An Incidence's rows (incidence.py) as kernels read them."""
    return fill(ck.Rows(), start=incidence.start, codes=incidence.codes)


def launch_of(order, ranges, first: int, stop: int, accumulate: int) -> ck.Launch:
    """One launch of a constraint kernel over ``order`` (see ck.Launch)."""
    return fill(ck.Launch(), layout=fill(ck.Layout(), order=order, ranges=ranges), first=first, stop=stop, accumulate=accumulate)
