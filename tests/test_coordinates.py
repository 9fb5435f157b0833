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
