"""Group actions on homogeneous spaces (layer 2 of docs/design.md).

An action says how a group element moves a point of the manifold, which ODE form it
integrates, and therefore which trivialisation of ``dexpinv`` an RKMK method needs
(ERRATA 6): for ``y = exp(u) y0`` with ``y' = xi y`` the algebra ODE is
``u' = dexpinv_{u,right}(xi)``; for ``y = y0 exp(u)`` with ``y' = y xi`` it is
``u' = dexpinv_{u,left}(xi)``. The user picks the action and never the side.

Points are the state ``y`` of the ODE: a group element ``(n, n)`` or, for left
actions, a vector ``(n,)`` moved by the group's matrices (SO(3) on unit vectors of
S^2 or on R^3, SO(2) on S^1, SE(3) on homogeneous points ``(x, y, z, 1)``).
"""

from __future__ import annotations

import numpy as np

from .groups.base import LieGroup


class Action:
    """Base class: a group ``G`` acting on points, with the ODE form it integrates.

    Attributes
    ----------
    group : LieGroup
    dexpinv_side : {"left", "right"}
        Trivialisation of ``dexpinv`` that the exponential coordinates of this action need.
    """

    dexpinv_side = "right"
    #: which side a step's group increment ``g`` multiplies: "left" (``g y``, or
    #: ``g y g^-1``) or "right" (``y g``); methods that build ``g`` as a product use it
    multiplies = "left"
    #: point kinds this action accepts: "element" (n, n) and/or "vector" (n,)
    kinds = ("element",)

    def __init__(self, group: LieGroup):
        if not isinstance(group, LieGroup):
            raise TypeError(f"{type(self).__name__} needs a LieGroup such as lf.SO3; got {group!r}")
        self.group = group

    @property
    def bracket_sign(self) -> float:
        """Sign of the commutator terms of commutator-based methods (ERRATA 5).

        ``-1`` when ``dexpinv = v - [u, v]/2 + ...`` (side right), ``+1`` otherwise.
        """
        return -1.0 if self.dexpinv_side == "right" else 1.0

    def point_kind(self, y) -> str:
        """Classify a point by shape; raise ``ValueError`` if the action cannot move it."""
        G = self.group
        shape = np.shape(y)
        if shape == G.point_shape and "element" in self.kinds:
            return "element"
        if shape == G.vector_shape and "vector" in self.kinds:
            return "vector"
        shapes = {"element": G.point_shape, "vector": G.vector_shape}
        expected = " or ".join(str(shapes[k]) for k in self.kinds)
        raise ValueError(
            f"{type(self).__name__}({self.group.name}) moves points of shape {expected}; "
            f"got y0 with shape {shape}"
        )

    def check_point(self, y, tol: float | None = None):
        """Validate ``y`` (shape, finiteness, group membership for elements)."""
        kind = self.point_kind(y)
        if not np.all(np.isfinite(y)):
            raise ValueError("y0 contains NaN or inf")
        if kind == "element":
            self.group.check(y, tol)
        return kind

    def defects(self, y) -> dict:
        """Named distances of state(s) ``(..., n, n)`` from the manifold (drift of extrinsic methods)."""
        k = len(self.group.point_shape)
        if np.shape(y)[np.ndim(y) - k:] == self.group.point_shape:
            return self.group.defects(y)
        return {}

    def act(self, g, y, kind=None):
        """Move point(s) ``y`` by group element(s) ``g``.

        ``kind`` ("element" or "vector", see :meth:`point_kind`) tells batched vectors
        from matrices; left out, a 1-d ``y`` is a vector.
        """
        raise NotImplementedError

    def mover(self, element_of, kind):
        """The function ``(u, y) -> act(element_of(u), y)`` for points of ``kind``, resolved
        once per solve (:class:`~lieflow.methods.System`), so that a stage makes no
        dispatch (``element_of``: a coordinate map, ``G.exp`` or ``G.cayley``)."""
        return lambda u, y: self.act(element_of(u), y, kind)

    def exp_mover(self, kind):
        """:meth:`mover` of ``exp``; actions that multiply return the group's fused kernels."""
        return self.mover(self.group.exp, kind)

    def velocity(self, xi, y, kind=None):
        """The vector field ``y'`` in the embedding for algebra vector ``xi``."""
        return self.velocity_function(kind)(xi, y)

    def velocity_function(self, kind):
        """The function ``(xi, y) -> velocity(xi, y, kind)``, resolved once per solve."""
        raise NotImplementedError

    def __repr__(self):
        return f"{type(self).__name__}({self.group.name})"


