"""Dense output on the manifold: per-step continuous extensions mapped through the action.

Each accepted step carries ``u(theta)``, the method's continuous extension in the Lie
algebra (``u(0) = 0``); the point at ``t = t_old + theta h`` is ``move(u(theta), y_old)``
(``exp(u) y_old`` for a left action), so every interpolated point lies on the manifold
to round-off.
"""

from __future__ import annotations

import numpy as np


class StepInterpolant:
    """The continuous extension over one step ``[t_old, t_new]``."""

    def __init__(self, t_old, t_new, y_old, u, system, t_stop=None):
        self.t_old, self.t_new, self.y_old, self.u, self.system = t_old, t_new, y_old, u, system
        self.t_stop = t_new if t_stop is None else t_stop

    def __call__(self, t):
        """Point(s) at time(s) ``t`` (scalar -> point, ``(m,)`` -> ``(m, *point_shape)``)."""
        theta = (np.asarray(t, dtype=float) - self.t_old) / (self.t_new - self.t_old)
        return self.system.move(self.u(theta), self.y_old)

    def truncated(self, t_stop):
        """The same extension, ending at ``t_stop`` (a terminal event inside the step)."""
        return StepInterpolant(self.t_old, self.t_new, self.y_old, self.u, self.system, t_stop)


class DenseSolution:
    """``sol(t)``: the solution at any ``t`` in the integrated span.

    ``t`` may be a scalar (returns a point, shape ``point_shape``) or an array of ``m``
    times (returns ``(m, *point_shape)``, time first).
    """

    def __init__(self, pieces):
        self.pieces = pieces
        self.t_min = min(pieces[0].t_old, pieces[-1].t_stop)
        self.t_max = max(pieces[0].t_old, pieces[-1].t_stop)
        self._forward = pieces[-1].t_stop >= pieces[0].t_old
        ends = np.array([p.t_stop for p in pieces])
        self._ends = ends if self._forward else -ends

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        if np.any(t < self.t_min - 1e-12 * max(1.0, abs(self.t_min))) or \
                np.any(t > self.t_max + 1e-12 * max(1.0, abs(self.t_max))):
            raise ValueError(f"sol(t) is defined on [{self.t_min:g}, {self.t_max:g}]; got t outside it")
        key = t if self._forward else -t
        index = np.minimum(np.searchsorted(self._ends, key, side="left"), len(self.pieces) - 1)
        if t.ndim == 0:
            return self.pieces[int(index)](t)
        out = None
        for i in np.unique(index):
            mask = index == i
            values = self.pieces[int(i)](t[mask])
            if out is None:
                out = np.empty(t.shape + values.shape[1:])
            out[mask] = values
        return out
