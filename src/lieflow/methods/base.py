"""What every integrator shares: the bound ODE system, the step result and the method contract.

A method is data plus one small engine. Its ``step(system, t, y, h, f0=None)`` is
stateless and returns a :class:`StepResult`; the driver owns the loop.

Contract for whoever adds a method:

1. subclass :class:`Method`, set ``name``, ``order``, ``stages`` and the per-step
   counts ``fevals`` (generator evaluations of one step that is given ``f0``),
   ``exponentials``, ``commutators``;
2. declare its capabilities: ``adaptive`` and ``error_order`` with an ``error_norm``
   (an embedded error estimate), ``fsal`` (the step returns the generator at the new
   point, ``StepResult.f_new``, which the driver passes as the next step's ``f0``),
   ``dense_order`` with an ``interpolant`` (a continuous extension);
3. implement ``step(system, t, y, h, f0=None)``: ``f0``, when given, is the generator
   at ``(t, y)`` and replaces the first stage's evaluation; evaluate the generator only
   through ``system.f`` (it counts and validates), move points only through
   ``system.move`` (action + coordinates) and use ``system.dinv``/``system.bracket``
   for algebra operations, so the method works for every group, action and coordinate
   map it accepts;
4. list the action classes it accepts in ``actions`` (checked with ``isinstance``, so
   subclasses are accepted) and whether it needs exponential coordinates (``exp_only``);
5. register it in :mod:`lieflow.methods`; the registry feeds the convergence-order and
   evaluation-count tests.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from ..actions import Action, ConjugationAction, LeftAction, RightAction
from ..coordinates import ExpCoordinates
from ..outcomes import Outcome


class StepResult(NamedTuple):
    """What one step returns (a pytree under JAX).

    Attributes
    ----------
    y : array
        The new point, shaped like the old one.
    error : array, tuple of arrays, or None
        The embedded error estimate in the algebra (``adaptive`` methods), else None.
    f_new : array or None
        The generator at the new point (``fsal`` methods), else None.
    data : object or None
        What the method's ``interpolant`` needs (methods with ``dense_order``), else None.
    """

    y: Any
    error: Any = None
    f_new: Any = None
    data: Any = None


class GeneratorError(RuntimeError):
    """The user's generator raised, or returned a non-finite or mis-shaped value.

    ``outcome`` (an :class:`~lieflow.outcomes.Outcome`) and ``facts`` (``who``, ``t``,
    ...) make the solve's message; ``str(err)`` is that message without the prefix.
    """

    def __init__(self, outcome: Outcome, **facts):
        self.outcome, self.facts = outcome, facts
        super().__init__(outcome.describe(**facts))

    def as_mistake(self, point_shape, call=None) -> Exception:
        """The exception for this failure at the generator's first call: a ``TypeError``
        (it raised) or ``ValueError`` (wrong shape) that says how lieflow calls it
        (``call``, when the caller knows it better, e.g. with a noise input)."""
        who = self.facts.get("who", "generator")
        if "w_shape" in self.facts:  # a second-order system's accel: its own arguments
            arguments = (f"the configuration g of shape {self.facts['g_shape']} and the "
                         f"velocity w of shape {self.facts['w_shape']}")
        else:
            arguments = f"the point of shape {tuple(point_shape)}"
        call = call or ("accel(t, g, w)" if who == "accel" else "generator(t, y)")
        text = (f"{self} (its first call): lieflow calls {call} with the time first, as "
                f"scipy.integrate.solve_ivp calls fun(t, y), and {arguments}")
        if self.outcome is Outcome.GENERATOR_SHAPE:
            expected = self.facts.get("expected", ())
            if len(expected) > 1:  # a batch: the NumPy ensemble passes all points at once
                text += (f"; on the NumPy backend, solve_ensemble calls it once with the whole "
                         f"batch and needs {expected}: index with ... (y[..., 0, 1]) and stack "
                         "along axis=-1")
            return ValueError(text)
        return TypeError(text)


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
    args : object, optional
        Parameters: when given, the generator is called as ``generator(t, y, args)``.
    """

    def __init__(self, generator, action: Action, coordinates=None, batch_shape=(), kind="element",
                 args=None):
        self.generator = generator
        self.args = args
        self.action = action
        self.group = action.group
        self.coordinates = ExpCoordinates() if coordinates is None else coordinates
        self.side = action.dexpinv_side
        self.bracket_sign = action.bracket_sign
        self.xi_shape = tuple(batch_shape) + (self.group.dim,)
        self.kind = kind
        self.nfev = 0
        #: whether a failure at the generator's first call raises, as a mistake in it (a
        #: signature, a shape); False for the later chunks of an ensemble, whose first call
        #: is not the user's first (there, a failure is that chunk's)
        self.first_call_raises = True
        #: whether one point's arithmetic must be that of its row in a batch, bit for bit
        #: (True: fixed steps, whose single solves equal an ensemble's trajectories); False
        #: lets the stage sums of one point use BLAS dot products (:class:`StageSums`), as
        #: the NumPy driver's adaptive steps do, which have no batched twin
        self.batch_identical = True
        #: how a mistake at the first call says the generator is called (None: the usual)
        self.call = None if args is None else (
            "generator(t, y, args) with args passed on as one object (not unpacked into "
            "separate arguments as SciPy's args are)")
        # the kernels of a stage, resolved here for the action, the coordinate map and the
        # point kind, not at every call (Example 23, rkmk87: three layers of dispatch were
        # 0.4 us of the 5.6 us of a move, 0.7 of the 3.3 us of a dexpinv)
        #: ``move(u, y)``: the point moved by the coordinate map of ``u`` (``exp(u) y``,
        #: ``y exp(u)``, ...; the action's and the group's fused kernels)
        self.move = self.coordinates.mover(action, kind)
        #: ``velocity(xi, y)``: ``y'`` in the embedding for algebra vector(s) ``xi``
        #: (extrinsic methods, error norms)
        self.velocity = action.velocity_function(kind)
        self._exact_dinv = self.coordinates.exact_dinv(self.group, self.side)

    def evaluate(self, t, y):
        """The generator's value at ``(t, y)``, as it returns it (no count, no checks)."""
        return self.generator(t, y) if self.args is None else self.generator(t, y, self.args)

    def f(self, t, y):
        """Evaluate the generator, counting the call and checking the shape.

        A generator that raises or returns the wrong shape on its *first* call has a
        mistake in it (a signature, a shape): that raises, as SciPy's ``solve_ivp`` does.
        Later, the same is a failure of the solve, which ends with ``success=False``.
        """
        self.nfev += 1
        try:
            # evaluate's body, not a call of it: one Python call less per stage
            xi = self.generator(t, y) if self.args is None else self.generator(t, y, self.args)
            if type(xi) is not np.ndarray or xi.dtype.char != "d":  # else as it is (no copy)
                xi = np.asarray(xi, dtype=float)
        except GeneratorError as err:  # already names the time and the cause (a wrapped accel)
            if self._mistake():
                raise err.as_mistake(np.shape(y), self.call) from err
            raise
        except Exception as err:  # the user's code failed
            failure = GeneratorError(Outcome.GENERATOR_RAISED, who="generator", t=float(t),
                                     error=f"{type(err).__name__}: {err}")
            raise (failure.as_mistake(np.shape(y), self.call) if self._mistake() else failure) from err
        if xi.shape != self.xi_shape:
            if xi.size == np.prod(self.xi_shape, dtype=int) and xi.ndim <= 1:
                return xi.reshape(self.xi_shape)
            failure = GeneratorError(Outcome.GENERATOR_SHAPE, who="generator", t=float(t),
                                     shape=xi.shape, group=self.group.name, expected=self.xi_shape)
            if self._mistake():
                raise failure.as_mistake(np.shape(y), self.call)
            raise failure
        return xi

    def _mistake(self) -> bool:
        """Whether a failure of the call just made is a mistake in the generator (its first
        call, where that raises: :attr:`first_call_raises`)."""
        return self.nfev == 1 and self.first_call_raises

    def first(self, t, y, f0=None):
        """The generator at the step's start: ``f0`` when the driver knows it, else ``f(t, y)``."""
        return self.f(t, y) if f0 is None else f0

    def dinv(self, u, v, order=None):
        """Inverse derivative of the coordinate map, trivialised to suit the action."""
        if order is None:
            return self._exact_dinv(u, v)
        return self.coordinates.dinv(self.group, u, v, self.side, order)

    def dinv_function(self, order=None):
        """The function ``(u, v) -> dinv(u, v, order)``, resolved once per step: the exact
        kernel itself when ``order`` is None (a method's stages then make one Python call
        less each)."""
        if order is None:
            return self._exact_dinv
        return lambda u, v: self.dinv(u, v, order)

    def bracket(self, a, b):
        """``[a, b]`` in the algebra."""
        return self.group.bracket(a, b)


