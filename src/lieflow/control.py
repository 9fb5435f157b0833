"""Adaptive step-size control: the options, the starting step, and one state machine.

The controller is Hairer, Norsett & Wanner's (Solving ODEs I, II.4) with Gustafsson's
PI form. Its accept/reject logic is written once, as two pure functions on an array
namespace ``ops``:

* :func:`trial` decides the next attempt from the state: the step to try (clamped to
  land on ``t1``, and stretched to ``t1`` when a sliver below the float spacing would be
  left) and whether it may be made at all (``max_steps``, float spacing);
* :func:`settle` takes the attempt's result (new point, its error norm, whether it is
  finite) and returns the next state and whether the step was accepted.

The NumPy driver calls them with :data:`SCALAR` (Python floats: a select is an ``if``),
the compiled loop with ``jax.numpy`` inside a ``lax.while_loop``; so both paths make the
same decisions in the same order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

from ._backend import namespace
from .outcomes import Outcome
from .validation import check_count, check_positive, check_step

#: Safety factor, bounds on the step-size change per step, and the PI exponents times
#: ``k = error order + 1``.
SAFETY, MIN_FACTOR, MAX_FACTOR = 0.9, 0.2, 5.0
PI_ALPHA, PI_BETA = 0.7, 0.4
#: The PI memory before the first accepted step (a neutral value) and its floor.
ERR_FLOOR = 1e-4
#: Attempts closer to ``t1`` than this many float spacings are stretched to ``t1``, and a
#: step below it has underflowed.
SPACINGS = 10


@dataclass(frozen=True)
class StepControl:
    """The adaptive solvers' options, validated once (:meth:`checked`).

    Attributes
    ----------
    rtol, atol : float
        Relative and absolute tolerance of the local error (SciPy's meaning, applied to
        the entries of the state).
    first_step : float or None
        Initial step; None: Hairer's heuristic (:func:`initial_step`).
    max_step : float
        Bound on the step size.
    max_steps : int
        Attempted steps (accepted and rejected) after which the solve fails.
    """

    rtol: float = 1e-6
    atol: float = 1e-9
    first_step: float | None = None
    max_step: float = math.inf
    max_steps: int = 1_000_000

    @classmethod
    def checked(cls, **given) -> "StepControl":
        """The options ``given`` (the others at their defaults), each checked: positive
        numbers, ``max_steps`` a positive int."""
        c = cls(**given)
        return cls(rtol=check_positive(c.rtol, "rtol"), atol=check_positive(c.atol, "atol"),
                   first_step=None if c.first_step is None else check_step(c.first_step,
                                                                           "first_step"),
                   max_step=check_positive(c.max_step, "max_step"),
                   max_steps=check_count(c.max_steps, "max_steps"))


class _ScalarOps:
    """The few array functions the controller uses, on Python floats."""

    inf = math.inf
    abs = staticmethod(abs)
    minimum = staticmethod(min)
    maximum = staticmethod(max)
    nextafter = staticmethod(math.nextafter)
    isfinite = staticmethod(math.isfinite)

    @staticmethod
    def where(condition, a, b):
        return a if condition else b

    @staticmethod
    def logical_not(x):
        return not x

    def __repr__(self):
        return "lieflow.control.SCALAR"


#: The controller's namespace on the NumPy path: selects are ``if``s, numbers floats.
SCALAR = _ScalarOps()


def ops_for(*values):
    """:data:`SCALAR` for Python or NumPy numbers, ``jax.numpy`` when any value is JAX's."""
    xp = namespace(*values)
    return SCALAR if xp.__name__ == "numpy" else xp


def growth(err, err_prev, k, just_rejected, ops=None):
    """Step-size factor after an accepted step with error norm ``err``: PI control with
    exponents over ``k = error order + 1``, bounded to ``[MIN_FACTOR, MAX_FACTOR]``, and
    no growth right after a rejection."""
    ops = ops_for(err, err_prev) if ops is None else ops
    factor = SAFETY * ops.maximum(err, 1e-10) ** (-PI_ALPHA / k) * err_prev ** (PI_BETA / k)
    factor = ops.minimum(MAX_FACTOR, ops.maximum(MIN_FACTOR, factor))
    return ops.where(just_rejected, ops.minimum(1.0, factor), factor)


def shrink(err, k, ops=None):
    """Step-size factor after a rejected step with error norm ``err > 1``."""
    ops = ops_for(err) if ops is None else ops
    return ops.maximum(MIN_FACTOR, SAFETY * err ** (-1.0 / k))


