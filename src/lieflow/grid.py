"""Time grids of the fixed-step solvers: one rule for a step size ``h`` or a step count."""

from __future__ import annotations

import math

import numpy as np

from .validation import check_count, check_step


#: The most steps of a fixed-step grid (800 MB of times; a solve keeps a state per step).
MAX_STEPS = 10**8


def step_times(t0: float, t1: float, h: float) -> np.ndarray:
    """Grid from ``t0`` to ``t1`` with spacing ``h`` (direction from the span); the last
    step is shortened to land exactly on ``t1``. A last step within 1e-9 h of a full
    one, or within the rounding of ``t1 - t0`` (a few spacings of floats at ``t0`` and
    ``t1``: ``t0 = 1e6`` rounds the span by 1e-10), is merged, so ``10 / 0.1`` gives 100
    steps, not 100 and a sliver, and ``(1e6, 1e6 + 0.011)`` at ``h = 0.001`` gives 11."""
    rounding = 2.0 * float(np.spacing(max(abs(t0), abs(t1))))
    n = max(1, math.ceil((abs(t1 - t0) - rounding) / h - 1e-9))
    if n > MAX_STEPS:
        raise ValueError(f"h = {h!r} needs {n:.3g} steps over [{t0!r}, {t1!r}], more than the "
                         f"{MAX_STEPS:.0e} of a fixed-step grid (its times alone would take "
                         f"{8 * n / 2**30:.3g} GiB): give a larger h, or split the span")
    direction = 1.0 if t1 >= t0 else -1.0
    t = t0 + direction * h * np.arange(n + 1)
    t[-1] = t1
    return t


def equal_steps(t0, t1, n_steps: int, xp=np):
    """``n_steps + 1`` equally spaced times from ``t0`` to ``t1``, the last exactly ``t1``.

    Written on the array namespace ``xp`` so that, under JAX, ``t0`` and ``t1`` may be
    traced (``jax.grad`` of :func:`lieflow.integrate` with respect to them).
    """
    t0, t1 = xp.asarray(t0, dtype=float), xp.asarray(t1, dtype=float)
    inner = t0 + (t1 - t0) / n_steps * xp.arange(n_steps)
    return xp.concatenate([inner, t1[None]])


def time_grid(t0: float, t1: float, h=None, n_steps=None) -> np.ndarray:
    """The fixed-step grid of a solve: spacing ``h`` (:func:`step_times`) or ``n_steps``
    equal steps (:func:`equal_steps`), exactly one of them given; ``[t0]`` when
    ``t0 == t1``."""
    if (h is None) == (n_steps is None):
        raise ValueError("give exactly one of h (fixed step) and n_steps (number of equal steps)")
    if h is not None:
        h = check_step(h)
    else:
        n_steps = check_count(n_steps, "n_steps")
    if t0 == t1:
        return np.array([t0])
    return step_times(t0, t1, h) if h is not None else equal_steps(t0, t1, n_steps)