class Method:
    """Base of every integrator; see the module docstring for the contract."""

    name: str = "method"
    order: int
    stages: int
    #: generator evaluations per step, given ``f0``
    fevals: int
    exponentials: int
    commutators: int
    #: dexpinv evaluations per step (RKMK methods; None: the method uses none)
    dexpinvs: int | None = None
    #: action classes accepted (``isinstance``: subclasses too)
    actions: tuple = (LeftAction, RightAction, ConjugationAction)
    #: True when the method is built for the exponential map only
    exp_only: bool = True
    #: True for methods that stay on the manifold (False: extrinsic baseline)
    intrinsic: bool = True
    #: an embedded error estimate (``error_norm``) of order ``error_order``: adaptive steps
    adaptive: bool = False
    error_order: int | None = None
    #: first same as last: ``step`` returns ``f_new``, the next step's ``f0``
    fsal: bool = False
    #: order of the continuous extension ``interpolant`` (None: the method has none)
    dense_order: int | None = None

    def step(self, system: System, t, y, h, f0=None) -> StepResult:
        """One step from ``(t, y)`` of size ``h``; ``f0``, if given, is ``xi(t, y)``."""
        raise NotImplementedError

    def error_norm(self, system: System, y, y_new, error, rtol, atol):
        """Scaled norm of a step's ``error`` (``adaptive`` methods): accepted when <= 1."""
        raise NotImplementedError(f"method {self.name!r} has no error estimate")

    def interpolant(self, system: System, t, y, h, data):
        """``theta -> u(theta)`` in the algebra over ``[t, t + h]`` (``dense_order`` set)."""
        raise NotImplementedError(f"method {self.name!r} has no continuous extension")

    def validate(self, system: System):
        """Raise ``ValueError`` if this method cannot run ``system``."""
        if not isinstance(system.action, self.actions):
            names = tuple(a.__name__ for a in self.actions)
            raise ValueError(f"method {self.name!r} does not accept {type(system.action).__name__}; "
                             f"it accepts {names}")
        if self.exp_only and not isinstance(system.coordinates, ExpCoordinates):
            raise ValueError(
                f"method {self.name!r} is built on the exponential map; use coordinates='exp' "
                "(RKMK methods from a tableau accept coordinates='cayley')"
            )

    def describe(self) -> dict:
        """One row of :func:`lieflow.methods`."""
        return dict(name=self.name, order=self.order, stages=self.stages, fevals=self.fevals,
                    exponentials=self.exponentials, commutators=self.commutators,
                    intrinsic=self.intrinsic, adaptive=self.adaptive, fsal=self.fsal,
                    dense_order=self.dense_order, dexpinv=self.dexpinvs,
                    actions=tuple(a.__name__ for a in self.actions))

    def __repr__(self):
        return f"<{type(self).__name__} {self.name!r}, order {self.order}>"


