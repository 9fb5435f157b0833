"""Summaries of an ensemble computed chunk by chunk: ``solve_ensemble(..., reduce=)``.

A reducer has three methods:

* ``chunk(sol, start) -> partial``: the summary of one chunk's result ``sol`` (its
  ``t`` ``(K,)`` and ``y`` ``(K, n, *point_shape)``, trajectories ``start`` to
  ``start + n``), computed where the chunk was solved;
* ``combine(a, b) -> partial``: the summary of two consecutive pieces, *associative*
  (``combine(combine(a, b), c) == combine(a, combine(b, c))``; exactly for counts,
  extrema, histograms and crossing times, to rounding for the moments), so the pieces
  can be merged in any grouping;
* ``finish(partial) -> value``: the final answer.

:func:`lieflow.solve_ensemble` folds the partials from the first chunk to the last, so
the same chunks give the same numbers on any number of workers. Only the partials travel
and stay in memory: ``10^8`` trajectories never sit in one process.

Each reducer here summarises a *quantity*: ``quantity(t, y) -> (n,)`` or ``(n, d)``, one
value (or vector) per trajectory of the chunk; :func:`final_state` (the default of
:class:`Moments`) is the flattened final state. The quantity must be a NumPy function
(on the JAX backend it gets NumPy arrays).
"""

from __future__ import annotations

import numpy as np


def final_state(t, y):
    """The final states, flattened: ``(n, prod(point_shape))``."""
    y = np.asarray(y)
    return y[-1].reshape(y.shape[1], -1)


def _values(quantity, sol):
    """``quantity(sol.t, sol.y)`` as a float array whose first axis is the trajectories."""
    return np.asarray(quantity(np.asarray(sol.t), np.asarray(sol.y)), dtype=float)


class QuantityReducer:
    """The base of the reducers of one quantity (the module docstring's ``quantity(t, y)``).

    Trajectories lost on the way (NaN after the step where they left the finite numbers,
    or after the last step of a chunk whose generator raised; listed in the result's
    ``failures``) give NaN quantities: :class:`Moments` and :class:`Extrema` leave them
    out, :class:`Histogram` counts them apart, :class:`Gather` keeps them as NaN, in
    their place.

    Parameters
    ----------
    quantity : callable, optional
        ``quantity(t, y) -> (n,)`` or ``(n, d)``, one value per trajectory of a chunk;
        default :func:`final_state`.
    """

    #: whether the reducer needs every step stored (``save="all"``)
    needs_steps = False

    def __init__(self, quantity=final_state):
        self.quantity = quantity

    def values(self, sol):
        """The quantity of one chunk's result, trajectories first (:func:`_values`)."""
        return _values(self.quantity, sol)


class Moments(QuantityReducer):
    """Count, mean and covariance of a quantity over the trajectories.

    Partial: ``(count, mean, M2)`` with ``M2 = sum (x - mean)(x - mean)^T`` ``(d, d)``,
    merged by the pairwise update of Chan, Golub and LeVeque (1979): for pieces ``a``,
    ``b`` with ``delta = mean_b - mean_a``, ``n = n_a + n_b``,
    ``mean = mean_a + delta n_b / n`` and ``M2 = M2_a + M2_b + delta delta^T n_a n_b / n``
    (exact in exact arithmetic, stable in floating point).

    ``finish`` gives ``{"count", "mean" (d,), "cov" (d, d), ddof = 1}``.

    Parameters
    ----------
    quantity : callable, optional
        ``quantity(t, y) -> (n,)`` or ``(n, d)``; default :func:`final_state`.
    """

    def chunk(self, sol, start):
        x = self.values(sol)
        x = x.reshape(x.shape[0], -1)
        x = x[np.isfinite(x).all(axis=1)]  # lost trajectories left out
        if x.shape[0] == 0:
            return 0, np.zeros(x.shape[1]), np.zeros((x.shape[1], x.shape[1]))
        mean = x.mean(axis=0)
        d = x - mean
        return x.shape[0], mean, d.T @ d

    @staticmethod
    def combine(a, b):
        (na, ma, sa), (nb, mb, sb) = a, b
        n = na + nb
        if n == 0:
            return a
        delta = mb - ma
        return n, ma + delta * (nb / n), sa + sb + np.outer(delta, delta) * (na * nb / n)

    @staticmethod
    def finish(partial):
        n, mean, m2 = partial
        if n == 0:
            mean = np.full_like(mean, np.nan)
        return {"count": n, "mean": mean, "cov": m2 / (n - 1) if n > 1 else np.full_like(m2, np.nan)}


