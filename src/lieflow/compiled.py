"""The compiled path (extra ``lieflow[jax]``): every method under ``jax.jit``, ``vmap``, ``grad``.

There is no second copy of the mathematics here. The group kernels pick ``jax.numpy``
from their inputs (:func:`lieflow._backend.namespace`) and the methods' ``step``
functions are plain arithmetic over :class:`~lieflow.methods.System`, so this module
only supplies what the NumPy driver does in Python:

* :class:`JaxSystem`, a :class:`~lieflow.methods.System` that calls the generator
  directly (no ``np.asarray``, so it can be traced) and passes it ``args``;
* :func:`integrate`, the pure functional form (final state only; a ``lax.scan`` over
  the fixed steps), usable inside the user's own ``jit``, ``vmap`` and ``grad``;
* :func:`solve_jax`, what ``lf.solve(..., backend="jax")`` runs: the fixed-step loop
  compiled as one ``lax.scan`` that collects the states, and adaptive steps as a
  ``lax.while_loop`` over a bounded buffer (refilled until ``t1``); the controller's
  formulas, the initial step and the methods' error norms are :mod:`lieflow.solve`'s and
  the methods' own, written to trace.

Precision. The first call into the JAX path (``lf.integrate``, ``backend="jax"``)
imports JAX and turns on ``jax_enable_x64``, unless the environment variable
``JAX_ENABLE_X64`` is set, so states are float64 and agree with the NumPy path to
round-off (about 1e-15 per step); inputs are cast to JAX's default float dtype, so a
float32 array made before that first call is promoted. Call :func:`lieflow.compiled.setup`
(or any JAX-path function) before tracing your own functions, so that the flag does
not change under a trace. float32 works: set ``JAX_ENABLE_X64=0`` in the environment
before starting Python (or call ``jax.config.update("jax_enable_x64", False)`` after
the first call); everything is then float32. The small-angle switch points of
:mod:`lieflow.groups.coefficients` are tuned for float64 but both branches stay
accurate to float32 round-off. Measured on Example 23 (t in [0, 10], ``rkmk4``, JAX 0.10
CPU): at h = 0.05 and 0.01 the float32 error is 4.7e-4 and 2.6e-5 rad (float64: 4.7e-4
and 8.3e-7) and the state stays within 2e-6 and 4e-6 of SO(3); round-off then grows
about linearly with the step count (h = 0.001: 1.6e-3 rad, 2.3e-4 off SO(3)), so
float32 suits short horizons and ensembles that need about 1e-4.

Compiler options. On the CPU, the solvers' compiled functions (``backend="jax"``,
``solve_ensemble``) are compiled with XLA's older loop emitters (:data:`_CPU_OPTIONS`),
about 20% faster for these small elementwise kernels; the option applies to those
functions only. :func:`integrate` runs with JAX's defaults, since it may be called inside
the user's own ``jit``, which fixes the options.

The generator must be traceable: use ``jax.numpy`` (``jnp.sin``, ``jnp.stack``) instead
of ``numpy``, and ``jnp.where`` / ``lax.cond`` instead of Python ``if`` on values. A
generator that is not gets a :class:`TypeError` saying so.
"""

from __future__ import annotations

import math
import os

import numpy as np

from .actions import as_action
from .coordinates import get_coordinates
from .methods import System, get_method
from .solve import (Solution, StepFailure, _check_positive, _check_span, _check_step, _growth,
                    _initial_step, _shrink, needs_dense, record_steps, recorder, step_times)

_NO_ARGS = object()
_jax_module = None


def _jax():
    """Import JAX (once), turning on float64 unless ``JAX_ENABLE_X64`` says otherwise."""
    global _jax_module
    if _jax_module is None:
        try:
            import jax
        except ImportError as err:  # pragma: no cover - exercised only without the extra
            raise ImportError("the compiled path needs JAX: pip install 'lieflow[jax]' "
                              "(or pip install jax)") from err
        if "JAX_ENABLE_X64" not in os.environ:
            jax.config.update("jax_enable_x64", True)
        _jax_module = jax
    return _jax_module