def hermite_interpolant(system, u1, du0, du1):
    """Cubic Hermite ``u(theta)`` with ``u(0) = 0``, ``u(1) = u1`` and end slopes
    ``du0``, ``du1`` (derivatives in theta, i.e. ``h u'``)."""

    def u(theta):
        theta = np.asarray(theta, dtype=float)[..., None]
        h01 = theta**2 * (3 - 2 * theta)
        h10 = theta * (1 - theta) ** 2
        h11 = theta**2 * (theta - 1)
        return h01 * u1 + h10 * du0 + h11 * du1

    return u


def increment(system, factors, F, h):
    """The group element that ``exp(h sum_j factors[0]_j F_j)``, then the next row's, ...
    apply to a point (the first row's factor acts first): ``g`` with ``y1 = g y0`` for a
    left action, ``y0 g`` for a right one."""
    G = system.group
    g = G.identity()
    for row in factors:
        e = system.coordinates.map(G, h * linear_combination(row, F, nonzero(row)))
        g = G.compose(e, g) if system.action.multiplies == "left" else G.compose(g, e)
    return g


class HermiteDense:
    """A continuous extension for a fixed-step method: the cubic Hermite ``u(theta)`` in
    the algebra with ``u(0) = 0``, ``u(1) = u1`` (the step's algebra increment,
    ``move(u1, y0) = y1``) and the end slopes ``h xi(t0, y0)`` and
    ``h dexpinv_{u1}(xi(t1, y1))``, mapped through the action, so every interpolated point
    lies on the manifold. Its order is 3 (the local interpolation error is O(h^4)), or the
    method's own order when that is lower. Building it costs one generator evaluation, at
    the step's end (counted in ``nfev``). A method supplies :meth:`increment_data` from
    its step's ``data``."""

    def dense_order_for(self, order: int) -> int:
        return min(3, order)

    def interpolant(self, system, t, y, h, data):
        u1, f0 = self.increment_data(system, h, data)
        f1 = system.f(t + h, system.move(u1, y))
        return hermite_interpolant(system, u1, h * f0, h * system.dinv(u1, f1))

    def increment_data(self, system, h, data):
        """``(u1, f0)``: the step's algebra increment and the generator at its start."""
        return data["u1"], data["f0"]