class Extrema(QuantityReducer):
    """Smallest and largest value of a ``quantity`` (:class:`QuantityReducer`) over the
    trajectories, per component, and the index of the trajectory that has it (the first
    such, on ties).

    ``finish`` gives ``{"min", "argmin", "max", "argmax"}``, each ``(d,)`` (or scalars
    for a scalar quantity); NaN and index -1 where no trajectory has a finite value.
    """

    def chunk(self, sol, start):
        x = self.values(sol)
        ok = np.isfinite(x)  # lost trajectories left out: +-inf never wins
        lo, hi = np.argmin(np.where(ok, x, np.inf), axis=0), np.argmax(np.where(ok, x, -np.inf), axis=0)
        lo_x, hi_x = np.take_along_axis(x, lo[None], 0)[0], np.take_along_axis(x, hi[None], 0)[0]
        none = ~ok.any(axis=0)
        return (np.where(none, np.inf, lo_x), lo + start, np.where(none, -np.inf, hi_x), hi + start)

    @staticmethod
    def combine(a, b):
        # the lower index wins a tie, which the pieces' order (a before b) gives
        take_lo, take_hi = b[0] < a[0], b[2] > a[2]
        return (np.where(take_lo, b[0], a[0]), np.where(take_lo, b[1], a[1]),
                np.where(take_hi, b[2], a[2]), np.where(take_hi, b[3], a[3]))

    @staticmethod
    def finish(partial):
        lo, argmin, hi, argmax = partial
        none = np.isinf(lo)  # no finite value in any piece (only finite ones are taken)
        return {"min": np.where(none, np.nan, lo)[()], "argmin": np.where(none, -1, argmin)[()],
                "max": np.where(none, np.nan, hi)[()], "argmax": np.where(none, -1, argmax)[()]}


class Histogram(QuantityReducer):
    """Counts of a scalar quantity in fixed bins (the same for every chunk, so counts add).

    ``finish`` gives ``{"edges", "counts", "below", "above", "nan"}``.

    Parameters
    ----------
    quantity : callable
        ``quantity(t, y) -> (n,)``.
    bins : array_like
        Bin edges, increasing (``numpy.histogram``'s: the last bin closed). Values
        outside, and NaN, are counted in ``"below"``, ``"above"`` and ``"nan"``.
    """

    def __init__(self, quantity, bins):
        super().__init__(quantity)
        self.edges = np.asarray(bins, dtype=float)
        if self.edges.ndim != 1 or self.edges.size < 2 or np.any(np.diff(self.edges) <= 0):
            raise ValueError("bins must be at least two increasing edges")

    def chunk(self, sol, start):
        x = self.values(sol)
        if x.ndim != 1:
            raise ValueError(f"a Histogram's quantity(t, y) must return one value per trajectory, "
                             f"(n,); got shape {x.shape}")
        counts = np.histogram(x[np.isfinite(x)], self.edges)[0]
        return np.concatenate([counts, [np.sum(x < self.edges[0]), np.sum(x > self.edges[-1]),
                                        np.sum(np.isnan(x))]])

    @staticmethod
    def combine(a, b):
        return a + b

    def finish(self, partial):
        return {"edges": self.edges, "counts": partial[:-3], "below": int(partial[-3]),
                "above": int(partial[-2]), "nan": int(partial[-1])}


class Gather(QuantityReducer):
    """A ``quantity`` (:class:`QuantityReducer`) of every trajectory, in trajectory order:
    ``(N,)`` or ``(N, d)``, small next to the states it is computed from (e.g. final
    positions instead of poses and velocities at every step).

    The partial is ``[(start, values)]``; ``combine`` joins the lists (associative), and
    ``finish`` concatenates them sorted by ``start``.
    """

    def chunk(self, sol, start):
        return [(start, self.values(sol))]

    @staticmethod
    def combine(a, b):
        return a + b

    @staticmethod
    def finish(partial):
        return np.concatenate([values for _, values in sorted(partial, key=lambda p: p[0])])


class CrossingTimes(Gather):
    """The first time each trajectory's scalar ``event(t, y)`` crosses zero, between
    stored steps by linear interpolation (store every step: ``save="all"``).

    A :class:`Gather` of those times: ``finish`` gives them ``(N,)`` in trajectory
    order, NaN where none crossed.

    Parameters
    ----------
    event : callable
        ``event(t, y) -> (K, n)``: the event function at the stored times.
    direction : {0, 1, -1}
        Any crossing, rising only (negative to positive) or falling only, as in
        ``scipy.integrate.solve_ivp``.
    """

    needs_steps = True

    def __init__(self, event, direction=0):
        if direction not in (0, 1, -1):
            raise ValueError(f"direction must be 0, 1 or -1; got {direction!r}")
        self.event, self.direction = event, direction
        super().__init__(self._times)

    def _times(self, t, y):
        g = np.asarray(self.event(t, y), dtype=float)
        if g.ndim != 2 or g.shape[0] != t.size:
            raise ValueError(f"event(t, y) must return (K, n) = ({t.size}, n); got {g.shape}")
        if t.size < 2:
            return np.full(g.shape[1], np.nan)
        a, b = g[:-1], g[1:]
        rising, falling = (a < 0) & (b >= 0), (a > 0) & (b <= 0)
        hit = {0: rising | falling, 1: rising, -1: falling}[self.direction]
        first = np.argmax(hit, axis=0)
        cols = np.arange(g.shape[1])
        ga, gb = a[first, cols], b[first, cols]
        frac = np.where(gb != ga, ga / np.where(gb != ga, ga - gb, 1.0), 0.0)
        times = t[first] + frac * (t[first + 1] - t[first])
        return np.where(hit.any(axis=0), times, np.nan)
