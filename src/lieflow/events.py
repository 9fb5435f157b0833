"""Event location on the dense output, with SciPy's ``terminal``/``direction`` rules.

An event is a function ``g(t, y) -> float``. After each accepted step its sign at the
new point is compared with the previous one; a change (in the requested direction)
is located by Brent's method on ``theta -> g(t(theta), y(theta))`` over the step's
continuous extension, to a few ulps in ``theta``, so event times are as accurate as
the interpolant.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from .methods import GeneratorError
from .outcomes import Outcome


class EventTracker:
    """Watches a list of event functions along the accepted steps."""

    def __init__(self, events, t0, y0):
        for ev in events:
            if not callable(ev):
                raise TypeError(f"events must be callables event(t, y) -> float; got {ev!r}")
        self.events = events
        self.values = [self._value(i, t0, y0, first=True) for i in range(len(events))]
        self.remaining = []
        for i, ev in enumerate(events):
            terminal = getattr(ev, "terminal", False)
            if not (isinstance(terminal, bool) or (isinstance(terminal, (int, np.integer))
                                                    and terminal > 0)):
                raise ValueError(f"event {i} ({_name(ev)}): terminal must be a bool or a positive "
                                 f"int (stop at that occurrence), as in SciPy; got {terminal!r}")
            direction = getattr(ev, "direction", 0)
            if isinstance(direction, bool) or not isinstance(direction, (int, float, np.number)) \
                    or not np.isfinite(direction):
                raise ValueError(f"event {i} ({_name(ev)}): direction must be a number (> 0: "
                                 f"rising zeros only, < 0: falling, 0: both); got {direction!r}")
            self.remaining.append(int(terminal) if not isinstance(terminal, bool) else (1 if terminal else 0))
        self.found_t = [[] for _ in events]
        self.found_y = [[] for _ in events]

    def check(self, piece, t_new, y_new):
        """Record the events inside the step; return ``(t, y)`` of a terminal one, else None."""
        hits = []
        for i, ev in enumerate(self.events):
            g_old, g_new = self.values[i], self._value(i, t_new, y_new)
            self.values[i] = g_new
            direction = getattr(ev, "direction", 0)
            # a zero at the step start was counted in the step that ended there
            up = g_old < 0 <= g_new
            down = g_old > 0 >= g_new
            if (up and direction >= 0) or (down and direction <= 0):
                hits.append((self._locate(i, piece), i))
        forward = piece.t_new >= piece.t_old
        for t_event, i in sorted(hits, reverse=not forward):
            y_event = piece(t_event)
            self.found_t[i].append(t_event)
            self.found_y[i].append(y_event)
            if self.remaining[i] > 0:
                self.remaining[i] -= 1
                if self.remaining[i] == 0:
                    return t_event, y_event
        return None

    def _value(self, i, t, y, first=False) -> float:
        """Event ``i`` at ``(t, y)`` as a float. Its first call (at ``t0``) raising, or not
        returning one number, is a mistake in the event (a ``TypeError``/``ValueError``
        that says how it is called); later, a :class:`~lieflow.methods.GeneratorError` of
        outcome ``EVENT_FAILED``, which ends the solve with ``success=False``."""
        ev = self.events[i]
        try:
            value = np.asarray(ev(t, y), dtype=float)
            problem = None if value.size == 1 else f"returned shape {value.shape}, not one number"
        except Exception as err:  # the user's code failed
            value, problem = None, f"raised {type(err).__name__}: {err}"
            if first:
                call = getattr(ev, "call", "event(t, y)")
                raise TypeError(f"event {i} ({_name(ev)}) {problem} at t = {float(t)!r} (its first "
                                f"call): lieflow calls {call} -> float, as "
                                "scipy.integrate.solve_ivp calls its events") from err
        if problem is not None:
            if first:
                raise ValueError(f"event {i} ({_name(ev)}) {problem} at t = {float(t)!r}: an event "
                                 "returns one float, whose sign changes mark the event")
            raise GeneratorError(Outcome.EVENT_FAILED, index=i, name=_name(ev), problem=problem,
                                 t=float(t))
        return float(value.reshape(()))

    def _locate(self, i, piece):
        def g(theta):
            t = piece.t_old + theta * (piece.t_new - piece.t_old)
            return self._value(i, t, piece(t))

        theta = brentq(g, 0.0, 1.0, xtol=4 * np.finfo(float).eps, rtol=4 * np.finfo(float).eps)
        return piece.t_old + theta * (piece.t_new - piece.t_old)

    def results(self):
        return ([np.array(t) for t in self.found_t],
                [np.array(y) if y else np.empty((0,)) for y in self.found_y])


def _name(ev) -> str:
    """An event's name for messages: its ``__name__``, else its ``repr``."""
    return getattr(ev, "__name__", None) or repr(ev)
