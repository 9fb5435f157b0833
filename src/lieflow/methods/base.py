"""What every integrator shares: the bound ODE system and the method contract.

A method is data plus one small engine. Its ``step(system, t, y, h)`` is stateless
and returns ``(y_new, error_estimate_or_None, stats)``; the driver owns the loop.

Contract for whoever adds a method:

1. subclass :class:`Method`, set ``name``, ``order``, ``stages`` and the per-step
   counts ``fevals``, ``exponentials``, ``commutators``;
2. evaluate the generator only through ``system.f`` (it counts and validates), move
   points only through ``system.move`` (action + coordinates) and use
   ``system.dinv``/``system.bracket`` for algebra operations, so the method works for
   every group, action and coordinate map it accepts;
3. list the actions it accepts in ``actions`` and whether it needs exponential
   coordinates (``exp_only``);
4. register it in :mod:`lieflow.methods` and add it to the method list of the
   convergence-order test.
"""

from __future__ import annotations

import numpy as np

from ..actions import Action
from ..coordinates import ExpCoordinates


class GeneratorError(RuntimeError):
    """The user's generator raised, or returned a non-finite or mis-shaped value."""


class System:
    """A generator bound to an action and a coordinate map, as the methods see it.

    Parameters
    ----------
    generator : callable
        ``generator(t, y) -> (dim,)`` algebra vector ``xi`` (``(..., dim)`` for a
        batch of points ``(..., *point_shape)``).
    action : Action
    coordinates : ExpCoordinates or CayleyCoordinates
    batch_shape : tuple
        Leading axes of the state (empty for a single trajectory).
    kind : {"element", "vector"}
        What the points are (:meth:`Action.point_kind` of one unbatched point).
    """

    def __init__(self, generator, action: Action, coordinates=None, batch_shape=(), kind="element"):
        self.generator = generator
        self.action = action
        self.group = action.group
        self.coordinates = ExpCoordinates() if coordinates is None else coordinates
        self.side = action.dexpinv_side
        self.bracket_sign = action.bracket_sign
        self.xi_shape = tuple(batch_shape) + (self.group.dim,)
        self.kind = kind
        self.nfev = 0

    def f(self, t, y):
        """Evaluate the generator, counting the call and checking the shape."""
        self.nfev += 1
        try:
            xi = np.asarray(self.generator(t, y), dtype=float)
        except GeneratorError:  # already names the time and the cause (e.g. a wrapped accel)
            raise
        except Exception as err:  # the user's code failed: the driver stops cleanly
            raise GeneratorError(f"generator raised {type(err).__name__}: {err} "
                                 f"at t = {float(t)!r}") from err
        if xi.shape != self.xi_shape:
            if xi.size == np.prod(self.xi_shape, dtype=int) and xi.ndim <= 1:
                return xi.reshape(self.xi_shape)
            raise GeneratorError(
                f"generator returned shape {xi.shape} at t = {float(t)!r}; {self.group.name} "
                f"needs algebra vectors of shape {self.xi_shape}"
            )
        return xi

    def move(self, u, y):
        """The point moved by the coordinate map of ``u``: ``exp(u) y``, ``y exp(u)``, ..."""
        return self.action.act(self.coordinates.map(self.group, u), y, self.kind)

    def velocity(self, xi, y):
        """``y'`` in the embedding for algebra vector(s) ``xi`` (extrinsic methods, error norms)."""
        return self.action.velocity(xi, y, self.kind)

    def dinv(self, u, v, order=None):
        """Inverse derivative of the coordinate map, trivialised to suit the action."""
        return self.coordinates.dinv(self.group, u, v, self.side, order)

    def bracket(self, a, b):
        """``[a, b]`` in the algebra."""
        return self.group.bracket(a, b)


class Method:
    """Base of every integrator; see the module docstring for the contract."""

    name: str = "method"
    order: int
    stages: int
    fevals: int
    exponentials: int
    commutators: int
    #: action classes accepted, by name
    actions: tuple = ("LeftAction", "RightAction", "ConjugationAction")
    #: True when the method is built for the exponential map only
    exp_only: bool = True
    #: True for methods that stay on the manifold (False: extrinsic baseline)
    intrinsic: bool = True

    def step(self, system: System, t: float, y, h: float):
        raise NotImplementedError

    def validate(self, system: System):
        """Raise ``ValueError`` if this method cannot run ``system``."""
        kind = type(system.action).__name__
        if kind not in self.actions:
            raise ValueError(f"method {self.name!r} does not accept {kind}; it accepts {self.actions}")
        if self.exp_only and not isinstance(system.coordinates, ExpCoordinates):
            raise ValueError(
                f"method {self.name!r} is built on the exponential map; use coordinates='exp' "
                "(RKMK methods from a tableau accept coordinates='cayley')"
            )

    def describe(self) -> dict:
        """One row of :func:`lieflow.methods`."""
        return dict(name=self.name, order=self.order, stages=self.stages, fevals=self.fevals,
                    exponentials=self.exponentials, commutators=self.commutators,
                    intrinsic=self.intrinsic, actions=self.actions)

    def __repr__(self):
        return f"<{type(self).__name__} {self.name!r}, order {self.order}>"


def linear_combination(coefficients, vectors, indices):
    """``sum_j coefficients[j] vectors[j]`` over ``indices``, the non-zero entries.

    ``coefficients`` is a NumPy row; ``vectors`` NumPy or JAX arrays of one shape.
    """
    n = indices[-1] + 1
    if len(indices) > 3 and all(type(v) is np.ndarray for v in vectors[:n]):
        # NumPy: one matrix product (zeros included) instead of 2 m small array
        # operations; a high-order tableau's late stages combine ten or more vectors
        stacked = np.array(vectors[:n])
        if stacked.ndim == 2:
            return coefficients[:n] @ stacked
        return (coefficients[:n] @ stacked.reshape(n, -1)).reshape(stacked.shape[1:])
    total = coefficients[indices[0]] * vectors[indices[0]]
    for j in indices[1:]:
        total = total + coefficients[j] * vectors[j]
    return total


def nonzero(row) -> tuple:
    """Indices of the non-zero entries of a coefficient row."""
    return tuple(int(j) for j in np.flatnonzero(row))