def setup():
    """Import JAX and turn on float64 (see the module docstring); returns the ``jax`` module."""
    return _jax()


#: XLA CPU options for lieflow's compiled functions. The older loop emitters (instead of
#: the MLIR fusion emitters of JAX 0.5+) run the many small elementwise fusions of a
#: Lie group step faster: measured on Example 23 (rkmk4, 2-core x86-64, JAX 0.10, three
#: alternating runs each) 237-253 instead of 304-310 ns per trajectory-step for an
#: ensemble of 10^4 on two devices, and 1.10 instead of 1.25 us per step for one trajectory.
_CPU_OPTIONS = {"xla_cpu_use_fusion_emitters": False}
_compiler_options = []


def jit(fn, top_level=True):
    """``jax.jit(fn)`` with :data:`_CPU_OPTIONS` when JAX runs on the CPU and accepts them
    (checked once; a JAX without the option compiles with its defaults). JAX takes
    compiler options only for a jit called outside any trace: ``top_level=False`` for a
    function that may run inside the user's ``jit``, ``vmap`` or ``grad``."""
    jax = _jax()
    if not top_level:
        return jax.jit(fn)
    if not _compiler_options:
        options = None
        if jax.default_backend() == "cpu":
            try:
                jax.jit(lambda x: x + 1.0, compiler_options=_CPU_OPTIONS)(1.0)
                options = _CPU_OPTIONS
            except Exception:  # pragma: no cover - an XLA that dropped the option
                options = None
        _compiler_options.append(options)
    return jax.jit(fn, compiler_options=_compiler_options[0])


def is_jax_array(x) -> bool:
    """True for a JAX array or tracer, without importing JAX."""
    return type(x).__module__.startswith("jax")


def _not_traceable_errors():
    jax = _jax()
    return (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError,
            jax.errors.TracerBoolConversionError, jax.errors.TracerIntegerConversionError)


class JaxSystem(System):
    """A :class:`~lieflow.methods.System` whose generator JAX can trace.

    ``f`` calls ``generator(t, y)`` (or ``generator(t, y, args)``) directly and only
    checks the shape, which is static; ``nfev`` counts calls at trace time, i.e. the
    evaluations of one traced step.
    """

    def __init__(self, generator, action, coordinates=None, batch_shape=(), kind="element",
                 args=_NO_ARGS):
        super().__init__(generator, action, coordinates, batch_shape, kind)
        self.args = args

    def f(self, t, y):
        jnp = _jax().numpy
        self.nfev += 1
        try:
            xi = self.generator(t, y) if self.args is _NO_ARGS else self.generator(t, y, self.args)
            xi = jnp.asarray(xi)
        except _not_traceable_errors() as err:
            raise TypeError(
                "the generator is not traceable by JAX, which the compiled path (backend='jax', "
                "lf.integrate, lf.solve_ensemble(backend='jax')) needs: write it with jax.numpy "
                "(import jax.numpy as jnp; jnp.sin, jnp.stack, ...) instead of numpy, and use "
                "jnp.where or jax.lax.cond instead of Python 'if' on values. JAX said: "
                f"{type(err).__name__}: {str(err).splitlines()[0]}") from err
        if xi.shape != self.xi_shape:
            if xi.size == math.prod(self.xi_shape) and xi.ndim <= 1:
                return xi.reshape(self.xi_shape)
            raise ValueError(f"generator returned shape {xi.shape}; {self.group.name} needs algebra "
                             f"vectors of shape {self.xi_shape}")
        return xi


# --- set-up --------------------------------------------------------------------


def _setup(action, method, coordinates):
    if action is None:
        raise ValueError("give the action, e.g. action=lf.LeftAction(lf.SO3) for y' = hat(xi) y")
    action = as_action(action)
    method = get_method(method)
    coords = get_coordinates(coordinates, action.group)
    method.validate(System(None, action, coords))
    return action, method, coords


def _float_array(y):
    """``y`` as a JAX array of JAX's default float dtype: float64 with ``jax_enable_x64``
    (the default here; a float32 array made before the first call is promoted), float32
    without."""
    jnp = _jax().numpy
    y = jnp.asarray(y)
    dtype = jnp.result_type(float)
    return y if y.dtype == dtype else y.astype(dtype)


