"""The NumPy driver (layer 5): :func:`solve` walks the steps in a Python loop.

``solve`` checks its arguments once (:func:`lieflow.problem.define`), then runs the
steps here, or, with ``backend="jax"``, hands the same problem to the compiled driver
(:mod:`lieflow.compiled`, imported on that first call). Fixed steps follow the grid of
:mod:`lieflow.grid`; adaptive steps the state machine of :mod:`lieflow.control`; the
accepted steps go to the :class:`~lieflow.recorder.Recorder`, which builds the
:class:`~lieflow.result.Solution`.
"""

from __future__ import annotations

import math

import numpy as np

from . import control
from .grid import step_times
from .methods import GeneratorError
from .outcomes import Outcome
from .problem import define
from .recorder import Recorder, StepFailure, locate_nonfinite
from .result import Solution
from .validation import check_count, check_not_traced, resolve_backend


def solve(generator, y0, t_span, h=None, method="rkmk4", action=None, coordinates="exp",
          check=True, tol=None, rtol=None, atol=None, first_step=None, max_step=None,
          max_steps=None, dense_output=False, t_eval=None, events=None,
          backend=None, args=None, unroll=1, buffer=1024) -> Solution:
    """Integrate an ODE on a manifold by a Lie group method, with fixed or adaptive steps.

    Parameters
    ----------
    generator : callable
        ``generator(t, y) -> xi``, an algebra vector of shape ``(dim,)`` such that
        ``y' = hat(xi) y`` (left action), ``y hat(xi)`` (right) or ``[hat(xi), y]``
        (conjugation).
    y0 : array_like
        Initial point: a group element ``(n, n)`` or, for a left action, a vector ``(n,)``.
    t_span : (t0, t1)
        ``t1 < t0`` integrates backward; ``t0 == t1`` returns ``y0``.
    h : float, optional
        Fixed step size (positive; the last step is shortened to land on ``t1``). Leave
        it out for adaptive steps, which need an embedded method (``rkmk45``,
        ``rkmk23``, ``rkmk87``, ``cf43``).
    method : str or Method
        A name from :func:`lieflow.methods` or e.g. ``lf.RKMK(tableau)``.
    action : Action
        ``lf.LeftAction(G)``, ``lf.RightAction(G)`` or ``lf.ConjugationAction(G)``.
    coordinates : {"exp", "cayley"}
    check : bool
        Verify that ``y0`` lies on the group (to ``tol``) before starting. (``y0`` must
        be finite either way.)
    tol : float, optional
        Membership tolerance of ``y0``; default 1e-10, or 64 ulps of ``y0``'s float type
        when coarser (a float32 rotation passes at float32 round-off). ``G.project(y0)``
        gives the nearest element of a point slightly off the group.
    rtol, atol : float, optional
        Adaptive steps only (defaults 1e-6 and 1e-9; giving them with ``h`` is an error).
        Adaptive steps keep the local error, measured as the displacement
        ``velocity(e, y1)`` (``hat(e) y1`` for a left action) that the algebra error
        estimate ``e`` of the step causes at the new point, below
        ``atol + rtol * max(|y0|, |y1|)`` elementwise in the RMS norm (SciPy's rule
        applied to the entries of the state).
    first_step, max_step : float, optional
        Adaptive steps: initial step (default: Hairer's heuristic) and bound on the step
        size (default none).
    max_steps : int, optional
        Adaptive steps: failure (``success=False``) after this many attempted steps
        (default 10^6).
    dense_output : bool
        Attach ``sol.sol``, the continuous extension mapped through the action: an
        embedded pair's own, or, at fixed steps, the cubic Hermite extension of
        :class:`~lieflow.methods.base.HermiteDense` (one more generator evaluation per
        step; every method but the extrinsic ``rk4``).
    t_eval : array_like, optional
        Return the solution at exactly these times (within the span, sorted in the
        direction of integration), interpolated on the manifold.
    events : callable or list of callables, optional
        ``event(t, y) -> float``; zeros are located on the dense output to round-off.
        Attributes ``terminal`` (bool or count) and ``direction`` as in SciPy. As in
        SciPy, an event is seen where its sign differs at the two ends of a step, so two
        zeros inside one step go unseen: where a Lie method is exact (constant body
        rates, say) its error estimate vanishes and adaptive steps grow without bound, and
        ``max_step`` (at most the shortest time between zeros) keeps events from being
        stepped over.
    backend : {None, "numpy", "jax"}
        ``"jax"`` runs the compiled path (:mod:`lieflow.compiled`, extra
        ``lieflow[jax]``; the generator must be traceable); None picks it when ``y0``
        is a JAX array. ``sol.t`` and ``sol.y`` are then JAX arrays.
    args : object, optional
        Parameters of the generator, which is then called as ``generator(t, y, args)``
        (on the compiled path a pytree of arrays, traced: new values do not recompile).
    unroll : int
        JAX only: fixed steps per iteration of the compiled loop (``lax.scan``'s ``unroll``).
    buffer : int
        JAX only: accepted adaptive steps stored per call of the compiled loop, which is
        called again until ``t1`` (so ``max_steps`` is no memory bound).

    Returns
    -------
    Solution
        ``y[k]`` is the state at ``t[k]``. If the generator raises or returns NaN/inf,
        ``success`` is False, ``message`` names the time and the cause, and every
        accepted step before it is kept.
    """
    check_not_traced("lf.solve", y0, t_span, h, args)
    unroll, buffer = check_count(unroll, "unroll"), check_count(buffer, "buffer")
    problem = define(generator, y0, t_span, h, method, action, coordinates, check, tol, rtol,
                     atol, first_step, max_step, max_steps, dense_output, t_eval, events, args)
    if resolve_backend(backend, y0) == "jax":
        from .compiled import solve_compiled  # the one lazy edge: JAX is imported here
        return solve_compiled(problem, unroll=unroll, buffer=buffer)
    system = problem.system()
    record = Recorder(problem, system)
    if problem.t0 == problem.t1:
        return record.solution(Outcome.NOTHING_TO_DO, {}, 0)
    if problem.adaptive:
        steps = AdaptiveSteps(problem, system)
    else:
        steps = fixed_steps(problem, system)
    outcome, facts = record.run(steps)
    return record.solution(outcome, facts, system.nfev, getattr(steps, "rejected", 0))


