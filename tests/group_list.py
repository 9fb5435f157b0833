"""The one list of every group the generic suite (tests/test_groups.py), the closed-form
tests (tests/test_closed_forms.py, through :data:`CLOSED_FORM`) and the JAX tests
(tests/test_groups_jax.py) run over.

Each entry carries what the generic tests cannot derive from the group itself: an
algebra direction whose rotation angle equals its length (for the hostile angle
pi - 1e-9 test; None where the group has no rotation part), whether ``log`` is expected
to be right at exactly angle pi, and a perturbation that takes an element off the group
together with the defect message it must produce. Elements need not be matrices (S^3
stores 4-vectors): the suites go through ``G.matrix`` and ``G.hat_matrix`` wherever they
multiply elements as matrices.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from lieflow.groups.base import LieGroup
from lieflow.groups.matrix import GL, SL, SO, MatrixGroup
from lieflow.groups.product import DirectProduct
from lieflow.groups.rn import Euclidean, Rn
from lieflow.groups.s3 import S3
from lieflow.groups.se2 import SE2
from lieflow.groups.se3 import SE3
from lieflow.groups.se23 import SE23
from lieflow.groups.semidirect import SemidirectProduct
from lieflow.groups.so2 import SO2
from lieflow.groups.so3 import SO3


@dataclass(frozen=True)
class GroupCase:
    """A group and its group-specific test data.

    Attributes
    ----------
    group : LieGroup
    rotation : ndarray or None
        Algebra vector ``(dim,)`` whose rotation part is a unit-angle rotation, so that
        ``t * rotation`` rotates by ``t``; None where there is no rotation part.
    exact_pi : bool
        Whether ``exp(log(g)) == g`` is expected at angle exactly pi (closed-form logs;
        ``scipy.linalg.logm`` returns a complex log there).
    perturb : callable
        ``g -> g_bad`` off the group by a known amount.
    defect : str
        Text ``check(g_bad)`` must put in its message (``"<label> = <value>"``).
    closed_form : slice or None
        For the groups whose exp, log, dexp and dexpinv are closed forms in the rotation
        angle (the singular coefficients of :mod:`lieflow.groups.coefficients`, checked
        by tests/test_closed_forms.py): where the angle's coordinates sit in an algebra
        vector. None for the series-based and the composite groups.
    max_angle : float
        The largest rotation angle ``log`` returns: pi on SO(n) and the groups built on
        it, 2 pi on S^3 (its ``log`` inverts ``exp`` on the whole double cover).
    """

    group: LieGroup
    rotation: np.ndarray | None
    exact_pi: bool
    perturb: Callable
    defect: str
    closed_form: slice | None = None
    max_angle: float = np.pi

    @property
    def id(self) -> str:
        # generic and closed-form groups share names such as "SO(3)"
        kind = " generic" if type(self.group) is MatrixGroup else ""
        return self.group.name + kind


def stretch_column(factor):
    """The perturbation ``g -> g`` with its column 0 scaled by ``factor``.

    With ``factor = sqrt(1.1)`` on a rotation block, ``R^T R - I = diag(0.1, 0, ..)``,
    so ``||R^T R - I|| = 0.1`` exactly.
    """
    def perturb(g):
        return np.concatenate([g[..., :, :1] * factor, g[..., :, 1:]], axis=-1)

    return perturb


def scale(factor):
    """The perturbation ``g -> factor g`` (on S^3: ``| |q| - 1 | = factor - 1``)."""
    def perturb(g):
        return factor * g

    return perturb


def scale_leading(k, factor):
    """The perturbation scaling the first ``k`` entries of a vector-stored element (the
    quaternion of a product with S^3: ``| |q| - 1 | = factor - 1``)."""
    def perturb(g):
        return np.concatenate([factor * g[..., :k], g[..., k:]], axis=-1)

    return perturb


def bump(row, col, amount=0.1):
    """The perturbation ``g -> g + amount E_{row,col}``."""
    def perturb(g):
        e = np.zeros(g.shape[-2:])
        e[row, col] = amount
        return g + e

    return perturb


_ORTHO = stretch_column(np.sqrt(1.1))
_AXIS = np.array([1.0, 2.0, 2.0]) / 3.0  # unit rotation axis, not along a basis vector
_SE3_ROT = np.concatenate([[0.3, -0.2, 0.5], _AXIS])
_SE2_ROT = np.array([0.3, -0.4, 1.0])

GROUPS = [
    GroupCase(SO(2), np.array([1.0]), False, _ORTHO, "||R^T R - I|| = 0.1"),
    GroupCase(SO(3), _AXIS, False, _ORTHO, "||R^T R - I|| = 0.1"),
    # e_0 rotates the (0, 1)-plane only, so ad stays far from its 2 pi singularity
    GroupCase(SO(4), np.eye(6)[0], False, _ORTHO, "||R^T R - I|| = 0.1"),
    GroupCase(GL(2), None, False, stretch_column(0.0), "singular (1 if cond(g) > 1e12) = 1"),
    GroupCase(GL(3), None, False, stretch_column(0.0), "singular (1 if cond(g) > 1e12) = 1"),
    GroupCase(SL(2), None, False, stretch_column(1.1), "|det g - 1| = 0.1"),
    GroupCase(SO2, np.array([1.0]), True, _ORTHO, "||R^T R - I|| = 0.1", slice(0, 1)),
    GroupCase(SO3, _AXIS, True, _ORTHO, "||R^T R - I|| = 0.1", slice(0, 3)),
    GroupCase(S3, _AXIS, True, scale(1.1), "| |q| - 1 | = 0.1", slice(0, 3),
              max_angle=2.0 * np.pi),
    GroupCase(SE2, _SE2_ROT, True, _ORTHO, "||R^T R - I|| = 0.1", slice(2, 3)),
    GroupCase(SE3, _SE3_ROT, True, _ORTHO, "||R^T R - I|| = 0.1", slice(3, 6)),
    GroupCase(SE23, np.concatenate([[0.3, -0.2, 0.5, -0.4, 0.1, 0.6], _AXIS]), True, _ORTHO,
              "||R^T R - I|| = 0.1", slice(6, 9)),
    GroupCase(Rn(3), None, False, stretch_column(1.1), "||upper-left block - I|| = 0.1"),
    GroupCase(DirectProduct(SO3, Rn(3)), np.concatenate([_AXIS, [0.2, 0.1, -0.3]]), True,
              _ORTHO, f"factor 0 ({SO3.name}): ||R^T R - I|| = 0.1"),
    GroupCase(SemidirectProduct(SO3, "left"), np.concatenate([_AXIS, [0.4, -0.3, 0.8]]), True,
              bump(3, 0), "||lower-left block|| = 0.1"),
    GroupCase(SemidirectProduct(SO3, "right"), np.concatenate([_AXIS, [0.4, -0.3, 0.8]]), True,
              bump(3, 0), "||lower-left block|| = 0.1"),
    GroupCase(SemidirectProduct(SE3, "left"), np.concatenate([_SE3_ROT, [0.1, 0.7, -0.5,
                                                                         0.4, -0.3, 0.8]]),
              True, bump(4, 0), "||lower-left block|| = 0.1"),
    GroupCase(SemidirectProduct(SO2, "left"), np.array([1.0, 0.7]), True, bump(2, 0),
              "||lower-left block|| = 0.1"),
    # products of a group stored as vectors: (q, w) concatenated, Table I's products
    GroupCase(DirectProduct(S3, Euclidean(3)), np.concatenate([_AXIS, [0.2, 0.1, -0.3]]), True,
              scale_leading(4, 1.1), "factor 0 (S3): | |q| - 1 | = 0.1", max_angle=2.0 * np.pi),
    GroupCase(SemidirectProduct(S3, "left"), np.concatenate([_AXIS, [0.4, -0.3, 0.8]]), True,
              scale_leading(4, 1.1), "G: | |q| - 1 | = 0.1", max_angle=2.0 * np.pi),
    GroupCase(SemidirectProduct(S3, "right"), np.concatenate([_AXIS, [0.4, -0.3, 0.8]]), True,
              scale_leading(4, 1.1), "G: | |q| - 1 | = 0.1", max_angle=2.0 * np.pi),
    # a non-compact base group whose dexp/dexpinv are the generic series
    GroupCase(SemidirectProduct(GL(2), "right"), None, False, bump(2, 0),
              "||lower-left block|| = 0.1"),
]

#: The closed-form groups (tests/test_closed_forms.py), selected from the one list.
CLOSED_FORM = [case for case in GROUPS if case.closed_form is not None]