def linear_combination(coefficients, vectors, indices):
    """``sum_j coefficients[j] vectors[j]`` over ``indices``, the non-zero entries.

    ``coefficients`` is a NumPy row or a tuple of floats; ``vectors`` a list of NumPy or JAX arrays of one
    shape, or a NumPy array (the vectors along its first axis).
    """
    n = indices[-1] + 1
    if len(indices) > 3 and (type(vectors) is np.ndarray
                             or all(type(v) is np.ndarray for v in vectors[:n])):
        # NumPy: two array operations (zeros included) instead of 2 m small ones; a
        # high-order tableau's late stages combine ten or more vectors. A product and a
        # sum down the first axis, not a BLAS matrix product: those add in an order that
        # depends on an entry's position in the batch, and an ensemble's states must not
        # depend on how its trajectories are split into chunks
        # (the array's reshape and the ufunc's reduce: through np.reshape and .sum the
        # combination of Example 23's twelve stages took 5.5 us instead of 4.0 us)
        stacked = vectors[:n] if type(vectors) is np.ndarray else np.array(vectors[:n])
        column = np.asarray(coefficients[:n]).reshape((n,) + (1,) * (stacked.ndim - 1))
        return np.add.reduce(column * stacked, axis=0)
    total = coefficients[indices[0]] * vectors[indices[0]]
    for j in indices[1:]:
        total = total + coefficients[j] * vectors[j]
    return total