class LeftAction(Action):
    """``y' = hat(xi(t, y)) y``, advanced by ``y <- exp(u) y``.

    ``y`` is a group element ``(n, n)`` or a vector ``(n,)`` (point of a homogeneous
    space of G: S^2 under SO(3), S^1 under SO(2), homogeneous R^3 under SE(3)).
    Exponential coordinates use ``dexpinv_{u,right}`` (ERRATA 6).
    """

    dexpinv_side = "right"
    kinds = ("element", "vector")

    def act(self, g, y, kind=None):
        if self._is_vector(y, kind):
            return self.group.act_on_vector(g, y)
        return self.group.compose(g, y)

    def mover(self, element_of, kind):
        G = self.group
        if kind == "vector":
            return lambda u, y: G.act_on_vector(element_of(u), y)
        return lambda u, y: G.compose(element_of(u), y)

    def exp_mover(self, kind):
        return self.mover(self.group.exp, kind) if kind == "vector" else self.group.left_exp

    def velocity(self, xi, y, kind=None):
        if self._is_vector(y, kind):
            return self.group.vector_velocity(xi, y)
        return self.group.left_velocity(xi, y)

    def velocity_function(self, kind):
        return self.group.vector_velocity if kind == "vector" else self.group.left_velocity

    def _is_vector(self, y, kind):
        """Vectors from elements: by ``kind``, or, left out, by the number of axes."""
        if kind is not None:
            return kind == "vector"
        return np.ndim(y) == len(self.group.vector_shape) != len(self.group.point_shape)


class RightAction(Action):
    """``y' = y hat(xi(t, y))``, advanced by ``y <- y exp(u)``; ``y`` is a group element.

    This is the body-frame form (e.g. attitude ``R' = R hat(omega)``). Exponential
    coordinates use ``dexpinv_{u,left}`` (ERRATA 6).
    """

    dexpinv_side = "left"
    multiplies = "right"

    def act(self, g, y, kind=None):
        return self.group.compose(y, g)

    def mover(self, element_of, kind):
        compose = self.group.compose
        return lambda u, y: compose(y, element_of(u))

    def exp_mover(self, kind):
        right_exp = self.group.right_exp
        return lambda u, y: right_exp(y, u)

    def velocity_function(self, kind):
        right_velocity = self.group.right_velocity
        return lambda xi, y: right_velocity(y, xi)


class ConjugationAction(Action):
    """Isospectral flows ``L' = [hat(xi(t, L)), L]``, advanced by ``L <- g L g^{-1}``.

    ``L`` is any ``(n, n)`` matrix (e.g. symmetric, for Toda-type flows); its
    eigenvalues are preserved to round-off. Since ``L(t) = g(t) L0 g(t)^{-1}`` with
    ``g' = xi g``, exponential coordinates use ``dexpinv_{u,right}``.
    """

    dexpinv_side = "right"

    def check_point(self, y, tol: float | None = None):
        kind = self.point_kind(y)
        if not np.all(np.isfinite(y)):
            raise ValueError("y0 contains NaN or inf")
        return kind

    def defects(self, y) -> dict:
        return {}

    def act(self, g, y, kind=None):
        return g @ y @ self.group.inverse(g)

    def velocity_function(self, kind):
        hat = self.group.hat

        def velocity(xi, y):
            X = hat(xi)
            return X @ y - y @ X

        return velocity


def as_action(action) -> Action:
    """``action`` if it is an :class:`Action`; a group or anything else is a ``TypeError``
    that names the actions to choose from (the choice fixes the kinematics, so lieflow
    does not guess it)."""
    if isinstance(action, Action):
        return action
    if isinstance(action, LieGroup):
        G = f"lf.{action.symbol}" if action.symbol else "G"
        raise TypeError(
            f"action must be an action, not the group {action.name}: choose "
            f"action=lf.RightAction({G}) for rates in the body frame (y' = y hat(xi), e.g. a "
            f"gyroscope's angular velocity) or action=lf.LeftAction({G}) for rates in the "
            f"spatial (world) frame (y' = hat(xi) y; it also moves vectors)")
    raise TypeError(
        "action must be an Action such as lf.LeftAction(lf.SO3) or lf.RightAction(lf.SE3); "
        f"got {action!r}"
    )
