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
from lieflow.groups import coefficients
from lieflow.groups.matrix import MatrixGroup
from lieflow.groups.semidirect import SemidirectProduct

#: Relative to max(1, |expected|): the fused forms reorder a few dozen float64 operations
#: on entries of size <= |g| (|u| <= 1.5), each rounding by <= 1 ulp (1.1e-16): measured
#: <= 4e-16; 1e-14 leaves room for the larger translations of SE(n).
TOL = 1e-14

ALL_COEFFICIENTS = coefficients.ALL + (coefficients.half_cot_prime, coefficients.se3_c_prime,
                                         coefficients.se3_d_prime)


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


# --- what a solve resolves once (methods.System) and the stage sums ------------------------


@CASES
@pytest.mark.parametrize("side", ["left", "right"])
def test_resolved_dexpinv_is_the_groups_dexpinv(case, side):
    # System calls G.dexpinv_function(side) at every stage instead of G.dexpinv(u, v, side):
    # the same kernel, so the same numbers bit for bit
    G = case.group
    u, _, xi = data(case, (4,))
    np.testing.assert_array_equal(G.dexpinv_function(side)(u[0], xi[0]), G.dexpinv(u[0], xi[0], side))
    np.testing.assert_array_equal(G.dexpinv_function(side)(u, xi), G.dexpinv(u, xi, side))
    with pytest.raises(ValueError, match="side"):
        G.dexpinv_function("up")


@pytest.mark.parametrize("action", ["left", "right", "conjugation", "vector"])
@pytest.mark.parametrize("coordinates", ["exp", "cayley"])
def test_system_resolves_the_general_operations(action, coordinates):
    # a System resolves its move, dinv and velocity once for the action, the coordinates and
    # the point kind; on one point and on a batch they equal the general definitions: the
    # action applied to the coordinate map's element (to round-off: fused kernels), the
    # coordinates' dinv and the action's velocity (bit for bit: the same kernels)
    import lieflow as lf
    from lieflow.coordinates import COORDINATES
    from lieflow.methods import System

    G = lf.SO3 if action == "vector" else lf.SE3
    act = {"left": lf.LeftAction, "right": lf.RightAction, "conjugation": lf.ConjugationAction,
           "vector": lf.LeftAction}[action](G)
    coords = COORDINATES[coordinates]
    rng = np.random.default_rng(3)
    for batch in ((), (3,)):
        u, xi = 0.4 * rng.normal(size=batch + (G.dim,)), rng.normal(size=batch + (G.dim,))
        y, kind = G.exp(rng.normal(size=batch + (G.dim,))), "element"
        if action == "vector":
            y, kind = y[..., 0], "vector"
        system = System(None, act, coords, batch, kind)
        assert_close(system.move(u, y), act.act(coords.map(G, u), y, kind))
        side = act.dexpinv_side
        np.testing.assert_array_equal(system.dinv(u, xi), coords.dinv(G, u, xi, side))
        np.testing.assert_array_equal(system.velocity(xi, y), act.velocity(xi, y, kind))


@pytest.mark.parametrize("batch", [(), (5,), (2, 3)], ids=["one", "batch", "batch2d"])
def test_stage_sums_equal_the_linear_combinations(batch):
    # StageSums adds each stage into the rows it feeds; its totals are the combinations
    # h sum_j W_ij K_j of the stages added so far: to round-off, since it multiplies by
    # h W_ij first (a few ulps of sums of <= 7 terms of size <= 3: 1e-14)
    from lieflow.methods.base import StageSums, linear_combination, nonzero

    rng = np.random.default_rng(11)
    s = 6
    W = np.vstack([np.tril(rng.normal(size=(s, s)), -1), rng.normal(size=(2, s))])
    W[3, 1] = 0.0  # a zero inside a row
    K = rng.normal(size=(s,) + batch + (3,))
    h = 0.37
    sums = StageSums(W).begin(h, K[0])
    for i in range(1, s):
        if nonzero(W[i]):
            assert_close(sums.total(i), h * linear_combination(W[i], list(K), nonzero(W[i])))
        sums.add(i, K[i])
    for i in (s, s + 1):
        assert_close(sums.total(i), h * sum(W[i, j] * K[j] for j in range(s)))
    np.testing.assert_array_equal(sums.values, K)
    # one point's sums by BLAS dot products (no batch to agree with): the same to round-off
    if batch == ():
        dots = StageSums(W).begin(h, K[0], batch_identical=False)
        for i in range(1, s):
            if nonzero(W[i]):
                assert_close(dots.total(i), sums.total(i))
            dots.add(i, K[i])
        for i in (s, s + 1):
            assert_close(dots.total(i), sums.total(i))
        np.testing.assert_array_equal(dots.values, K)
    # and each trajectory's sums are those of its own solve, bit for bit, wherever it sits
    # in a batch (elementwise operations in the order of the stages)
    if batch == (5,):
        alone = StageSums(W).begin(h, K[0, 2])
        for i in range(1, s):
            alone.add(i, K[i, 2])
        for i in (s, s + 1):
            np.testing.assert_array_equal(alone.total(i), sums.total(i)[2])