def _fsal(method) -> bool:
    """Embedded (adaptive) methods take and return the generator value at the step's start."""
    return bool(getattr(method, "adaptive", False))


def _step_function(method, keep_stats=False):
    """``step(system, t, y, h, f0) -> (y_new, f_new)``; ``f0``/``f_new`` are None unless FSAL.

    With ``keep_stats`` (embedded methods) it returns ``(y_new, f_new, stats)``, the
    step's data for its continuous extension (``method.interpolant``).
    """
    if _fsal(method):
        def step(system, t, y, h, f0):
            y_new, _, stats = method.step(system, t, y, h, f0)
            return (y_new, stats["f_new"], stats) if keep_stats else (y_new, stats["f_new"])
    else:
        def step(system, t, y, h, f0):
            return method.step(system, t, y, h)[0], None
    return step


def _grid(t0, t1, n_steps):
    """``n_steps + 1`` equally spaced times from ``t0`` to ``t1`` (the last exactly ``t1``)."""
    jnp = _jax().numpy
    t0, t1 = jnp.asarray(t0, dtype=float), jnp.asarray(t1, dtype=float)
    h = (t1 - t0) / n_steps
    t = t0 + h * jnp.arange(n_steps + 1)
    return t.at[-1].set(t1)


def _march(system, method, y0, t, unroll=1, collect=False, keep_stats=False):
    """Fixed steps over the grid ``t`` (``(n+1,)``) as one ``lax.scan``.

    Returns the final state, or with ``collect`` the ``(n, *point_shape)`` states after
    each step; with ``keep_stats`` also each step's interpolation data, as
    ``(states, stats)`` (each leaf of ``stats`` with a leading step axis).
    """
    lax = _jax().lax
    step = _step_function(method, keep_stats)
    f0 = system.f(t[0], y0) if _fsal(method) else None

    def body(carry, th):
        y, f = carry
        y_new, f_new, *stats = step(system, th[0], y, th[1], f)
        out = (y_new, stats[0]) if keep_stats else y_new
        return (y_new, f_new), (out if collect else None)

    (y, _), ys = lax.scan(body, (y0, f0), (t[:-1], t[1:] - t[:-1]), unroll=unroll)
    return ys if collect else y


_CACHE: dict = {}
_CACHE_SIZE = 256


def _cached(build, generator, method, action, *rest):
    """``build(generator, method, action, *rest)``, memoised on everything static.

    Actions are keyed by their type and group, so that ``lf.LeftAction(lf.SO3)`` written
    anew at each call finds the compiled function; an unhashable generator (e.g. a
    ``functools.partial`` of an array) is compiled afresh each call.
    """
    key = (build.__name__, generator, method, type(action), action.group, *rest)
    try:
        hit = _CACHE.get(key)
    except TypeError:  # unhashable
        return build(generator, method, action, *rest)
    if hit is None:
        if len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        hit = _CACHE[key] = build(generator, method, action, *rest)
    return hit


def _compiled_march(generator, method, action, coords, kind, has_args, unroll, collect,
                    keep_stats=False):
    """A jitted ``(y0, t, args) -> state(s)``, cached on everything static; only
    ``collect`` (the solver's) is always called outside a trace."""

    def run(y0, t, args):
        system = JaxSystem(generator, action, coords, kind=kind, args=args if has_args else _NO_ARGS)
        return _march(system, method, y0, t, unroll, collect, keep_stats)

    return jit(run, top_level=collect)


# --- the functional form -------------------------------------------------------


