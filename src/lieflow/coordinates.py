"""Coordinate maps from the algebra to the group, with their d-inverses (layer 3).

RKMK methods solve an ODE for ``u`` in the algebra and map it to the group with a
coordinate map ``phi``; the algebra ODE is ``u' = dphiinv_u(xi)``. The exponential is
the default; the Cayley map ``cay(U) = (I - U/2)^{-1} (I + U/2)`` is Engo's cheaper
choice for quadratic groups (SO(n), SE(n)), needing at most one linear solve and no
trigonometry (a closed form on SO(3)), with the exact inverse derivative

* ``dcayinv_{U,right}(V) = (I - U/2) V (I + U/2)`` (for ``y = cay(u) y0``),
* ``dcayinv_{U,left}(V)  = (I + U/2) V (I - U/2)`` (for ``y = y0 cay(u)``),

from differentiating ``cay``: ``d cay = (I - U/2)^{-1} dU (I - U/2)^{-1}``.
"""

from __future__ import annotations

from .groups.base import LieGroup


class ExpCoordinates:
    """The exponential map and ``dexpinv`` of the group."""

    name = "exp"

    def map(self, group: LieGroup, u):
        return group.exp(u)

    def mover(self, action, kind):
        """The function ``(u, y) ->`` ``y`` moved by ``exp(u)`` under ``action`` (points of
        ``kind``), the group's fused kernels (:meth:`~lieflow.actions.Action.exp_mover`)."""
        return action.exp_mover(kind)

    def dinv(self, group: LieGroup, u, v, side: str, order: int | None = None):
        return group.dexpinv(u, v, side, order)

    def exact_dinv(self, group: LieGroup, side: str):
        """The function ``(u, v) -> dinv(group, u, v, side)`` (untruncated), resolved once."""
        return group.dexpinv_function(side)


class CayleyCoordinates:
    """The Cayley map ``(I - U/2)^{-1} (I + U/2)``; only for quadratic groups. The map and
    its inverse derivative are the group's (:meth:`~lieflow.groups.base.LieGroup.cayley`,
    :meth:`~lieflow.groups.base.LieGroup.dcayinv`): a linear solve in general, closed
    forms on SO(3)."""

    name = "cayley"

    def mover(self, action, kind):
        """The function ``(u, y) ->`` ``y`` moved by ``cay(u)`` under ``action``."""
        return action.mover(action.group.cayley, kind)

    def exact_dinv(self, group: LieGroup, side: str):
        """The function ``(u, v) -> dinv(group, u, v, side)``, resolved once."""
        return group.dcayinv_function(side)

    def map(self, group: LieGroup, u):
        return group.cayley(u)

    def dinv(self, group: LieGroup, u, v, side: str, order: int | None = None):
        return group.dcayinv(u, v, side)


COORDINATES = {"exp": ExpCoordinates(), "cayley": CayleyCoordinates()}


def get_coordinates(name, group: LieGroup):
    """Look up coordinates by name and check that they suit ``group``."""
    if name not in COORDINATES:
        raise ValueError(f"unknown coordinates {name!r}; choose one of {sorted(COORDINATES)}")
    if name == "cayley":
        group.check_cayley()
    return COORDINATES[name]