class StageSums:
    """The sums ``h sum_j W_ij K_j`` of a step's stage values ``K_j`` that an explicit
    Runge-Kutta step needs: ``W`` is a tableau's ``a`` (the stage increments ``U_i``, row
    ``i``) followed by the rows the step combines at its end (weights ``b``, error weights).

    :meth:`begin` returns one step's :class:`StepSums`. On NumPy each ``K_j``, once known,
    is added times its column ``h W[:, j]`` into the rows it feeds, in a buffer
    ``(rows, *shape)``: one multiply and one add per stage, where combining up to ``s``
    stored vectors at each stage cost more (timeit, Example 23's rkmk87: 3.6 us a stage,
    the step's buffers included, instead of 6.2 us for ``h * linear_combination``). The
    sums run elementwise in the order of the stages, so a point's sums do not depend on
    its position in a batch nor on how a batch is split into chunks.
    On JAX the ``K_j`` are a list, combined by :func:`linear_combination` (traced values
    are not written in place).

    Where one point need not match a batch bit for bit (``begin(..., batch_identical=False)``:
    the NumPy driver's adaptive steps, which have no batched twin), :class:`DotStepSums`
    forms each sum when asked, as one BLAS dot product of the row with the stored values, as
    SciPy's Runge-Kutta steps do: Example 23's rkmk87 solve at tolerance 1e-8 took 44.3 ms
    against 48.9 ms with the buffer (41.0 against 44.1 ms in Cayley coordinates; best of 12,
    interleaved in one process), its states equal to round-off (3e-14 after 89 steps).

    Parameters
    ----------
    weights : (rows, s) array_like
        Rows ``0 .. s-1`` strictly lower triangular (row ``i`` uses ``K_j``, ``j < i``).
    """

    def __init__(self, weights):
        self.weights = np.array(weights, dtype=float)
        self.stages = self.weights.shape[1]
        self.nonzero = [nonzero(row) for row in self.weights]
        self._columns = {}

    def columns(self, ndim):
        """``W`` transposed, ``(s, rows, 1, ...)`` with ``ndim`` trailing axes: its ``[j]``
        is column ``j``, broadcasting against stage values of ``ndim`` axes."""
        if ndim not in self._columns:  # once per point shape (one per solve)
            self._columns[ndim] = np.ascontiguousarray(self.weights.T).reshape(
                self.weights.T.shape + (1,) * ndim)
        return self._columns[ndim]

    def begin(self, h, first, batch_identical=True):
        """The sums of one step of size ``h`` whose first stage value is ``first``: a
        :class:`DotStepSums` for one point when ``batch_identical`` is False, else a
        :class:`StepSums`."""
        if not batch_identical and type(first) is np.ndarray and first.ndim == 1:
            return DotStepSums(self, h, first)
        return StepSums(self, h, first)


class StepSums:
    """One step's stage values ``values`` (``K``: a NumPy array ``(s, *shape)``, or a list
    for JAX) and their sums :meth:`total` (see :class:`StageSums`)."""

    __slots__ = ("spec", "h", "values", "_sums", "_columns")

    def __init__(self, spec: StageSums, h, first):
        self.spec, self.h = spec, h
        if type(first) is np.ndarray:
            self.values = np.empty((spec.stages,) + first.shape)
            self._sums = np.zeros((len(spec.weights),) + first.shape)
            self._columns = h * spec.columns(first.ndim)
        else:
            self.values = []
        self.add(0, first)

    def add(self, j, value):
        """Stage ``j``'s value (the stages come in order)."""
        if type(self.values) is np.ndarray:
            self.values[j] = value
            self._sums[j + 1:] += self._columns[j, j + 1:] * value
        else:
            self.values.append(value)

    def total(self, i):
        """``h sum_j W_ij K_j`` over the stages added (row ``i`` must not use later ones);
        on NumPy a view into this step's buffer, which no later :meth:`add` changes."""
        if type(self.values) is np.ndarray:
            return self._sums[i]
        return self.h * linear_combination(self.spec.weights[i], self.values, self.spec.nonzero[i])


class DotStepSums:
    """:class:`StepSums` of one point by BLAS dot products (see :class:`StageSums`): the
    stage values in a buffer ``(s, dim)``, and ``total(i)`` the product of the row
    ``h W[i]`` with them."""

    __slots__ = ("values", "_rows")

    def __init__(self, spec: StageSums, h, first):
        # zeros where no stage is yet: a row times them adds zeros (its weights there are
        # zero too), so a row need not be cut to its stages (two slices less a sum: 2.7 ->
        # 2.0 us)
        self.values = np.zeros((spec.stages,) + first.shape)
        self.values[0] = first
        self._rows = h * spec.weights  # h W_ij, one array operation per step

    def add(self, j, value):
        """Stage ``j``'s value (the stages come in order)."""
        self.values[j] = value

    def total(self, i):
        """``h sum_j W_ij K_j`` over the stages added (row ``i`` must not use later ones)."""
        return np.dot(self._rows[i], self.values)


def nonzero(row) -> tuple:
    """Indices of the non-zero entries of a coefficient row."""
    return tuple(int(j) for j in np.flatnonzero(row))