def integrate(generator, y0, t0, t1, n_steps, method="rkmk4", action=None, coordinates="exp",
              args=None, unroll=1):
    """The state at ``t1`` after ``n_steps`` equal steps of ``method`` from ``y0`` at ``t0``.

    Pure and traceable: use it inside ``jax.jit``, ``jax.vmap`` and ``jax.grad`` (with
    respect to ``y0``, ``t0``, ``t1`` and ``args``). Called outside a trace it compiles
    once per generator, method, action, point shape and ``n_steps``, and reuses that.

    Parameters
    ----------
    generator : callable
        ``generator(t, y)``, or ``generator(t, y, args)`` when ``args`` is given, returning
        the algebra vector ``(dim,)``; it must be traceable by JAX (``jax.numpy``).
    y0 : array_like
        Initial point: a group element ``(n, n)`` or, for a left action, a vector ``(n,)``.
        Not checked for membership (it may be a tracer).
    t0, t1 : float
    n_steps : int
        Number of steps (a Python int: it fixes the loop length).
    method, action, coordinates :
        As for :func:`lieflow.solve`; adaptive methods run at fixed steps here.
    args : pytree, optional
        Parameters of the generator, passed through to it (differentiable).
    unroll : int
        Steps per iteration of the compiled loop (``lax.scan``'s ``unroll``).

    Returns
    -------
    jax.Array
        The final state, shaped like ``y0``.
    """
    action, method, coords = _setup(action, method, coordinates)
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise ValueError(f"n_steps must be a positive Python int (it fixes the loop length); "
                         f"got {n_steps!r}")
    if not callable(generator):
        raise TypeError(f"generator must be callable as generator(t, y); got {generator!r}")
    y0 = _float_array(y0)
    kind = action.point_kind(y0)
    run = _cached(_compiled_march, generator, method, action, coords, kind, args is not None,
                  int(unroll), False)
    return run(y0, _grid(t0, t1, int(n_steps)), args)


# --- the solver ----------------------------------------------------------------


def _trace_fevals(method, system_factory, y0):
    """Generator evaluations of one step (counted while tracing it, nothing compiled)."""
    jax = _jax()
    system = system_factory()
    step = _step_function(method)
    f0 = jax.ShapeDtypeStruct(system.xi_shape, y0.dtype) if _fsal(method) else None
    jax.eval_shape(lambda y, f: step(system, 0.0, y, 0.1, f), y0, f0)
    return system.nfev


def _fevals_counter(generator, method, action, coords, kind, has_args, shape):
    """``(y0, args) -> evaluations per step``, traced on the first call only (tracing a
    step costs as much as a short compiled solve)."""
    count = []

    def per_step(y0, args):
        if not count:
            count.append(_trace_fevals(method, lambda: JaxSystem(
                generator, action, coords, kind=kind, args=args if has_args else _NO_ARGS), y0))
        return count[0]

    return per_step


