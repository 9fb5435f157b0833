"""The groups' fused kernels equal the general compositions they replace, to round-off.

A group may compute ``exp(u) g``, ``g exp(u)``, ``hat(xi) g`` and ``g hat(xi)``
(``left_exp``, ``right_exp``, ``left_velocity``, ``right_velocity``) without forming the
matrices, e.g. entrywise for XLA (SO(3) on JAX) or on Python floats; whatever path a
group takes, on NumPy and under ``jax.jit``, one point and a batch, it must equal the
definition: the composition with ``exp(u)`` (``compose``), and the velocity as the
matrix product with ``hat(xi)`` (through ``G.matrix``/``G.hat_matrix``, so that groups
stored as vectors are compared in their matrices). Run over every group of
tests/group_list.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from group_list import GROUPS
from lieflow.groups.matrix import MatrixGroup
from lieflow.groups.semidirect import SemidirectProduct

#: Relative to max(1, |expected|): the fused forms reorder a few dozen float64 operations
#: on entries of size <= |g| (|u| <= 1.5), each rounding by <= 1 ulp (1.1e-16): measured
#: <= 4e-16; 1e-14 leaves room for the larger translations of SE(n).
TOL = 1e-14


def numpy_only(G) -> bool:
    """Built on a generic ``MatrixGroup`` (NumPy only, groups/matrix.py)."""
    parts = tuple(getattr(G, "factors", ())) + ((G.G,) if isinstance(G, SemidirectProduct) else ())
    return type(G) is MatrixGroup or any(numpy_only(P) for P in parts)


def assert_close(actual, expected, tol=TOL):
    actual, expected = np.asarray(actual, dtype=float), np.asarray(expected, dtype=float)
    assert actual.shape == expected.shape
    scale = max(1.0, float(np.max(np.abs(expected))))
    assert np.max(np.abs(actual - expected)) <= tol * scale


def fused(G, u, g, xi):
    """The four fused kernels."""
    return {"left_exp": G.left_exp(u, g), "right_exp": G.right_exp(g, u),
            "left_velocity": G.left_velocity(xi, g), "right_velocity": G.right_velocity(g, xi)}


def definitions(G, u, g, xi):
    """What they compute, from the general operations (NumPy): the products with exp(u)
    and, for groups that store their points as matrices, with hat(xi); for groups stored
    otherwise, the NumPy velocities themselves (tests/test_groups.py checks them against
    the derivative of the exponential), against which the JAX path is compared."""
    want = {"left_exp": G.compose(G.exp(u), g), "right_exp": G.compose(g, G.exp(u))}
    if np.shape(G.matrix(g)) == np.shape(g):
        M, X = G.matrix(g), G.hat_matrix(xi)
        return {**want, "left_velocity": X @ M, "right_velocity": M @ X}
    return {**want, "left_velocity": G.left_velocity(xi, g), "right_velocity": G.right_velocity(g, xi)}


def data(case, batch=()):
    G = case.group
    rng = np.random.default_rng(len(case.id))
    u = 0.5 * rng.normal(size=batch + (G.dim,))
    g = G.exp(0.8 * rng.normal(size=batch + (G.dim,)))
    xi = rng.normal(size=batch + (G.dim,))
    return u, g, xi


def compare(G, got, want):
    for name in want:
        if name.endswith("velocity"):
            assert_close(got[name], want[name])
        else:  # elements, as matrices: S^3 and its products store their points as vectors
            assert_close(G.matrix(got[name]), G.matrix(want[name]))


CASES = pytest.mark.parametrize("case", GROUPS, ids=lambda c: c.id)


@CASES
@pytest.mark.parametrize("batch", [(), (4,)], ids=["one", "batch"])
def test_numpy_fused_kernels_equal_their_definitions(case, batch):
    G = case.group
    u, g, xi = data(case, batch)
    compare(G, fused(G, u, g, xi), definitions(G, u, g, xi))
    small = 1e-9 * u  # the coefficients' series branch
    compare(G, fused(G, small, g, xi), definitions(G, small, g, xi))


@CASES
@pytest.mark.parametrize("batch", [(), (4,)], ids=["one", "batch"])
def test_jax_fused_kernels_equal_their_definitions(case, batch):
    jax = pytest.importorskip("jax")
    from lieflow import jax_runtime

    jax_runtime.setup()
    G = case.group
    if numpy_only(G):
        pytest.skip("MatrixGroup is NumPy only (scipy expm/logm; groups/matrix.py)")
    if case.closed_form is None and batch:
        pytest.skip("series-based groups: one point is enough (their kernels are generic)")
    u, g, xi = data(case, batch)
    run = jax.jit(lambda u, g, xi: fused(G, u, g, xi))
    for scale in (1.0, 1e-9):
        got = {k: np.asarray(v) for k, v in run(scale * u, g, xi).items()}
        compare(G, got, definitions(G, scale * u, g, xi))
