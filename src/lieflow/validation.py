"""Checks of the solvers' arguments, shared by every driver and backend.

Each check returns the value in the form the drivers use (floats, an array, a list) or
raises ``ValueError``/``TypeError`` with a message that says what is wrong and what to
do. Nothing here integrates.
"""

from __future__ import annotations

import math
import sys
import threading

import numpy as np

from ._backend import is_jax_array
from .actions import Action, as_action

#: The backends of :func:`lieflow.solve`, :func:`lieflow.solve_second_order` and
#: :func:`lieflow.solve_ensemble`.
BACKENDS = ("numpy", "jax")


#: Where each solver that runs its own compiled loop points a user who traces it.
TRACEABLE = {
    "lf.solve": "lf.integrate(generator, y0, t0, t1, n_steps, method=..., action=..., "
                "args=...), which returns the final state",
    "lf.solve_ensemble": "jax.vmap over lf.integrate(generator, y0, t0, t1, n_steps, ...), "
                         "which returns one trajectory's final state",
    "lf.solve_second_order": "lf.integrate_second_order(accel, g0, w0, t0, t1, n_steps, "
                             "group=..., method=...), which returns the final (g, w)",
    "lf.linearize": "jax.jacfwd of lf.integrate(generator, y0, t0, t1, n_steps, ...) for the "
                    "derivative of a final state",
}
TRACEABLE["lf.solve_second_order_ensemble"] = ("jax.vmap over "
                                               + TRACEABLE["lf.solve_second_order"])


_CALLER = threading.local()  # .who: the solver whose arguments were checked last


class TracedCallError(TypeError):
    """A solver called inside the user's ``jax.jit``, ``jax.grad`` or ``jax.vmap``."""


def traced_call_error(who=None) -> TracedCallError:
    """The ``TypeError`` for solver ``who`` (a key of :data:`TRACEABLE`; None: the solver
    that last called :func:`check_not_traced` in this thread) called inside the user's
    ``jax.jit``, ``jax.grad`` or ``jax.vmap``."""
    who = who or getattr(_CALLER, "who", "lf.solve")
    return TracedCallError(f"{who} runs its own compiled loop and returns its results on the "
                           f"host, so it cannot be called inside jax.jit, jax.grad or jax.vmap "
                           f"(nor with a generator that closes over their traced values): for a "
                           f"traceable, differentiable solve use {TRACEABLE[who]}")


def check_not_traced(who, *values):
    """:func:`traced_call_error` when any of ``values`` (or a leaf of a pytree among them) is
    a JAX tracer (JAX's own error would speak of compiler options). A generator that only
    closes over a tracer is caught where the compiled loop is called
    (:class:`lieflow.jax_runtime.CachedCompile`)."""
    _CALLER.who = who
    if traced(*values):
        raise traced_call_error(who)


def traced(*values) -> bool:
    """Whether any of ``values`` (or a leaf of a pytree among them) is a JAX tracer."""
    jax = sys.modules.get("jax")
    if jax is None:  # no JAX imported: nothing can be a tracer
        return False
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(values))


def resolve_backend(backend, *arrays) -> str:
    """``"numpy"`` or ``"jax"``: ``backend`` checked, or, when None, ``"jax"`` if any of
    ``arrays`` (the initial values) is a JAX array."""
    if backend is None:
        return "jax" if any(is_jax_array(a) for a in arrays) else "numpy"
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS} (or None: JAX when y0 is a JAX "
                         f"array); got {backend!r}")
    return backend


def check_span(t_span) -> tuple[float, float]:
    """``(t0, t1)`` as finite floats."""
    try:
        t0, t1 = (float(v) for v in t_span)
    except (TypeError, ValueError):
        raise ValueError(f"t_span must be a pair (t0, t1) of real numbers; got {t_span!r}") from None
    if not (math.isfinite(t0) and math.isfinite(t1)):
        raise ValueError(f"t_span must be finite; got {t_span!r}")
    return t0, t1


def check_positive(value, what: str, hint: str = "") -> float:
    """``value`` as a float > 0 (``inf`` allowed); ``hint`` ends the error message."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a positive number; got {value!r}") from None
    if math.isnan(value) or value <= 0:
        raise ValueError(f"{what} must be positive{hint}; got {what} = {value!r}")
    return value


def check_step(h, what: str = "step h") -> float:
    """A step size: a positive, finite float (the direction comes from ``t_span``)."""
    h = check_positive(h, what, " (its sign follows t_span: give its size)")
    if not math.isfinite(h):
        raise ValueError(f"{what} must be finite; got {h!r}")
    return h


def check_count(n, what: str) -> int:
    """A positive Python or NumPy int (not a bool), as ``int``."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"{what} must be a positive int; got {n!r}")
    return int(n)


def check_callable(fn, what: str, signature: str):
    """``fn`` if callable, else a ``TypeError`` that shows the expected ``signature``."""
    if not callable(fn):
        raise TypeError(f"{what} must be callable as {signature}; got {fn!r}")
    return fn


def check_finite(y, what: str = "y0"):
    """``y`` if every entry is finite, else a ``ValueError`` (checked even with
    ``check=False``: a NaN start would only fail later, and blame the step)."""
    if not np.all(np.isfinite(y)):
        raise ValueError(f"{what} contains NaN or inf")
    return y


def check_action(action) -> Action:
    """The :class:`~lieflow.actions.Action` of a solve; None gets an example."""
    if action is None:
        raise ValueError("give the action, e.g. action=lf.LeftAction(lf.SO3) for y' = hat(xi) y")
    return as_action(action)


def check_t_eval(t_eval, t0: float, t1: float):
    """``t_eval`` as a sorted (in the direction of integration) 1-d float array within
    ``[t0, t1]``, or None."""
    if t_eval is None:
        return None
    t_eval = np.atleast_1d(np.asarray(t_eval, dtype=float))
    if t_eval.ndim != 1 or not np.all(np.isfinite(t_eval)):
        raise ValueError("t_eval must be a 1-d array of finite times")
    lo, hi = min(t0, t1), max(t0, t1)
    if np.any(t_eval < lo) or np.any(t_eval > hi):
        raise ValueError(f"t_eval must lie within t_span ({t0:g}, {t1:g})")
    direction = 1.0 if t1 >= t0 else -1.0
    if np.any(direction * np.diff(t_eval) < 0):
        raise ValueError("t_eval must be sorted in the direction of integration")
    return t_eval


def event_list(events, signature="event(t, y) -> float") -> list:
    """``events`` (None, one callable, or a list) as a list of callables (each callable as
    ``signature``, which an error names)."""
    if events is None:
        return []
    events = list(events) if isinstance(events, (list, tuple)) else [events]
    for ev in events:
        check_callable(ev, "events", signature)
    return events