def solve_jax(generator, y0, t_span, h=None, method="rkmk4", action=None, coordinates="exp",
              check=True, tol=1e-10, rtol=1e-6, atol=1e-9, first_step=None, max_step=np.inf,
              max_steps=1_000_000, dense_output=False, t_eval=None, events=None, args=None,
              unroll=1, buffer=1024) -> Solution:
    """:func:`lieflow.solve` on the compiled path; the same arguments and :class:`Solution`.

    ``sol.t`` and ``sol.y`` are JAX arrays (time first). Fixed steps (``h`` given) run as
    one compiled ``lax.scan``; adaptive steps (``h=None``, an embedded method) as a
    ``lax.while_loop`` that stores up to ``buffer`` accepted steps per compiled call and
    is called again until ``t1`` (so ``max_steps`` is no memory bound). Compilation is
    cached per generator, method, action and shapes: the second solve of the same problem
    (any ``y0``, ``t_span``, ``h`` giving the same number of steps, tolerances) runs
    without recompiling.

    Dense output, ``t_eval`` and events: the compiled loop also keeps each step's
    interpolation data (stage derivatives), and the steps are then handed to the NumPy
    driver's recorder, so interpolants, ``t_eval`` points and event times are those of the
    NumPy path, computed with NumPy: ``sol.sol`` takes and returns NumPy arrays, and the
    generator and event functions are called there with NumPy arrays (which ``jax.numpy``
    functions accept; ``rkmk87``'s dense output evaluates the generator three more times
    in each step it is asked inside). A terminal event cuts the solution, but the
    compiled loop has already run to ``t1``.

    A generator or step that produces NaN or inf ends the solution before that step
    (``success=False``, the time in ``message``), as on the NumPy path; ``args``, if
    given, is passed to the generator as ``generator(t, y, args)``.
    """
    jnp = _jax().numpy
    if not callable(generator):
        raise TypeError(f"generator must be callable as generator(t, y); got {generator!r}")
    t0, t1 = _check_span(t_span)
    action, method, coords = _setup(action, method, coordinates)
    y0_np = np.array(y0, dtype=float)
    kind = action.check_point(y0_np, tol) if check else action.point_kind(y0_np)
    y0 = _float_array(y0)
    has_args = args is not None
    adaptive = h is None
    if adaptive and not _fsal(method):
        from .solve import _adaptive_names
        raise ValueError(f"method {method.name!r} has no error estimate: give a step size h, or "
                         f"choose an adaptive method ({_adaptive_names()})")
    dense = needs_dense(dense_output, t_eval, events)
    if dense:  # checks t_eval, the events and the method's continuous extension first
        record, tracker = recorder(method, y0_np, t0, t1, dense_output, t_eval, events)
        interpolation = System(generator if not has_args else lambda t, y: generator(t, y, args),
                               action, coords, kind=kind)
    if t0 == t1:
        if dense:
            return _on_jax(record.solution(interpolation, method, True, 0,
                                           "t0 == t1: nothing to do", tracker, 0))
        return Solution(jnp.asarray([t0]), y0[None], 0, True, 0, "t0 == t1: nothing to do",
                        method.name)
    per_step = _cached(_fevals_counter, generator, method, action, coords, kind, has_args,
                       y0.shape)(y0, args)
    if adaptive:
        t, ys, stats, nfev, n_rejected, failure = _solve_adaptive(
            generator, y0, t0, t1, method, action, coords, kind, args, rtol, atol, first_step,
            max_step, max_steps, buffer, per_step, dense)
    else:
        h = _check_step(h)
        t = step_times(t0, t1, h)
        run = _cached(_compiled_march, generator, method, action, coords, kind, has_args,
                      int(unroll), True, dense)
        out = run(y0, jnp.asarray(t), args)
        states, stats = out if dense else (out, None)
        ys = jnp.concatenate([y0[None], states])
        t, n_rejected, failure = jnp.asarray(t), 0, None
        nfev = per_step * (len(t) - 1) + (1 if _fsal(method) else 0)
    t, ys, failure = _cut_at_nonfinite(t, ys, failure)
    if dense:
        return _dense_solution(interpolation, method, t, ys, stats, nfev, n_rejected, failure,
                               record, tracker)
    if failure is None:
        return Solution(t, ys, nfev, True, 0, "reached the end of the interval", method.name,
                        n_steps=len(t) - 1, n_rejected=n_rejected)
    return Solution(t, ys, nfev, False, -1, f"step failed: {failure}", method.name,
                    n_steps=len(t) - 1, n_rejected=n_rejected)


def _cut_at_nonfinite(t, ys, failure):
    """``(t, ys, failure)`` cut before the first non-finite state, if any, and why."""
    jnp = _jax().numpy
    finite = np.asarray(jnp.isfinite(ys.reshape(ys.shape[0], -1)).all(axis=1))
    if failure is None and not finite.all():
        k = int(np.argmin(finite))  # first non-finite state: the step from t[k-1] failed
        failure = (f"the state became NaN or inf in the step from t = {float(t[k - 1])!r} to "
                   f"{float(t[k])!r} (the generator returned NaN or inf, or the step is too "
                   "large for the group's coordinate map)")
        t, ys = t[:k], ys[:k]
    return t, ys, failure


def _dense_solution(system, method, t, ys, stats, nfev, n_rejected, failure, record, tracker):
    """The compiled steps through the NumPy driver's recorder (dense output, ``t_eval``,
    events); ``system`` is a NumPy :class:`~lieflow.methods.System` of the generator."""
    tree_map = _jax().tree_util.tree_map
    t, ys, stats = np.asarray(t), np.asarray(ys), tree_map(np.asarray, stats)

    def steps():
        for k in range(len(t) - 1):
            yield t[k], ys[k], t[k + 1], ys[k + 1], tree_map(lambda a: a[k], stats)
        if failure is not None:
            raise StepFailure(failure)

    status, message = record_steps(steps(), system, method, record, tracker)
    sol = record.solution(system, method, status >= 0, status, message, tracker, n_rejected)
    sol.nfev = nfev + system.nfev  # rkmk87's dense output evaluates the generator too
    return _on_jax(sol)