@CASES
@pytest.mark.parametrize("side", ["left", "right"])
def test_one_point_dexpinv_equals_the_batched_kernel(case, side):
    # the kernels of one unbatched point take float paths (SO(3) and S^3: Python floats,
    # without the component dispatch); each must give the batched (array) path's numbers
    # to round-off, on both sides of the coefficients' switch points
    G = case.group
    u, _, xi = data(case, (3,))
    for scale in (1.0, 1e-9):
        for i in range(3):
            one = G.dexpinv(scale * u[i], xi[i], side)
            batched = G.dexpinv(scale * u[i:i + 1], xi[i:i + 1], side)[0]
            assert_close(one, batched)
            assert_close(G.left_exp(scale * u[i], g := G.exp(xi[i])),
                         G.left_exp(scale * u[i:i + 1], g[None])[0])
            assert_close(G.right_exp(g, scale * u[i]), G.right_exp(g[None], scale * u[i:i + 1])[0])
            # hat (the error norms' velocities): the same entries, bit for bit
            np.testing.assert_array_equal(G.hat(scale * xi[i]), G.hat(scale * xi[i:i + 1])[0])


def test_all_finite_is_isfinite_all():
    # the driver's finiteness check of a step: floats for a small point, the array test
    # for a large one; both must agree with np.isfinite(x).all() wherever a NaN or inf sits
    from lieflow.solve import SMALL_STATE, all_finite

    for shape in ((3, 3), (6,), (SMALL_STATE + 1,), (10, 10)):
        x = np.random.default_rng(2).normal(size=shape)
        assert all_finite(x)
        for bad in (np.nan, np.inf, -np.inf):
            for k in (0, x.size - 1):
                y = x.copy()
                y.flat[k] = bad
                assert all_finite(y) is False


@pytest.mark.parametrize("sine", ["chosen", "numpy"])
@pytest.mark.parametrize("name", [c.name for c in ALL_COEFFICIENTS])
def test_one_angle_float_path_is_the_array_path_bit_for_bit(name, sine, monkeypatch):
    # one angle (a float) goes through the math module, a batch through NumPy: the same
    # operations in the same order (the whole series, squares as products, the same
    # sine), so one point and a batch, and so a single solve and an ensemble, get the
    # same numbers. Exact equality: summing only the needed series terms, or squaring
    # with ** (libm's pow), differed in the last bit for up to 1% of angles
    # with the sine chosen at import (math here) and with NumPy's, the fallback where the
    # math module's sine is not NumPy's
    if sine == "numpy":
        monkeypatch.setattr(coefficients, "_FLOAT_MATH", coefficients._NumpySine)
    c = next(c for c in ALL_COEFFICIENTS if c.name == name)
    rng = np.random.default_rng(5)
    theta = np.concatenate([rng.uniform(0.0, c.switch, 4000),
                            rng.uniform(c.switch, c.switch + 3.0, 4000),
                            [0.0, 1e-300, 1e-8, c.switch, np.nextafter(c.switch, 0.0)]])
    t2 = theta * theta
    one = np.array([c(float(x)) for x in t2])
    np.testing.assert_array_equal(one, c(t2))