def initial_step(system, method, t0, y0, f0, t1, rtol, atol, max_step):
    """Hairer's starting step (Solving ODEs I, II.4), measured on the state's entries.

    One more generator evaluation, at a probe point ``move(h0 f0, y0)``; NumPy or JAX.
    """
    xp = namespace(y0, f0)
    velocity = system.velocity
    scale = atol + xp.abs(y0) * rtol
    d0 = xp.sqrt(xp.mean((y0 / scale) ** 2))
    v0 = velocity(f0, y0)
    d1 = xp.sqrt(xp.mean((v0 / scale) ** 2))
    h0 = xp.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6, 0.01 * d0 / xp.where(d1 == 0.0, 1.0, d1))
    h0 = xp.minimum(xp.minimum(h0, abs(t1 - t0)), max_step)[()]
    direction = xp.where(t1 >= t0, 1.0, -1.0)[()]
    y1 = system.move(direction * h0 * f0, y0)
    f1 = system.f(t0 + direction * h0, y1)
    d2 = xp.sqrt(xp.mean(((velocity(f1, y1) - v0) / scale) ** 2)) / h0
    p = method.error_order + 1
    big = xp.maximum(d1, d2)
    flat = big <= 1e-15
    h1 = xp.where(flat, xp.maximum(1e-6, h0 * 1e-3), (0.01 / xp.where(flat, 1.0, big)) ** (1.0 / p))
    h = xp.minimum(xp.minimum(100 * h0, h1), max_step)
    return xp.where(xp.isfinite(d2), h, h0)[()]  # a non-finite probe: keep h0


class ControllerState(NamedTuple):
    """The adaptive loop's state between attempts (a pytree under JAX).

    ``f0`` is the generator at ``(t, y)`` (first same as last); ``err_prev`` the PI
    memory; ``outcome`` an :class:`~lieflow.outcomes.Outcome` code, ``RUNNING`` until the
    loop must stop; ``fail_t``, ``fail_h`` the time and step of a failure.
    """

    t: Any
    y: Any
    f0: Any
    h: Any
    err_prev: Any
    just_rejected: Any
    attempts: Any
    rejected: Any
    outcome: Any
    fail_t: Any
    fail_h: Any


def start(t0, y0, f0, h, t1, control: StepControl, ops=SCALAR) -> ControllerState:
    """The state before the first attempt: ``h`` (from :func:`initial_step`, or
    ``control.first_step``) bounded by ``max_step`` and the interval. The counters are
    Python numbers (the compiled loop makes them arrays)."""
    if control.first_step is not None:
        h = control.first_step
    h = ops.minimum(ops.minimum(h, control.max_step), abs(t1 - t0))
    return ControllerState(t=t0, y=y0, f0=f0, h=h, err_prev=ERR_FLOOR, just_rejected=False,
                           attempts=0, rejected=0, outcome=int(Outcome.RUNNING), fail_t=t0,
                           fail_h=0.0)


def trial(state: ControllerState, t1, direction, max_steps, ops=SCALAR):
    """The next attempt: ``(t_new, h_signed, outcome)``.

    ``t_new`` is clamped to ``t1``, and stretched to it when less than :data:`SPACINGS`
    float spacings would remain; ``outcome`` is ``MAX_STEPS`` when this attempt is over
    ``max_steps``, ``STEP_UNDERFLOW`` when the step is below the float spacing at ``t``,
    else ``RUNNING`` (the attempt may be made).
    """
    t, h = state.t, state.h
    spacing = SPACINGS * ops.abs(ops.nextafter(t, direction * ops.inf) - t)
    t_new = t + direction * h
    t_new = ops.where((direction * (t_new - t1) > 0) | (ops.abs(t1 - t_new) < spacing), t1, t_new)
    outcome = ops.where(state.attempts + 1 > max_steps, int(Outcome.MAX_STEPS),
                        ops.where(h < spacing, int(Outcome.STEP_UNDERFLOW), int(Outcome.RUNNING)))
    return t_new, t_new - t, outcome


def settle(state: ControllerState, t_new, hs, y_new, f_new, err, finite, outcome, k, max_step,
           ops=SCALAR):
    """The state after an attempt from :func:`trial`, and whether it was accepted.

    ``err`` is the attempt's error norm (accepted when ``<= 1``), ``finite`` whether its
    point and generator value are finite (if not, the outcome becomes
    ``STATE_NONFINITE``); a stopped attempt (``outcome`` not ``RUNNING``) changes only the
    outcome and the failure's time and step.
    """
    running = int(Outcome.RUNNING)
    outcome = ops.where(outcome == running,
                        ops.where(finite, running, int(Outcome.STATE_NONFINITE)), outcome)
    ok = outcome == running
    err = ops.where(finite, err, ops.inf)
    accept = ok & (err <= 1.0)
    rejected = ok & ops.logical_not(accept)
    h_accept = ops.minimum(ops.abs(hs) * growth(err, state.err_prev, k, state.just_rejected, ops),
                           max_step)
    h_reject = ops.abs(hs) * shrink(ops.where(ops.isfinite(err) & (err > 0), err, 1.0), k, ops)
    failed_h = ops.where(outcome == int(Outcome.STATE_NONFINITE), hs, state.h)
    new = ControllerState(
        t=ops.where(accept, t_new, state.t),
        y=ops.where(accept, y_new, state.y),
        f0=ops.where(accept, f_new, state.f0),
        h=ops.where(accept, h_accept, ops.where(ok, h_reject, state.h)),
        err_prev=ops.where(accept, ops.maximum(err, ERR_FLOOR), state.err_prev),
        just_rejected=ops.where(ok, rejected, state.just_rejected),
        attempts=state.attempts + 1,
        rejected=state.rejected + rejected,
        outcome=outcome,
        fail_t=ops.where(ok, state.fail_t, state.t),
        fail_h=ops.where(ok, state.fail_h, failed_h))
    return new, accept