def _on_jax(sol):
    """``sol`` with ``t`` and ``y`` as JAX arrays, as the compiled path returns them."""
    jnp = _jax().numpy
    sol.t, sol.y = jnp.asarray(sol.t), jnp.asarray(sol.y)
    return sol


# --- adaptive steps --------------------------------------------------------------


#: status codes inside the adaptive loop
_RUNNING, _MAX_STEPS, _UNDERFLOW, _NONFINITE = 0, 1, 2, 3


def _compiled_adaptive(generator, method, action, coords, kind, has_args, buffer, keep_stats):
    """Jitted ``start`` (f0 and the first step) and ``advance`` (fill one buffer) functions;
    with ``keep_stats`` the buffer also holds each step's interpolation data."""
    jax = _jax()
    jnp, lax = jax.numpy, jax.lax
    k = method.error_order + 1

    def system_for(args):
        return JaxSystem(generator, action, coords, kind=kind, args=args if has_args else _NO_ARGS)

    def start(y0, t0, t1, rtol, atol, max_step, args):
        system = system_for(args)
        f0 = system.f(t0, y0)
        return f0, _initial_step(system, method, t0, y0, f0, t1, rtol, atol, max_step)

    def advance(carry, t1, rtol, atol, max_step, max_steps, args):
        system = system_for(args)
        direction = jnp.where(t1 >= carry["t"], 1.0, -1.0)
        T = jnp.zeros((buffer,), carry["t"].dtype)
        Y = jnp.zeros((buffer,) + carry["y"].shape, carry["y"].dtype)
        S = None
        if keep_stats:
            shapes = jax.eval_shape(lambda y, f: method.step(system, t1, y, t1, f)[2], carry["y"],
                                    carry["f0"])
            S = jax.tree_util.tree_map(lambda a: jnp.zeros((buffer,) + a.shape, a.dtype), shapes)

        def cond(state):
            c, _, _, _, count = state
            return (direction * (t1 - c["t"]) > 0) & (c["status"] == _RUNNING) & (count < buffer)

        def body(state):
            c, T, Y, S, count = state
            t, y, f0, h = c["t"], c["y"], c["f0"], c["h"]
            attempts = c["attempts"] + 1
            spacing = 10 * jnp.abs(jnp.nextafter(t, direction * jnp.inf) - t)
            t_new = t + direction * h
            t_new = jnp.where((direction * (t_new - t1) > 0) | (jnp.abs(t1 - t_new) < spacing),
                              t1, t_new)
            hs = t_new - t
            y_new, e, stats = method.step(system, t, y, hs, f0)
            f_new = stats["f_new"]
            finite = jnp.isfinite(y_new).all() & jnp.isfinite(f_new).all()
            err = method.error_norm(system, y, y_new, e, rtol, atol)
            err = jnp.where(finite, err, jnp.inf)
            status = jnp.where(attempts > max_steps, _MAX_STEPS,
                               jnp.where(h < spacing, _UNDERFLOW,
                                         jnp.where(finite, _RUNNING, _NONFINITE)))
            ok = status == _RUNNING
            accept = ok & (err <= 1.0)
            factor = _growth(err, c["err_prev"], k, c["just_rejected"])
            shrink = _shrink(jnp.where(jnp.isfinite(err) & (err > 0), err, 1.0), k)
            new = dict(
                t=jnp.where(accept, t_new, t),
                y=jnp.where(accept, y_new, y),
                f0=jnp.where(accept, f_new, f0),
                h=jnp.where(accept, jnp.minimum(jnp.abs(hs) * factor, max_step),
                            jnp.where(ok, jnp.abs(hs) * shrink, h)),
                err_prev=jnp.where(accept, jnp.maximum(err, 1e-4), c["err_prev"]),
                just_rejected=jnp.where(ok, ~accept, c["just_rejected"]),
                attempts=attempts,
                rejected=c["rejected"] + (ok & ~accept),
                status=status,
                fail_t=jnp.where(ok, c["fail_t"], t),
                fail_h=jnp.where(ok, c["fail_h"], jnp.where(status == _NONFINITE, hs, h)),
            )
            if keep_stats:
                S = jax.tree_util.tree_map(lambda b, v: b.at[count].set(v), S, stats)
            # the slot is overwritten until a step is accepted into it
            return new, T.at[count].set(t_new), Y.at[count].set(y_new), S, count + accept

        return lax.while_loop(cond, body, (carry, T, Y, S, jnp.asarray(0)))

    return jit(start), jit(advance)


