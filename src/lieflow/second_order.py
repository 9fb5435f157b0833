"""Second-order systems on the tangent bundle ``TG = G x| g`` (seed Section VIII, appendix D).

The equations are, for a matrix group ``G`` with algebra vectors ``w`` (shape ``(dim,)``),

* ``rates="body"`` (``side="left"``):     ``g' = g hat(w)``, ``w' = accel(t, g, w)``;
* ``rates="spatial"`` (``side="right"``): ``g' = hat(w) g``, ``w' = accel(t, g, w)``.

(``side`` names the trivialisation of ``TG`` below; ``rates`` the frame of ``w``, the
word :func:`lieflow.solve`'s actions use: body rates are ``lf.RightAction``.)

The pair ``(g, w)`` is a point of ``TG``, which is itself a Lie group, the semidirect
product ``G x| g`` of seed Table I (:class:`~lieflow.groups.semidirect.SemidirectProduct`),
represented faithfully by ``2n x 2n`` block matrices. For ``side="left"``,

``M = [[g, g W], [0, g]]`` (``W = hat(w)``), and with ``g' = g W`` and ``F = hat(accel)``
``M' = [[g W, g W^2 + g F], [0, g W]] = M [[W, F], [0, W]] = M hat_TG((w, accel))``,

so the system is the *right* action of ``TG`` on itself with generator
``xi = (w, accel(t, g, w))``; for ``side="right"``, ``M = [[g, W g], [0, g]]`` and
``M' = hat_TG((w, accel)) M``, a *left* action. This is ERRATA 10: the product rule of
Table I gives the generator ``(a, b) = (w, F)`` because ``ad_{-w} w = 0``. Every
method of :mod:`lieflow.methods` then runs on ``TG`` unchanged and at full order
(RKMK with ``TG``'s exact ``dexpinv``, ``rkmk4_opt`` with ``TG``'s bracket, ``cg3``,
``cf4``, ``lie_euler``), and ``rk4`` is classical RK4 on the embedding.

With ``formulation="direct"`` (the default) the velocity lives in ``R^dim`` instead
(``DirectProduct(G, Rn(dim))``, ``diag(g, [[I, w], [0, 1]])``): the same generator
advances ``g`` by ``G`` and ``w`` additively (Engo's partitioned view with a direct
product). Both are exact descriptions of the same ODE, so both converge at the
method's order; they differ in their error constants, and the direct product with
``rk4`` is precisely classical RK4 on the embedded system ``(g as n x n numbers, w)``.

Where the error constants come from (``side="left"``; the right side is its mirror).
In ``G x| g`` the corner of ``M`` is ``g W = hat(sigma) g`` with ``sigma = Ad_g w``, the
*spatial* velocity, and a step ``M <- M exp_TG((V, U))`` gives, by Table I's product and
``Ad_{exp V} dexp_{V,left} = dexp_{V,right}``,

``w_new = Ad_{exp(-V)} w + dexp_{V,left}(U)``, i.e. ``sigma_new = sigma + Ad_g dexp_{V,right}(U)``:

the velocity slot is a Runge-Kutta method for ``sigma' = Ad_g accel(t, g, Ad_g^-1 sigma)``,
and the body rates are read back as ``w = Ad_g^-1 sigma``. Its local error carries the
derivatives of ``sigma(t)``, and every attitude error ``dtheta`` enters the rates as
``[w, dtheta]`` (size ``|w| |dtheta|``), even when ``accel`` does not depend on ``g``. In
``G x R^dim`` the algebra of ``R^dim`` is abelian (``dexpinv`` is the identity there), so the
velocity slot is the classical method applied to ``w' = accel(t, g, w)`` with the attitude
stages: its local error carries the derivatives of ``w(t)``, and the attitude reaches the
rates only through ``d accel / d g`` (for a torque-free body, not at all: the rates are
classical RK of Euler's equations).

So ``direct`` wins where the body rates are the smooth variable and the rates amplify
errors, and ``semidirect`` where the spatial velocity is smoother than the body rates.
Measured with ``rkmk4`` at equal steps (``python -m benchmarks.formulations``; the larger
of the configuration and velocity errors at the final time): ``direct`` is 450-630 times
more accurate on the torque-free spacecraft tumbling near its intermediate axis, 9-11
times on the multirotor (body-fixed forces), 2.3-2.7 times on the free rigid body;
``semidirect`` is 56 times more accurate on the heavy top spinning at 100 rad/s about its
symmetry axis, whose body rates precess at ``(I3 - I1)/I1 w3 = -80`` rad/s while its
spatial rates only nutate. On the seed's Example 24 (the sUAV in momentum form, which the
seed integrates on ``SE(3) x| se(3)``) they agree to 4%. The README's "Second-order
systems" has the table. Engo's partitioned RKMK (BIT 43, 2003) introduces the bundle's
group structure to run RKMK on ``TG``; the direct product is the same method with the
velocity's group taken abelian.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields

import numpy as np
from scipy.integrate import solve_ivp

from ._backend import is_jax_array, namespace
from .actions import LeftAction, RightAction
from .groups.base import LieGroup, default_tol
from .groups.product import DirectProduct
from .groups.rn import Euclidean, Rn
from .compiled import integrate
from .ensemble import solve_ensemble
from .groups.semidirect import SemidirectProduct
from .jax_runtime import device_array, float_array
from .methods import GeneratorError
from .outcomes import Outcome
from .result import EnsembleSolution, Solution
from .solve import solve
from .validation import (TracedCallError, check_callable, check_not_traced, event_list,
                         resolve_backend, traced_call_error)

FORMULATIONS = ("semidirect", "direct")
#: The formulation of :func:`solve_second_order` and :class:`TangentBundle` when none is
#: given: the more accurate one for rigid bodies and aircraft (module docstring).
DEFAULT_FORMULATION = "direct"
#: Options of :func:`lieflow.solve.solve` that :func:`solve_second_order` passes on as
#: they are; ``dense_output`` and ``events`` are translated (they see ``(g, w)``).
SOLVE_OPTIONS = frozenset({"rtol", "atol", "first_step", "max_step", "max_steps", "t_eval",
                           "unroll", "buffer", "args"})
#: Options of :func:`lieflow.solve_ensemble` that :func:`solve_second_order_ensemble`
#: passes on as they are.
ENSEMBLE_OPTIONS = frozenset({"n_steps", "save", "args_axis", "tol", "unroll", "devices",
                              "block", "workers", "chunk_size", "client", "store", "progress",
                              "retries", "reduce"})


@dataclass(frozen=True, kw_only=True, repr=False)
class SecondOrderSolution(Solution):
    """Result of :func:`solve_second_order` (and of :func:`solve_embedded`).

    Attributes
    ----------
    t : (K,) array
    g : (K, n, n) array
        Configurations, time first.
    w : (K, dim) array
        Velocities (body velocities for ``side="left"``, spatial for ``"right"``).
    y : array
        The integrated states: ``(K, N, N)`` elements of the bundle's group for
        :func:`solve_second_order`, ``(K, n*n + dim)`` vectors for :func:`solve_embedded`.
    nfev, outcome, success, status, message, method
        As for :class:`~lieflow.result.Solution`; ``nfev`` counts ``accel`` calls.
    sol : callable or None
        With ``dense_output=True``: ``sol(t) -> (g, w)``.
    formulation : str
        ``"semidirect"``, ``"direct"`` or ``"embedded"``.
    g_events, w_events : list of arrays or None
        Per event function, the configurations and velocities where it fired.
    """

    g: np.ndarray = None
    w: np.ndarray = None
    formulation: str = ""
    g_events: list = None
    w_events: list = None

    @classmethod
    def from_solution(cls, sol: Solution, g, w, formulation: str,
                      unpack=None) -> "SecondOrderSolution":
        """``sol`` (states on a tangent bundle) with its configurations ``g`` and velocities
        ``w``; ``unpack`` (a state -> ``(g, w)``), if given, reads its dense output and event
        states as ``(g, w)``."""
        extra = {}
        if unpack is not None and sol.sol is not None:
            extra["sol"] = lambda t: unpack(sol.sol(t))
        if unpack is not None and sol.y_events is not None:
            pairs = [unpack(y) if len(y) else (y, y) for y in sol.y_events]
            extra.update(g_events=[p[0] for p in pairs], w_events=[p[1] for p in pairs])
        base = {f.name: getattr(sol, f.name) for f in fields(Solution)}
        return cls(**dict(base, **extra), g=g, w=w, formulation=formulation)

    def __repr__(self):
        return super().__repr__().replace("SecondOrderSolution(",
                                          f"SecondOrderSolution({self.formulation}, ", 1)


class TangentBundle:
    """The group ``TG`` and the action on which a second-order system is integrated.

    Parameters
    ----------
    G : LieGroup
        Configuration group, elements ``(n, n)``, algebra vectors ``(dim,)``.
    side : {"left", "right"}
        ``g' = g hat(w)`` (left trivialised, body velocity) or ``g' = hat(w) g``.
    formulation : {"direct", "semidirect"}
        ``DirectProduct(G, Rn(dim))`` (elements ``(n + dim + 1, n + dim + 1)``; the
        default, :data:`DEFAULT_FORMULATION`) or ``SemidirectProduct(G, side)``
        (elements ``(2n, 2n)``).

    Attributes
    ----------
    group : LieGroup
        ``TG``; its algebra vectors are ``(v, u)``, shape ``(2 dim,)``.
    action : Action
        ``RightAction(group)`` for ``side="left"``, ``LeftAction(group)`` for ``"right"``.
    """

    def __init__(self, G: LieGroup, side: str = "left", formulation: str = DEFAULT_FORMULATION):
        _check_group_and_side(G, side)
        if formulation not in FORMULATIONS:
            raise ValueError(f"formulation must be one of {FORMULATIONS}; got {formulation!r}")
        self.G, self.side, self.formulation = G, side, formulation
        if formulation == "semidirect":
            self.group = SemidirectProduct(G, side)
        else:
            # velocities as vectors beside a group not stored as matrices (lf.S3)
            self._velocities = Rn(G.dim) if G.matrix_points else Euclidean(G.dim)
            self.group = DirectProduct(G, self._velocities)
        # g' = g hat(w) <-> M' = M hat(xi): TG acting on itself from the right (module docstring)
        self.action = RightAction(self.group) if side == "left" else LeftAction(self.group)

    def pack(self, g, w):
        """``(g, w)`` (``(..., n, n)``, ``(..., dim)``) -> element of :attr:`group`."""
        if self.formulation == "semidirect":
            return self.group.pack(g, w)
        return self.group.join([g, self._velocities.exp(w)])

    def unpack(self, y):
        """Element(s) of :attr:`group` -> ``(g, w)``; the inverse of :meth:`pack`.

        On ``G x| g``, ``w`` is read back through ``G.inverse(g)`` (``R^T`` on SO(3)): for
        the states of the extrinsic ``rk4``, slightly off the group, that is a smooth
        extension of the field, so the method keeps its order.
        """
        if self.formulation == "semidirect":
            return self.group.unpack(y)
        g, velocity = self.group.split(y)
        return g, self._velocities.log(velocity)

    def unpack_result(self, y):
        """:meth:`unpack` of a solver's states ``y``. A compiled solve's states (JAX arrays)
        are unpacked on the host and put back on the device: unpacked by eager JAX
        operations, each of them compiled once per new number of steps (JAX 0.10), the
        multirotor's pose and velocity took 0.7 s at every new tolerance, against 14 ms for
        the solve itself."""
        if not is_jax_array(y):
            return self.unpack(y)
        return tuple(device_array(x) for x in self.unpack(np.asarray(y)))

    def join(self, v, u):
        """The algebra vector ``(v, u)`` of :attr:`group` (``(..., 2 dim)``) from its halves."""
        if self.formulation == "semidirect":
            return self.group.join_vector(v, u)
        return self.group.join_vector([v, u])

    def generator(self, accel):
        """The generator ``(t, y[, args]) -> (w, accel(t, g, w[, args]))`` of the action
        (module docstring).

        ``accel`` failures are reported as :class:`~lieflow.methods.GeneratorError`
        naming ``accel`` and the time, which :func:`~lieflow.solve.solve` turns into
        ``success=False``.
        """
        dim = self.G.dim

        def xi(t, y, *args):  # args: lf.solve's parameters, passed on to accel
            g, w = self.unpack(y)
            try:
                a = np.asarray(accel(t, g, w, *args), dtype=float)
            except Exception as err:  # the user's function: name it and the time
                raise GeneratorError(Outcome.GENERATOR_RAISED, who="accel", t=float(t),
                                     error=f"{type(err).__name__}: {err}", g_shape=g.shape,
                                     w_shape=w.shape) from err
            if a.shape != (dim,):
                if a.size != dim or a.ndim > 1:
                    raise GeneratorError(Outcome.GENERATOR_SHAPE, who="accel", t=float(t),
                                         shape=a.shape, group=self.G.name, expected=(dim,),
                                         g_shape=g.shape, w_shape=w.shape)
                a = a.reshape(dim)
            if not all(map(math.isfinite, a.tolist())):  # a (dim,): floats (1.8 us -> 0.5)
                raise GeneratorError(Outcome.GENERATOR_NONFINITE, who="accel", t=float(t))
            return self.join(w, a)

        return xi

    def traceable_generator(self, accel):
        """:meth:`generator` for the compiled path (``backend="jax"``), traceable by JAX.

        No NumPy conversion and no checks on values: the compiled driver checks the
        shape (static) and ends the solution at the first non-finite state. The result
        is a value, equal (and hashing equal) for the same bundle and ``accel``, so the
        compiled path's cache finds the function it compiled before.
        """
        return _TraceableGenerator(self, accel)

    def event(self, ev):
        """``ev(t, g, w)`` as an event on the packed state, keeping ``terminal``/``direction``."""
        check_callable(ev, "events", "event(t, g, w) -> float")

        def packed(t, y):
            return ev(t, *self.unpack(y))

        packed.__name__ = getattr(ev, "__name__", repr(ev))
        packed.call = "event(t, g, w)"  # how messages say it is called
        packed.terminal = getattr(ev, "terminal", False)
        packed.direction = getattr(ev, "direction", 0)
        return packed

    def __repr__(self):
        return f"TangentBundle({self.G.name}, side={self.side!r}, formulation={self.formulation!r})"


@dataclass(frozen=True)
class _TraceableGenerator:
    """``(t, y) -> (w, accel(t, g, w))`` on ``bundle``, with no NumPy calls (JAX traces it);
    ``y`` may also be a NumPy batch ``(N, *point_shape)`` (:func:`solve_second_order_ensemble`)."""

    bundle: TangentBundle
    accel: object
    #: the user's function, as failures name it
    who = "accel"

    def __call__(self, t, y, *args):
        # args: lf.integrate's parameters, passed on as accel(t, g, w, args)
        G = self.bundle.G
        g, w = self.bundle.unpack(y)
        a = namespace(y).asarray(self.accel(t, g, w, *args))
        # w is (dim,), or (N, dim) for a NumPy ensemble's batch: the same shape back (one
        # trajectory may also give dim numbers in one axis, as on the NumPy path, and with
        # dim = 1 any layout of the N numbers is unambiguous); a batch in another layout of
        # the same size, e.g. (dim, N), is refused, not reshaped into scrambled values
        if a.shape != w.shape and not (a.size == w.size and (
                (w.ndim == 1 and a.ndim <= 1) or w.shape[-1] == 1)):
            if namespace(y) is np:  # a NumPy ensemble's batch: the solve names the mistake
                raise GeneratorError(Outcome.GENERATOR_SHAPE, who="accel", t=float(t),
                                     shape=a.shape, group=G.name, expected=w.shape,
                                     g_shape=g.shape, w_shape=w.shape)
            raise ValueError(f"accel returned shape {a.shape} for g of shape {g.shape} and w "
                             f"of shape {w.shape}; {G.name} needs accelerations of shape "
                             f"{w.shape}")
        return self.bundle.join(w, a.reshape(w.shape))


@functools.lru_cache(maxsize=64)
def _cached_bundle(G, side, formulation):
    return TangentBundle(G, side, formulation)


def tangent_bundle(G, side="left", formulation=DEFAULT_FORMULATION) -> TangentBundle:
    """The :class:`TangentBundle` of ``(G, side, formulation)``, one object per triple (so
    the compiled path, whose cache is keyed on the group and generator, compiles once)."""
    try:
        return _cached_bundle(G, side, formulation)
    except TypeError:  # an unhashable group or option: a fresh bundle (which checks them)
        return TangentBundle(G, side, formulation)


#: The frame of the velocity -> the trivialisation of TG that integrates it.
RATES = {"body": "left", "spatial": "right"}


def trivialisation(rates=None, side=None) -> str:
    """``"left"`` or ``"right"`` from ``rates`` (``"body"``, the default, or ``"spatial"``)
    or its older name ``side``; both given must agree."""
    if rates is not None and rates not in RATES:
        raise ValueError(f"rates must be 'body' (g' = g hat(w)) or 'spatial' (g' = hat(w) g); "
                         f"got {rates!r}")
    if side is not None and rates is not None and RATES[rates] != side:
        raise ValueError(f"rates={rates!r} and side={side!r} contradict each other: give "
                         "rates only ('body' is side='left', 'spatial' is side='right')")
    return side if side is not None else RATES[rates or "body"]


def _check_group_and_side(G, side):
    if not isinstance(G, LieGroup):
        raise TypeError(f"group must be a LieGroup such as lf.SO3 or lf.SE3; got {G!r}")
    if side not in ("left", "right"):
        raise ValueError(f"side must be 'left' (g' = g hat(w)) or 'right' (g' = hat(w) g); got {side!r}")


def _initial_state(G, g0, w0, check, tol):
    """``(g0, w0)`` as float arrays, with errors that name them."""
    tol = default_tol(g0) if tol is None else tol
    g0 = np.array(g0, dtype=float)
    w0 = np.array(w0, dtype=float)
    if g0.shape != G.point_shape:
        raise ValueError(f"g0 must be a {G.name} element of shape {G.point_shape}; got shape "
                         f"{g0.shape}")
    if w0.shape != (G.dim,):
        if w0.size != G.dim or w0.ndim > 1:
            raise ValueError(f"w0 must be a {G.name} algebra vector of shape ({G.dim},); "
                             f"got shape {w0.shape}")
        w0 = w0.reshape(G.dim)
    if not (np.isfinite(g0).all() and np.isfinite(w0).all()):
        raise ValueError("g0 and w0 must be finite; they contain NaN or inf")
    if check:
        G.check(g0, tol)
    return g0, w0


def solve_second_order(accel, g0, w0, t_span, h=None, group=None, method="rkmk4", side=None,
                       formulation=DEFAULT_FORMULATION, coordinates="exp", check=True, tol=None,
                       backend=None, rates=None, **options) -> SecondOrderSolution:
    """Integrate ``g' = g hat(w)``, ``w' = accel(t, g, w)`` on ``TG``.

    Parameters
    ----------
    accel : callable
        ``accel(t, g, w) -> (dim,)``: the velocity's derivative, given ``g`` (shaped
        ``group.point_shape``: ``(n, n)``, or ``(4,)`` for ``lf.S3``) and ``w`` ``(dim,)``.
    g0 : array_like
        Initial configuration, an element of ``group``.
    w0 : (dim,) array_like
        Initial velocity, in the frame ``rates`` names.
    t_span : (t0, t1)
    h : float, optional
        Fixed step size; the last step is shortened to land on ``t1``. Leave it out for
        adaptive steps with an embedded method (e.g. ``"rkmk45"``).
    group : LieGroup
        ``G``, e.g. ``lf.SO3`` or ``lf.SE3``.
    method : str or Method
        Any method of :func:`lieflow.methods`, or e.g. ``lf.RKMK(tableau)``; ``"rk4"``
        is the extrinsic baseline (classical RK4 on the embedding).
    rates : {"body", "spatial"}
        The frame of the velocity ``w``: ``"body"`` (default), ``g' = g hat(w)``, the
        kinematics ``lf.solve`` integrates with ``lf.RightAction``; ``"spatial"``,
        ``g' = hat(w) g``, ``lf.LeftAction``'s.
    side : {"left", "right"}, optional
        The older name of the same choice, after the trivialisation of ``w``:
        ``"left"`` is ``rates="body"``, ``"right"`` is ``rates="spatial"``.
    formulation : {"direct", "semidirect"}
        Integrate on ``G x R^dim`` (default: the velocity advanced additively) or on
        ``G x| g``. The module docstring derives their error constants: ``direct`` is the
        more accurate for rigid bodies and aircraft (450 times on a tumbling spacecraft,
        10 on a multirotor), ``semidirect`` where the spatial velocity is smoother than
        the body rates (a fast symmetric top: 56 times).
    coordinates : {"exp", "cayley"}
        Coordinate map of ``TG`` (Cayley needs a quadratic ``G``).
    check : bool
        Verify that ``g0`` lies on ``group`` to ``tol``.
    backend : {None, "numpy", "jax"}
        ``"jax"`` runs the compiled path (:mod:`lieflow.compiled`; ``accel``
        must be traceable by JAX, e.g. written with ``jax.numpy``); None picks it when
        ``g0`` or ``w0`` is a JAX array. ``sol.g`` and ``sol.w`` are then JAX arrays.
    **options
        Passed to :func:`lieflow.solve.solve` (names in :data:`SOLVE_OPTIONS`): ``rtol``,
        ``atol``, ``first_step``, ``max_step``, ``max_steps`` for adaptive steps, and
        ``t_eval`` for states at given times (interpolated on ``TG``), ``args``
        (parameters: ``accel`` is then called as ``accel(t, g, w, args)``), ``unroll`` and
        ``buffer`` for the compiled path. Also
        ``dense_output=True`` (``sol.sol(t)`` returns ``(g, w)``) and ``events``:
        functions ``event(t, g, w) -> float`` with SciPy's ``terminal`` and
        ``direction`` attributes; ``sol.t_events``, ``sol.g_events``, ``sol.w_events``.

    Returns
    -------
    SecondOrderSolution
        ``t``, ``g`` ``(K, n, n)``, ``w`` ``(K, dim)``, time first. If ``accel`` raises
        or returns NaN/inf, or a step leaves the finite numbers, ``success`` is False,
        ``message`` names the time and the cause, and every step before it is kept.
        Bad input (shapes, ``g0`` off the group, ``h``, ``t_span``, unknown names)
        raises ``ValueError`` or ``TypeError``.
    """
    if group is None:
        raise ValueError("give the configuration group, e.g. group=lf.SO3 or group=lf.SE3")
    check_callable(accel, "accel", "accel(t, g, w)")
    dense_output = options.pop("dense_output", False)
    events = options.pop("events", None)
    unknown = sorted(set(options) - SOLVE_OPTIONS)
    if unknown:
        raise TypeError(f"solve_second_order got unexpected options {unknown}; it passes on "
                        f"{sorted(SOLVE_OPTIONS | {'dense_output', 'events'})} to lieflow.solve")
    check_not_traced("lf.solve_second_order", g0, w0, t_span, h, options.get("args"))
    backend = resolve_backend(backend, g0, w0)
    bundle = tangent_bundle(group, trivialisation(rates, side), formulation)
    generator = bundle.traceable_generator(accel) if backend == "jax" else bundle.generator(accel)
    g0, w0 = _initial_state(group, g0, w0, check, tol)
    events = [bundle.event(ev) for ev in event_list(events, "event(t, g, w) -> float")] or None
    # g0 was checked above; the packed state is on TG by construction
    try:
        sol = solve(generator, bundle.pack(g0, w0), t_span, h=h, method=method,
                    action=bundle.action, coordinates=coordinates, check=False,
                    dense_output=dense_output, events=events, backend=backend, **options)
    except TracedCallError:  # accel closes over a tracer: name this solver's traceable form
        raise traced_call_error("lf.solve_second_order") from None
    return SecondOrderSolution.from_solution(sol, *bundle.unpack_result(sol.y), formulation,
                                             bundle.unpack)


def integrate_second_order(accel, g0, w0, t0, t1, n_steps, group, method="rkmk4", rates=None,
                           side=None, formulation=DEFAULT_FORMULATION, coordinates="exp",
                           args=None, unroll=1):
    """``(g, w)`` at ``t1`` after ``n_steps`` equal steps from ``(g0, w0)`` at ``t0``: the
    system of :func:`solve_second_order` through :func:`lieflow.integrate`.

    Pure and traceable: use it inside ``jax.jit``, ``jax.vmap`` and ``jax.grad`` (with
    respect to ``g0``, ``w0``, ``t0``, ``t1`` and ``args``); the state is packed into
    ``TG`` (:class:`TangentBundle`) and unpacked at the end, both traceable. Needs
    JAX (``pip install 'lieflow[jax]'``).

    Parameters
    ----------
    accel : callable
        ``accel(t, g, w) -> (dim,)``, or ``accel(t, g, w, args)`` when ``args`` is given;
        traceable by JAX (``jax.numpy``).
    g0 : array_like
        Initial configuration, shaped ``group.point_shape``; not checked for membership
        (it may be a tracer).
    w0 : (dim,) array_like
        Initial velocity in the frame ``rates`` names.
    t0, t1 : float
    n_steps : int
        Number of steps (a Python int: it fixes the loop length).
    group, method, rates, side, formulation, coordinates :
        As for :func:`solve_second_order`.
    args : pytree, optional
        Parameters of ``accel`` (differentiable).
    unroll : int
        Steps per iteration of the compiled loop.

    Returns
    -------
    (g, w) : (jax.Array, jax.Array)
        The final configuration ``group.point_shape`` and velocity ``(dim,)``.
    """
    if group is None:
        raise ValueError("give the configuration group, e.g. group=lf.SO3 or group=lf.SE3")
    check_callable(accel, "accel", "accel(t, g, w)")
    bundle = tangent_bundle(group, trivialisation(rates, side), formulation)
    g0, w0 = float_array(g0), float_array(w0)
    if g0.shape != group.point_shape or w0.shape != (group.dim,):
        raise ValueError(f"g0 must have shape {group.point_shape} and w0 shape ({group.dim},) "
                         f"for {group.name}; got {g0.shape} and {w0.shape}")
    y1 = integrate(bundle.traceable_generator(accel), bundle.pack(g0, w0), t0, t1, n_steps,
                   method=method, action=bundle.action, coordinates=coordinates, args=args,
                   unroll=unroll)
    return bundle.unpack(y1)


@dataclass(frozen=True, kw_only=True, repr=False)
class SecondOrderEnsembleSolution(EnsembleSolution):
    """Result of :func:`solve_second_order_ensemble`.

    Attributes
    ----------
    g : array of shape ``(K, N, *G.point_shape)``
        Configurations, time first, then trajectories.
    w : array of shape ``(K, N, dim)``
        Velocities.
    formulation : str
    t, y, nfev, outcome, message, method, backend, success, status
        As for :class:`~lieflow.result.EnsembleSolution` (``y``: the states on the bundle).
    """

    g: object = None
    w: object = None
    formulation: str = ""

    def __repr__(self):
        return super().__repr__().replace("EnsembleSolution(",
                                          f"SecondOrderEnsembleSolution({self.formulation}, ", 1)


def solve_second_order_ensemble(accel, g0s, w0s, t_span, h=None, group=None, method="rkmk4",
                                rates=None, side=None, formulation=DEFAULT_FORMULATION,
                                coordinates="exp", args=None, backend="numpy", check=True,
                                **options) -> SecondOrderEnsembleSolution:
    """``N`` trajectories of ``g' = g hat(w)``, ``w' = accel(t, g, w)`` at fixed steps.

    Each ``(g0, w0)`` is packed into ``TG`` (:class:`TangentBundle`) and the batch is
    integrated by :func:`lieflow.solve_ensemble`, so both backends and all its options
    apply, and every trajectory equals the single :func:`solve_second_order` run from it.

    Parameters
    ----------
    accel : callable
        ``accel(t, g, w)`` (``accel(t, g, w, args)`` with ``args``). On the NumPy backend
        it gets the whole batch, ``g`` ``(N, *G.point_shape)`` and ``w`` ``(N, dim)``, and
        returns ``(N, dim)`` (write it with ``...`` indexing); on the JAX backend one
        trajectory's ``g``, ``w`` (``jax.vmap``), traceable.
    g0s : array_like of shape ``(N, *G.point_shape)``
    w0s : array_like of shape ``(N, dim)``
    t_span, h, group, method, rates, side, formulation, coordinates :
        As for :func:`solve_second_order` (embedded methods run at fixed steps here).
    args, backend :
        As for :func:`lieflow.solve_ensemble`.
    check : bool
        Verify that every ``g0`` lies on ``group`` (to ``tol``, an option).
    **options
        Passed to :func:`lieflow.solve_ensemble` (names in :data:`ENSEMBLE_OPTIONS`):
        ``n_steps`` instead of ``h``, ``save``, ``args_axis``, ``tol``, ``unroll``,
        ``devices``, ``block``, ``workers``, ``chunk_size``, ``client``, ``store``,
        ``progress``, ``retries`` and ``reduce``. A reducer sees each chunk's states on
        ``TG`` (``sol.y``); ``lf.TangentBundle(group, side, formulation).unpack(sol.y)``
        gives its ``(g, w)``.

    Returns
    -------
    SecondOrderEnsembleSolution
        ``g`` ``(K, N, *G.point_shape)``, ``w`` ``(K, N, dim)``, time first (None with
        ``reduce``, whose result is ``reduced``).
    """
    if group is None:
        raise ValueError("give the configuration group, e.g. group=lf.SO3 or group=lf.SE3")
    check_callable(accel, "accel", "accel(t, g, w)")
    unknown = sorted(set(options) - ENSEMBLE_OPTIONS)
    if unknown:
        raise TypeError(f"solve_second_order_ensemble got unexpected options {unknown}; it "
                        f"passes on {sorted(ENSEMBLE_OPTIONS)} to lieflow.solve_ensemble")
    check_not_traced("lf.solve_second_order_ensemble", g0s, w0s, t_span, h, args)
    bundle = tangent_bundle(group, trivialisation(rates, side), formulation)
    g0s, w0s = np.array(g0s, dtype=float), np.array(w0s, dtype=float)
    if (g0s.shape[1:] != group.point_shape or w0s.shape[1:] != (group.dim,)
            or g0s.shape[:1] != w0s.shape[:1] or g0s.ndim != len(group.point_shape) + 1):
        raise ValueError(f"g0s must have shape (N, *{group.point_shape}) and w0s shape "
                         f"(N, {group.dim}) for {group.name}, with the same N; got {g0s.shape} "
                         f"and {w0s.shape}")
    if not (np.isfinite(g0s).all() and np.isfinite(w0s).all()):
        raise ValueError("g0s and w0s must be finite; they contain NaN or inf")
    if check:
        group.check(g0s, options.get("tol"))
    try:
        ens = solve_ensemble(bundle.traceable_generator(accel), bundle.pack(g0s, w0s), t_span,
                             h=h, method=method, action=bundle.action, coordinates=coordinates,
                             args=args, backend=backend, check=False, **options)
    except TracedCallError:  # accel closes over a tracer: name this solver's traceable form
        raise traced_call_error("lf.solve_second_order_ensemble") from None
    g, w = (None, None) if ens.y is None else bundle.unpack_result(ens.y)
    base = {f.name: getattr(ens, f.name) for f in fields(EnsembleSolution)}
    return SecondOrderEnsembleSolution(**base, g=g, w=w, formulation=formulation)


def solve_embedded(accel, g0, w0, t_span, group, side=None, method="DOP853", rtol=1e-13,
                   atol=1e-13, t_eval=None, rates=None) -> SecondOrderSolution:
    """The same system by SciPy's ``solve_ivp`` on the embedding ``R^(n*n + dim)``.

    The state is ``z = (g.ravel(), w)`` and ``z' = ((g hat(w)).ravel(), accel(t, g, w))``
    (``hat(w) g`` for ``side="right"``): what a user writes without lieflow, and the
    reference for convergence tests. ``g`` drifts off the group at the method's
    tolerance.

    Parameters
    ----------
    accel, g0, w0, t_span, group, rates, side
        As for :func:`solve_second_order`.
    method, rtol, atol, t_eval
        Passed to ``scipy.integrate.solve_ivp``.

    Returns
    -------
    SecondOrderSolution
        ``y`` holds the ``(K, n*n + dim)`` states; ``method`` is ``"scipy:<method>"``.
    """
    side = trivialisation(rates, side)
    _check_group_and_side(group, side)
    g0, w0 = _initial_state(group, g0, w0, check=True, tol=None)
    shape, k = group.point_shape, g0.size

    def rhs(t, z):
        g, w = z[:k].reshape(shape), z[k:]
        g_dot = group.right_velocity(g, w) if side == "left" else group.left_velocity(w, g)
        return np.concatenate([np.ravel(g_dot), accel(t, g, w)])

    out = solve_ivp(rhs, t_span, np.concatenate([g0.ravel(), w0]), method=method, rtol=rtol,
                    atol=atol, t_eval=t_eval)
    z = out.y.T
    outcome = {0: Outcome.COMPLETED, 1: Outcome.TERMINAL_EVENT}.get(out.status,
                                                                     Outcome.SOLVER_FAILED)
    return SecondOrderSolution(t=out.t, y=z, nfev=out.nfev, outcome=outcome,
                               message=out.message, method=f"scipy:{method}",
                               n_steps=len(out.t) - 1, g=z[:, :k].reshape((-1,) + shape),
                               w=z[:, k:], formulation="embedded")
