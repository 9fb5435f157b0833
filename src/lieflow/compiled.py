"""The compiled drivers (extra ``lieflow[jax]``): every method under ``jax.jit``, ``vmap``, ``grad``.

There is no second copy of the mathematics here, nor of the driver's rules. The group
kernels pick ``jax.numpy`` from their inputs and the methods' ``step`` functions are
plain arithmetic over a :class:`~lieflow.methods.System`; the arguments were checked
by :func:`lieflow.problem.define`, the adaptive steps are decided by
:mod:`lieflow.control`'s state machine, and dense output, ``t_eval`` and events are
:class:`lieflow.recorder.Recorder`'s. This module only supplies the loops:

* :func:`integrate`, the pure functional form (final state only; a ``lax.scan`` over
  the fixed steps), usable inside the user's own ``jit``, ``vmap`` and ``grad``;
* :func:`solve_compiled`, what ``lf.solve(..., backend="jax")`` runs: fixed steps as one
  ``lax.scan`` that collects the states, adaptive steps as a ``lax.while_loop`` over a
  bounded buffer (called again until ``t1``).

JAX itself, its precision and compiler options are :mod:`lieflow.jax_runtime`'s. The
generator must be traceable: use ``jax.numpy`` (``jnp.sin``, ``jnp.stack``) instead of
``numpy``, and ``jnp.where`` / ``lax.cond`` instead of Python ``if`` on values. A
generator that is not gets a :class:`TypeError` saying so.
"""

from __future__ import annotations

import warnings

from typing import Any, NamedTuple

import numpy as np

from . import control
from . import jax_runtime as rt
from .grid import equal_steps, step_times
from .groups import coefficients
from .methods import RKMK
from .outcomes import Outcome
from .problem import bind
from .recorder import Recorder, StepFailure, locate_nonfinite
from .result import Solution
from .validation import check_callable, check_count, traced


class March(NamedTuple):
    """What a compiled march returns: the final state, and, when asked, the states after
    each step (``(n, *point_shape)``) and each step's interpolation data (leading axis
    ``n`` on every leaf); None where not asked. With ``collect``, ``states`` starts with
    the initial state (``(n + 1, *point_shape)``) and ``finite`` says whether each of
    them is finite (``(n + 1,)``)."""

    final: Any
    states: Any = None
    data: Any = None
    finite: Any = None


def march(system, method, y0, t, unroll=1, collect=False, keep_data=False) -> March:
    """Fixed steps of ``method`` over the grid ``t`` (``(n+1,)``) as one ``lax.scan``.

    With ``collect`` the initial state is put first and each state's finiteness computed
    here, inside the caller's compiled function: done eagerly on the result, each of
    these operations would be compiled anew for every number of steps (4 kernels, about
    0.1-0.2 s, JAX 0.10).
    """
    jax = rt.load()
    lax, jnp = jax.lax, jax.numpy
    f0 = system.f(t[0], y0) if method.fsal else None

    def body(carry, th):
        y, f = carry
        r = method.step(system, th[0], y, th[1], f)
        return (r.y, r.f_new), (r.y if collect else None, r.data if keep_data else None)

    (y, _), (ys, data) = lax.scan(body, (y0, f0), (t[:-1], t[1:] - t[:-1]), unroll=unroll)
    if not collect:
        return March(y, None, data)
    states = jnp.concatenate([y0[None], ys])
    return March(y, states, data, jnp.isfinite(states.reshape(states.shape[0], -1)).all(axis=1))


def compiled_march(generator, method, action, coords, kind, unroll, collect, keep_data=False,
                   series=False):
    """A jitted ``(y0, t, args) -> March``; only the solver's (``collect``) is always called
    outside a trace, so only it gets the CPU compiler options. ``series``: traced under
    :func:`lieflow.groups.coefficients.series_only` (for :func:`lieflow.jax_runtime.speculate`)."""

    def run(y0, t, args):
        with coefficients.series_only(series):
            system = rt.JaxSystem(generator, action, coords, kind=kind, args=args)
            return march(system, method, y0, t, unroll, collect, keep_data)

    return rt.jit(run, top_level=collect)


