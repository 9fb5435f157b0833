"""The one-point paths that cut the NumPy driver's per-step overhead equal the general ones.

:class:`~lieflow.groups.product.DirectProduct` serves one element and one algebra vector
(every unbatched step) by slicing them into the factors' parts and joining the factors'
results, without the general path's splits, broadcasting and per-part type tests. Each
such kernel must give what the general (batched) path gives for the same point: the
factors' kernels run on one point there too in a batch of one, and elementwise, so the
numbers are equal bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from lieflow.groups import SE3, SO3, S3
from lieflow.groups.matrix import GL, SO
from lieflow.groups.product import DirectProduct
from lieflow.groups.rn import Euclidean, Rn

#: Products whose factors' parts of one element are slices: block-diagonal matrices
#: (closed-form and generic factors; the multirotor's SE(3) x R^6) and vectors (the
#: spacecraft's S^3 x R^3).
SLICED = [DirectProduct(SO3, Rn(3)), DirectProduct(SE3, Rn(6)), DirectProduct(SO(3), Rn(2), GL(2)),
          DirectProduct(S3, Euclidean(3))]
#: A product whose factors' points need a reshape (S^3's vector beside SO(3)'s matrix):
#: no one-point path for elements, the general one.
RESHAPED = DirectProduct(S3, SO3)


def point(P, seed):
    """One element of ``P`` and two algebra vectors, of moderate size."""
    rng = np.random.default_rng(seed)
    u, v, x = 0.4 * rng.normal(size=(3, P.dim))
    return P.exp(x), u, v


def kernels(P, g, u, v):
    """Every kernel of ``P`` with a one-point path, on ``(g, u, v)`` (or batches)."""
    return {"left_exp": P.left_exp(u, g), "right_exp": P.right_exp(g, u),
            "left_velocity": P.left_velocity(u, g), "right_velocity": P.right_velocity(g, u),
            "bracket": P.bracket(u, v), "dexp": P._dexp_right(u, v),
            "dexpinv": P._dexpinv_right(u, v),
            "dexpinv_left": P.dexpinv_function("left")(u, v),
            "join_vector": P.join_vector(P.split_vector(u)), "join": P.join(P.split(g))}


@pytest.mark.parametrize("P", SLICED + [RESHAPED], ids=lambda P: P.name)
def test_one_point_kernels_equal_the_batched_path_bit_for_bit(P):
    for seed in range(3):
        g, u, v = point(P, seed)
        one = kernels(P, g, u, v)
        batched = kernels(P, g[None], u[None], v[None])
        for name, value in one.items():
            assert type(value) is np.ndarray and value.shape == batched[name].shape[1:], name
            np.testing.assert_array_equal(value, batched[name][0], err_msg=name)


@pytest.mark.parametrize("P", SLICED, ids=lambda P: P.name)
def test_one_point_split_is_views_of_the_element(P):
    # the factors' parts of one element are slices of it (no copy), shaped as the
    # factors' points, and the same as the general path's parts of a batch of one
    g, u, _ = point(P, 7)
    parts, batched = P.split(g), P.split(g[None])
    for G, part, b in zip(P.factors, parts, batched):
        assert part.shape == G.point_shape and np.shares_memory(part, g)
        np.testing.assert_array_equal(part, b[0])
    for G, part in zip(P.factors, P.split_vector(u)):
        assert part.shape == (G.dim,) and np.shares_memory(part, u)


def test_one_point_path_only_for_sliced_products():
    assert all(P._point_ndim == len(P.point_shape) for P in SLICED)
    assert RESHAPED._point_ndim is None  # S^3 x SO(3): its SO(3) part needs a reshape
    g, u, _ = point(RESHAPED, 1)
    assert not RESHAPED._one_point(g, u)
    assert [p.shape for p in RESHAPED.split(g)] == [(4,), (3, 3)]
