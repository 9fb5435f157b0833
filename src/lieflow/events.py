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


class EventTracker:
    """Watches a list of event functions along the accepted steps."""

    def __init__(self, events, t0, y0):
        for ev in events:
            if not callable(ev):
                raise TypeError(f"events must be callables event(t, y) -> float; got {ev!r}")
        self.events = events
        self.values = [float(ev(t0, y0)) for ev in events]
        self.remaining = []
        for ev in events:
            terminal = getattr(ev, "terminal", False)
            self.remaining.append(int(terminal) if not isinstance(terminal, bool) else (1 if terminal else 0))
        self.found_t = [[] for _ in events]
        self.found_y = [[] for _ in events]

    def check(self, piece, t_new, y_new):
        """Record the events inside the step; return ``(t, y)`` of a terminal one, else None."""
        hits = []
        for i, ev in enumerate(self.events):
            g_old, g_new = self.values[i], float(ev(t_new, y_new))
            self.values[i] = g_new
            direction = getattr(ev, "direction", 0)
            # a zero at the step start was counted in the step that ended there
            up = g_old < 0 <= g_new
            down = g_old > 0 >= g_new
            if (up and direction >= 0) or (down and direction <= 0):
                hits.append((self._locate(ev, piece), i))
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

    @staticmethod
    def _locate(ev, piece):
        def g(theta):
            t = piece.t_old + theta * (piece.t_new - piece.t_old)
            return float(ev(t, piece(t)))

        theta = brentq(g, 0.0, 1.0, xtol=4 * np.finfo(float).eps, rtol=4 * np.finfo(float).eps)
        return piece.t_old + theta * (piece.t_new - piece.t_old)

    def results(self):
        return ([np.array(t) for t in self.found_t],
                [np.array(y) if y else np.empty((0,)) for y in self.found_y])