def integrate(generator, y0, t0, t1, n_steps, method="rkmk4", action=None, coordinates="exp",
              args=None, unroll=1):
    """The state at ``t1`` after ``n_steps`` equal steps of ``method`` from ``y0`` at ``t0``.

    Pure and traceable: use it inside ``jax.jit``, ``jax.vmap`` and ``jax.grad`` (with
    respect to ``y0``, ``t0``, ``t1`` and ``args``). Called outside a trace it compiles
    once per generator, method, action, point shape and ``n_steps``, and reuses that; an
    RKMK method then runs lieflow's series-only kernels first
    (:func:`lieflow.jax_runtime.speculate`), and the call waits for its result.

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
    action, method, coords = bind(action, method, coordinates)
    n_steps = check_count(n_steps, "n_steps (a Python int: it fixes the loop length)")
    check_callable(generator, "generator", "generator(t, y)")
    y0 = rt.float_array(y0)
    t = equal_steps(t0, t1, n_steps, rt.load().numpy)
    key = (generator, method, action, coords, action.point_kind(y0), check_count(unroll, "unroll"),
           False, False)
    if traced(y0, t0, t1, args):  # inside the user's jit, vmap or grad: the full kernels
        return rt.cached(compiled_march, *key)(y0, t, args).final
    # called as it is: the series-only kernels first (lieflow.jax_runtime.speculate)
    return rt.speculate(compiled_march, key, lambda run: run(y0, t, args),
                        lambda out: bool(rt.load().numpy.isfinite(out.final).all()),
                        speculates(method)).final


class Steps(NamedTuple):
    """The accepted steps of a compiled solve, before recording: times ``(K,)``, states
    ``(K, *point_shape)`` (the first is ``y0``), interpolation data per step (or None),
    evaluations, rejections, and the :class:`~lieflow.recorder.StepFailure` that ended
    them early (or None)."""

    t: Any
    y: Any
    data: Any
    nfev: int
    rejected: int
    failure: StepFailure | None


#: The smallest ``rtol``, in ulps of the state's float type, that the compiled path takes
#: without a warning: in float32 (JAX's x64 off) 9.5e-7, so the default 1e-6 passes and
#: 1e-10 (whose steps were 17 times as many for a larger error, Example 23) does not.
RTOL_ULPS = 8


def solve_compiled(problem, unroll=1, buffer=1024) -> Solution:
    """:func:`lieflow.solve` of ``problem`` (an :class:`~lieflow.problem.InitialValueProblem`)
    on the compiled path.

    ``sol.t`` and ``sol.y`` are JAX arrays (time first). Compilation is cached per
    generator, method, action and shapes: the second solve of the same problem (any
    ``y0``, ``t_span``, ``h`` giving the same number of steps, tolerances) runs without
    recompiling. Dense output, ``t_eval`` and events: the compiled loop keeps each step's
    interpolation data and the steps are then handed to the NumPy recorder, so
    ``sol.sol`` takes and returns NumPy arrays and the generator and event functions are
    called there with NumPy arrays (which ``jax.numpy`` accepts). A terminal event cuts
    the solution, but the compiled loop has already run to ``t1``. A step that produces
    NaN or inf ends the solution before it; the failure is replayed on NumPy to name the
    time, so the message is the NumPy path's.
    """
    y0 = rt.float_array(problem.y0)
    if problem.t0 == problem.t1:
        return Recorder(problem, problem.system()).solution(Outcome.NOTHING_TO_DO, {}, 0,
                                                            asarray=rt.device_array)
    if problem.adaptive:
        floor = RTOL_ULPS * float(rt.load().numpy.finfo(y0.dtype).eps)
        if problem.control.rtol < floor:  # as SciPy warns of an rtol below 100 eps
            warnings.warn(f"rtol = {problem.control.rtol:g} is below what {y0.dtype} resolves "
                          f"({RTOL_ULPS} ulps: {floor:.1e}); the steps shrink without gaining "
                          "accuracy" + rt.precision_note(y0), stacklevel=3)
        steps = adaptive_steps(problem, y0, int(buffer))
    else:
        steps = _cut_at_nonfinite(problem, *fixed_steps(problem, y0, int(unroll)))
    outcome, facts = (Outcome.COMPLETED, {}) if steps.failure is None else \
        (steps.failure.outcome, steps.failure.facts)
    if problem.needs_dense:
        return _recorded(problem, steps)
    return Solution(t=steps.t, y=steps.y, nfev=steps.nfev, outcome=outcome,
                    message=outcome.message(**facts) + rt.precision_note(steps.y),
                    method=problem.method.name,
                    n_steps=len(steps.t) - 1, n_rejected=steps.rejected)


def speculates(method) -> bool:
    """Whether fixed steps of ``method`` run lieflow's series-only kernels first
    (:func:`lieflow.jax_runtime.speculate`): RKMK methods, each of whose stage values is
    ``dexpinv`` of its stage's own increment, so that an angle beyond the series makes a
    NaN in it (and not only in the stage point, which a generator may drop: a
    ``jnp.where`` on the state). Crouch-Grossman, commutator-free and
    ``rkmk4_opt`` use their generator values as they come, and run the full kernels."""
    return isinstance(method, RKMK)


def fixed_steps(problem, y0, unroll):
    """The fixed steps of ``problem`` from the JAX point ``y0``, as one compiled scan:
    the :class:`Steps` and whether each state is finite (a NumPy ``(K,)``)."""
    method = problem.method
    t = rt.device_array(step_times(problem.t0, problem.t1, problem.h))
    # the series-only kernels first: the same numbers when every angle is small
    out = rt.speculate(compiled_march, (problem.generator, method, problem.action,
                                        problem.coordinates, problem.kind, unroll, True,
                                        problem.needs_dense),
                       lambda run: run(y0, t, problem.args), lambda out: bool(out.finite.all()),
                       speculates(method))
    nfev = method.fevals * (len(t) - 1) + int(method.fsal)
    return Steps(t, out.states, out.data, nfev, 0, None), np.asarray(out.finite)


def _cut_at_nonfinite(problem, steps: Steps, finite) -> Steps:
    """``steps`` cut before the first non-finite state (``finite``: per state), with the
    replayed failure."""
    if finite.all():
        return steps
    k = int(np.argmin(finite))  # the step from t[k-1] failed
    t, y = np.asarray(steps.t), np.asarray(steps.y)
    failure = locate_nonfinite(problem.method, problem.system(), t[k - 1], y[k - 1],
                               t[k] - t[k - 1])
    return steps._replace(t=steps.t[:k], y=steps.y[:k], failure=failure)


def _recorded(problem, steps: Steps) -> Solution:
    """The compiled ``steps`` through the NumPy :class:`~lieflow.recorder.Recorder`."""
    jax = rt.load()
    tree_map = jax.tree_util.tree_map
    t, ys, data = np.asarray(steps.t), np.asarray(steps.y), tree_map(np.asarray, steps.data)
    record = Recorder(problem, problem.system())

    def accepted():
        for k in range(len(t) - 1):
            yield t[k], ys[k], t[k + 1], ys[k + 1], tree_map(lambda a: a[k], data)
        if steps.failure is not None:
            raise steps.failure

    outcome, facts = record.run(accepted())
    # rkmk87's dense output evaluates the generator too, in record.system
    return record.solution(outcome, facts, steps.nfev + record.system.nfev, steps.rejected,
                           asarray=rt.device_array, note=rt.precision_note(steps.y))


# --- adaptive steps --------------------------------------------------------------


def compiled_adaptive(generator, method, action, coords, kind, buffer, keep_data):
    """Jitted ``start`` (f0 and the first step) and ``advance`` (fill one buffer of
    accepted steps by :mod:`lieflow.control`'s state machine); with ``keep_data`` the
    buffer also holds each step's interpolation data."""
    jax = rt.load()
    jnp, lax = jax.numpy, jax.lax
    k = method.error_order + 1

    def start(y0, t0, t1, rtol, atol, max_step, args):
        system = rt.JaxSystem(generator, action, coords, kind=kind, args=args)
        f0 = system.f(t0, y0)
        return f0, control.initial_step(system, method, t0, y0, f0, t1, rtol, atol, max_step)

    def attempt(system, state, t1, direction, rtol, atol, max_step, max_steps):
        t_new, hs, outcome = control.trial(state, t1, direction, max_steps, jnp)
        r = method.step(system, state.t, state.y, hs, state.f0)
        finite = jnp.isfinite(r.y).all() & jnp.isfinite(r.f_new).all()
        err = method.error_norm(system, state.y, r.y, r.error, rtol, atol)
        new, accept = control.settle(state, t_new, hs, r.y, r.f_new, err, finite, outcome, k,
                                     max_step, jnp)
        return new, accept, (t_new, r.y, r.data if keep_data else None)

    def advance(state, t1, rtol, atol, max_step, max_steps, args):
        system = rt.JaxSystem(generator, action, coords, kind=kind, args=args)
        direction = jnp.where(t1 >= state.t, 1.0, -1.0)
        shapes = jax.eval_shape(lambda s: attempt(system, s, t1, direction, rtol, atol,
                                                  max_step, max_steps)[2], state)
        slots = jax.tree_util.tree_map(lambda a: jnp.zeros((buffer,) + a.shape, a.dtype), shapes)

        def cond(loop):
            s, _, count = loop
            return (direction * (t1 - s.t) > 0) & (s.outcome == int(Outcome.RUNNING)) & (count < buffer)

        def body(loop):
            s, slots, count = loop
            new, accept, out = attempt(system, s, t1, direction, rtol, atol, max_step, max_steps)
            new = strong(new)  # the carry's types exactly: one compile for every call
            # the slot is overwritten until a step is accepted into it
            slots = jax.tree_util.tree_map(lambda b, v: b.at[count].set(v), slots, out)
            return new, slots, count + accept

        return lax.while_loop(cond, body, (state, slots, jnp.asarray(0)))

    return rt.jit(start), rt.jit(advance)


def strong(tree):
    """``tree``'s leaves as arrays of their own dtype, not weakly typed. The controller
    mixes Python numbers into its selects, which JAX types weakly; a carry that came back
    weakly typed where it went in strongly (or the reverse) would compile the loop again
    on the next call (jit keys on weak types)."""
    jnp = rt.load().numpy
    return rt.load().tree_util.tree_map(lambda x: jnp.asarray(x, dtype=jnp.asarray(x).dtype), tree)


def adaptive_steps(problem, y0, buffer) -> Steps:
    """The accepted adaptive steps of ``problem`` from the JAX point ``y0``."""
    jax = rt.load()
    jnp, c, method = jax.numpy, problem.control, problem.method
    start, advance = rt.cached(compiled_adaptive, problem.generator, method, problem.action,
                               problem.coordinates, problem.kind, buffer, problem.needs_dense)
    t0 = jnp.asarray(problem.t0, dtype=float)
    f0, h = start(y0, t0, problem.t1, c.rtol, c.atol, c.max_step, problem.args)
    state = strong(control.start(t0, y0, f0, h, problem.t1, c, jnp))
    # the filled buffers are cut and joined on the host: eager slices and concatenations
    # of JAX arrays would compile a kernel for every new step count
    host = jax.tree_util.tree_map
    parts = [(np.asarray(t0)[None], np.asarray(y0)[None], None)]
    while True:
        state, slots, count = advance(state, problem.t1, c.rtol, c.atol, c.max_step,
                                      c.max_steps, problem.args)
        count = int(count)
        parts.append(host(lambda a: np.asarray(a)[:count], slots))
        if int(state.outcome) != Outcome.RUNNING or not problem.direction * (
                problem.t1 - float(state.t)) > 0:
            break
    t, ys = (rt.device_array(np.concatenate([p[i] for p in parts])) for i in (0, 1))
    data = host(lambda *d: np.concatenate(d), *[p[2] for p in parts[1:]]) \
        if problem.needs_dense else None
    failure = _adaptive_failure(problem, state)
    # f0 and (without first_step) the initial-step probe, then each attempt made
    attempts = int(state.attempts) - (failure is not None and failure.outcome in (
        Outcome.MAX_STEPS, Outcome.STEP_UNDERFLOW))
    nfev = (1 if c.first_step is not None else 2) + method.fevals * attempts
    return Steps(t, ys, data, nfev, int(state.rejected), failure)


def _adaptive_failure(problem, state) -> StepFailure | None:
    """Why the compiled adaptive loop stopped early (None: it reached ``t1``); a
    non-finite step is replayed on NumPy to name the time."""
    outcome = Outcome(int(state.outcome))
    if outcome == Outcome.RUNNING:
        return None
    t, h = float(state.fail_t), float(state.fail_h)
    if outcome == Outcome.STATE_NONFINITE:
        return locate_nonfinite(problem.method, problem.system(), t, np.asarray(state.y), h)
    return StepFailure(outcome, t=t, h=h, max_steps=problem.control.max_steps)