def _solve_adaptive(generator, y0, t0, t1, method, action, coords, kind, args, rtol, atol,
                    first_step, max_step, max_steps, buffer, per_step, keep_stats):
    """The accepted steps ``(t, ys, stats, nfev, n_rejected, failure)``: ``stats`` (with
    ``keep_stats``, else None) has one entry per step along each leaf's first axis;
    ``failure`` says why the steps ended early, or is None."""
    jax = _jax()
    jnp = jax.numpy
    rtol, atol = _check_positive(rtol, "rtol"), _check_positive(atol, "atol")
    max_step = _check_positive(max_step, "max_step")
    if first_step is not None:
        first_step = _check_step(first_step)
    buffer = int(buffer)
    start, advance = _cached(_compiled_adaptive, generator, method, action, coords, kind,
                             args is not None, buffer, bool(keep_stats))
    f0, h = start(y0, t0, t1, rtol, atol, max_step, args)
    if first_step is not None:
        h = jnp.asarray(first_step, dtype=h.dtype)
    h = jnp.minimum(jnp.minimum(h, max_step), abs(t1 - t0))
    carry = dict(t=jnp.asarray(t0, dtype=float), y=y0, f0=f0, h=h, err_prev=jnp.asarray(1e-4),
                 just_rejected=jnp.asarray(False), attempts=jnp.asarray(0),
                 rejected=jnp.asarray(0), status=jnp.asarray(_RUNNING),
                 fail_t=jnp.asarray(t0, dtype=float), fail_h=jnp.asarray(0.0))
    ts, ys, stats = [jnp.asarray([t0])], [y0[None]], []
    direction = 1.0 if t1 >= t0 else -1.0
    while True:
        carry, T, Y, S, count = advance(carry, t1, rtol, atol, max_step, max_steps, args)
        count = int(count)
        ts.append(T[:count])
        ys.append(Y[:count])
        if keep_stats:
            stats.append(jax.tree_util.tree_map(lambda a: a[:count], S))
        status, t_now = int(carry["status"]), float(carry["t"])
        if status != _RUNNING or not direction * (t1 - t_now) > 0:
            break
    attempts = int(carry["attempts"])
    # f0 and (without first_step) the initial-step probe, then each attempt
    nfev = (1 if first_step is not None else 2) + per_step * attempts
    failure = None
    if status == _MAX_STEPS:
        failure = f"max_steps = {max_steps} reached at t = {float(carry['fail_t'])!r}"
        nfev -= per_step  # the attempt over the limit was not taken
    elif status == _UNDERFLOW:
        failure = (f"step size {float(carry['fail_h']):.3g} fell below the spacing of floats at "
                   f"t = {float(carry['fail_t'])!r}")
        nfev -= per_step
    elif status == _NONFINITE:
        tf, hf = float(carry["fail_t"]), float(carry["fail_h"])
        failure = (f"the state became NaN or inf in the step from t = {tf!r} to {tf + hf!r} (the "
                   "generator returned NaN or inf, or the step is too large for the group's "
                   "coordinate map)")
    if keep_stats:
        stats = jax.tree_util.tree_map(lambda *parts: jnp.concatenate(parts), *stats)
    return (jnp.concatenate(ts), jnp.concatenate(ys), stats if keep_stats else None, nfev,
            int(carry["rejected"]), failure)
