"""Random numbers per trajectory that depend only on a seed and the trajectory's index.

A Monte Carlo ensemble split into chunks must draw the same parameters for trajectory
``i`` whether it is solved alone, in a chunk of ten or of a million, first or last, on
any worker. A generator shared by a chunk would not: its stream depends on where the
chunk starts. Here the draws are *counter-based*: the Philox-4x64 bit generator (Salmon
et al., "Parallel random numbers: as easy as 1, 2, 3", SC 2011) is a keyed function of a
128-bit counter, so trajectory ``i`` reads the ``words`` 64-bit outputs at counter
blocks ``[i w, (i + 1) w)`` (``w = ceil(words / 4)``) under the key ``(seed, stream)``,
and a chunk ``[start, stop)`` reads its block in one call, without a generator per
trajectory. ``stream`` gives independent draws for different quantities (mass, wind,
...) of the same trajectories.

Uniforms are ``(u + 1/2) 2^-53`` for the top 53 bits ``u`` of a word, in ``(0, 1)``
(never 0 or 1); normals are their inverse normal CDF (``scipy.special.ndtri``), one
word each, so every trajectory's count of words is fixed.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import ndtri



def _words(seed, start, stop, count, stream):
    """``(stop - start, count)`` 64-bit words: trajectory ``i``'s row read at counter
    blocks ``[i w, (i + 1) w)`` of Philox keyed by ``(seed, stream)``."""
    integral = all(isinstance(x, (int, np.integer)) and not isinstance(x, bool)
                   for x in (seed, stream))
    if not integral:  # int(1.5) would quietly give seed 1's numbers
        raise ValueError(f"seed and stream must be integers in [0, 2^64); got {seed!r}, {stream!r}")
    seed, stream = int(seed), int(stream)
    if not (0 <= seed < 2**64 and 0 <= stream < 2**64):
        raise ValueError(f"seed and stream must be integers in [0, 2^64); got {seed}, {stream}")
    start, stop = int(start), int(stop)
    if not 0 <= start <= stop:
        raise ValueError(f"need 0 <= start <= stop; got start={start}, stop={stop}")
    blocks = math.ceil(count / 4)
    gen = np.random.Philox(key=np.array([seed, stream], dtype=np.uint64),
                           counter=[start * blocks, 0, 0, 0])
    raw = gen.random_raw((stop - start) * blocks * 4)
    return raw.reshape(stop - start, blocks * 4)[:, :count]


def _per_trajectory(size):
    """``(shape, count)`` of the numbers of one trajectory; ``size`` an int >= 0 or a tuple of them."""
    shape = (size,) if isinstance(size, (int, np.integer)) else tuple(size)
    if any(isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0 for k in shape):
        raise ValueError(f"size must be an int >= 0 or a tuple of them; got {size!r}")
    return tuple(int(k) for k in shape), math.prod(shape)


def uniform(seed, start, stop, size=(), stream=0):
    """Uniform numbers in ``(0, 1)`` for trajectories ``start`` to ``stop - 1``.

    Parameters
    ----------
    seed : int
        In ``[0, 2^64)``.
    start, stop : int
        The trajectories' indices ``[start, stop)``.
    size : int or tuple
        The shape drawn per trajectory.
    stream : int
        Independent draws per quantity.

    Returns
    -------
    array of shape ``(stop - start, *size)``
        Row ``k`` depends only on ``(seed, stream, start + k)`` and ``size``.
    """
    shape, count = _per_trajectory(size)
    words = _words(seed, start, stop, max(count, 1), stream)[:, :count]
    top = (words >> np.uint64(11)).astype(float)
    return ((top + 0.5) * 2.0**-53).reshape((stop - start,) + shape)


def normal(seed, start, stop, size=(), stream=0):
    """Standard normal numbers for trajectories ``start`` to ``stop - 1``
    (:func:`uniform` through the inverse normal CDF); arguments as :func:`uniform`."""
    return ndtri(uniform(seed, start, stop, size, stream))
