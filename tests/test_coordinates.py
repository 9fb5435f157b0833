"""The Cayley coordinates against their definition (finite differences)."""

import numpy as np
import pytest

import lieflow as lf
from lieflow.coordinates import CayleyCoordinates, get_coordinates

CAY = CayleyCoordinates()


@pytest.mark.parametrize("G", [lf.SO3, lf.SE3, lf.SO(4)], ids=lambda g: g.name)
@pytest.mark.parametrize("side", ["left", "right"])
def test_dcayinv_inverts_the_derivative_of_cay(G, side):
    rng = np.random.default_rng(1)
    u, v = rng.normal(size=G.dim) * 0.7, rng.normal(size=G.dim)
    C = CAY.map(G, u)
    assert G.is_member(C, 1e-13)  # cay maps the algebra into the group
    eps = 1e-6  # central difference: error O(eps^2) + eps_machine/eps ~ 1e-10
    dC = (CAY.map(G, u + eps * v) - CAY.map(G, u - eps * v)) / (2 * eps)
    trivialised = dC @ G.inverse(C) if side == "right" else G.inverse(C) @ dC
    # dcayinv_u applied to the trivialised derivative gives back the direction v
    np.testing.assert_allclose(CAY.dinv(G, u, G.vee(trivialised), side), v, atol=1e-8)


def test_cayley_is_refused_off_quadratic_groups():
    with pytest.raises(ValueError, match="quadratic"):
        get_coordinates("cayley", lf.SL(2))
    with pytest.raises(ValueError, match="unknown coordinates"):
        get_coordinates("polar", lf.SO3)


@pytest.mark.parametrize("batch", [(), (4,), (2, 3)], ids=["one", "batch", "batch2d"])
@pytest.mark.parametrize("scale", [0.0, 1e-8, 0.7, 3.0, 40.0])
def test_so3_cayley_closed_forms_equal_the_linear_solve(batch, scale):
    # SO(3)'s cay(u) = I + c U + (c/2) U^2, c = 4/(4 + |u|^2), against the definition in
    # 50-digit arithmetic (mpmath: (I - U/2)^{-1} (I + U/2)) to 2 ulps of its entries (<= 1),
    # and the generic kernels' (a linear solve, whose error grows with the condition of
    # I - U/2, 2.7e-15 at |u| = 70); dcayinv_u(v) = v -/+ u x v / 2 + (u . v) u / 4 against
    # the generic (two matrix products): to round-off relative to its terms (|u|^2 |v| / 4)
    import mpmath

    from lieflow.groups.base import LieGroup

    G = lf.SO3
    rng = np.random.default_rng(7)
    u = scale * rng.normal(size=batch + (3,))
    v = rng.normal(size=batch + (3,))
    size = 1.0 + scale**2
    closed = G.cayley(u)
    np.testing.assert_allclose(closed, LieGroup.cayley(G, u), rtol=0, atol=4.5e-16 * size)
    with mpmath.workdps(50):
        for index in np.ndindex(batch):
            U, eye = mpmath.matrix(G.hat(u[index]).tolist()), mpmath.eye(3)
            exact = np.array((mpmath.inverse(eye - U / 2) * (eye + U / 2)).tolist(), dtype=float)
            np.testing.assert_allclose(closed[index], exact, rtol=0, atol=4.5e-16)
    for side in ("left", "right"):
        np.testing.assert_allclose(G.dcayinv(u, v, side), LieGroup.dcayinv(G, u, v, side),
                                   rtol=0, atol=8e-16 * size * np.abs(v).max())
    # the one-vector float path is the batched kernel's arithmetic, bit for bit
    if batch == (4,):
        for i in range(4):
            np.testing.assert_array_equal(G.cayley(u[i]), G.cayley(u)[i])
            np.testing.assert_array_equal(G.dcayinv(u[i], v[i], "right"),
                                          G.dcayinv(u, v, "right")[i])


def test_cayley_of_a_group_it_does_not_suit_is_refused_by_the_group_too():
    with pytest.raises(ValueError, match="quadratic"):
        lf.S3.cayley(np.zeros(3))
    with pytest.raises(ValueError, match="quadratic"):
        lf.SL(2).dcayinv(np.zeros(3), np.ones(3))