#: Largest array whose finiteness :func:`all_finite` checks on Python floats.
SMALL_STATE = 64


def all_finite(x) -> bool:
    """True when every entry of the NumPy array ``x`` is finite.

    A small array (one point, ``x.size <= SMALL_STATE``) is checked on its entries as
    floats: ``math.isfinite`` over ``tolist()`` took 0.9 us where ``np.isfinite(x).all()``
    took 2.9 us in the same run (a 3x3 rotation, a busy machine); every adaptive step
    checks its point and its generator value.
    """
    if x.size <= SMALL_STATE:
        return all(map(math.isfinite, x.ravel().tolist()))
    return bool(np.isfinite(x).all())


def _guarded(fn):
    """Run one step attempt, turning a failing generator into :class:`StepFailure`."""
    try:
        return fn()
    except GeneratorError as err:
        raise StepFailure.of(err) from None


def fixed_steps(problem, system):
    """Yield the accepted steps ``(t_old, y_old, t_new, y_new, data)`` on the fixed grid;
    FSAL methods get the previous step's ``f_new`` as ``f0``."""
    t = step_times(problem.t0, problem.t1, problem.h)
    method, y, f0 = problem.method, problem.y0, None
    for k in range(len(t) - 1):
        hk = t[k + 1] - t[k]
        result = _guarded(lambda: method.step(system, t[k], y, hk, f0))
        if not all_finite(result.y):
            raise locate_nonfinite(method, system, t[k], y, hk)
        yield t[k], y, t[k + 1], result.y, result.data
        y, f0 = result.y, result.f_new


class AdaptiveSteps:
    """Iterator over the accepted adaptive steps of ``problem``; counts rejections.

    Each attempt is decided by :func:`lieflow.control.trial` and judged by
    :func:`lieflow.control.settle`, on Python floats.
    """

    def __init__(self, problem, system):
        self.problem, self.system = problem, system
        # one trajectory with steps of its own: no batch to agree with bit for bit, so the
        # stage sums may take BLAS's order (methods.base.StageSums, about 9% of a solve)
        system.batch_identical = False
        self.rejected = 0

    def _start(self):
        p, system, c = self.problem, self.system, self.problem.control
        f0 = _guarded(lambda: system.f(p.t0, p.y0))
        h = c.first_step if c.first_step is not None else _guarded(lambda: control.initial_step(
            system, p.method, p.t0, p.y0, f0, p.t1, c.rtol, c.atol, c.max_step))
        return control.start(p.t0, p.y0, f0, float(h), p.t1, c)

    def __iter__(self):
        p, system, c = self.problem, self.system, self.problem.control
        method, k = p.method, p.method.error_order + 1
        state = self._start()
        while p.direction * (p.t1 - state.t) > 0:
            t_new, hs, outcome = control.trial(state, p.t1, p.direction, c.max_steps)
            if outcome != Outcome.RUNNING:
                raise self._failure(state._replace(outcome=outcome))
            result = _guarded(lambda: method.step(system, state.t, state.y, hs, state.f0))
            finite = all_finite(result.y) and all_finite(result.f_new)
            err = method.error_norm(system, state.y, result.y, result.error, c.rtol, c.atol) \
                if finite else math.inf
            old = state
            state, accepted = control.settle(state, t_new, hs, result.y, result.f_new, err, finite,
                                             outcome, k, c.max_step)
            self.rejected = state.rejected
            if not finite:
                raise locate_nonfinite(method, system, old.t, old.y, hs)
            if accepted:
                yield old.t, old.y, t_new, result.y, result.data

    def _failure(self, state):
        """The :class:`StepFailure` of a stopped state (``max_steps`` or underflow)."""
        outcome = Outcome(state.outcome)
        facts = {"t": float(state.t), "h": float(state.h), "max_steps": self.problem.control.max_steps}
        return StepFailure(outcome, **facts)
