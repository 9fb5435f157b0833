"""Butcher tableaux as frozen, self-checking data.

A tableau checks on construction that it is explicit, that its row sums equal ``c``,
that its weights sum to one, and that it satisfies every classical order condition
up to the order it states (one condition per rooted tree, Butcher 1963: ``b . Phi(t)
= 1/gamma(t)``). A mistyped coefficient therefore fails at import, not in a user's
convergence plot.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

_TOL = 1e-12  # coefficients are given to ~16 digits; conditions hold to round-off


@functools.lru_cache(maxsize=None)
def rooted_trees(order: int) -> tuple:
    """All rooted trees with ``order`` vertices, each a sorted tuple of its subtrees."""
    if order == 1:
        return ((),)
    trees = set()
    for children in _forests(order - 1, order - 1):
        trees.add(tuple(sorted(children)))
    return tuple(sorted(trees))


def _forests(n_vertices: int, max_child: int):
    """Multisets of trees with ``n_vertices`` vertices in all, each of at most ``max_child``."""
    if n_vertices == 0:
        yield ()
        return
    for size in range(min(n_vertices, max_child), 0, -1):
        for tree in rooted_trees(size):
            for rest in _forests(n_vertices - size, size):
                # keep one canonical order: subtrees of equal size non-increasing
                if rest and len(_flatten(rest[0])) == size and rest[0] > tree:
                    continue
                yield (tree,) + rest


def _flatten(tree) -> list:
    out = [tree]
    for child in tree:
        out += _flatten(child)
    return out


def _density(tree) -> int:
    """``gamma(t) = |t| prod gamma(children)``."""
    g = len(_flatten(tree))
    for child in tree:
        g *= _density(child)
    return g


def _elementary_weights(tree, a):
    """``Phi(t)`` per stage: ones for a leaf, else ``prod_k (A Phi(t_k))``."""
    out = np.ones(a.shape[0])
    for child in tree:
        out = out * (a @ _elementary_weights(child, a))
    return out


@dataclass(frozen=True)
class ButcherTableau:
    """An explicit Runge-Kutta tableau ``(a, b, c)`` of stated ``order``.

    Parameters
    ----------
    a : (s, s) array_like, strictly lower triangular
    b : (s,) weights
    c : (s,) nodes; must equal the row sums of ``a``
    order : int
        Classical order; every rooted-tree condition up to it is verified.
    name : str
    b_hat : (s,) array_like, optional
        Weights of an embedded method, of order ``order_hat`` (its order conditions are
        verified). The shipped adaptive pairs (``rkmk23``, ``rkmk45``, ``rkmk87``) are
        built on such tableaux; ``lf.RKMK`` of a custom tableau runs fixed steps only.
    order_hat : int, optional
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    order: int
    name: str = "tableau"
    b_hat: np.ndarray | None = None
    order_hat: int | None = None
    stages: int = field(init=False)

    def __post_init__(self):
        a = np.array(self.a, dtype=float)
        b = np.array(self.b, dtype=float)
        c = np.array(self.c, dtype=float)
        s = len(b)
        if a.shape != (s, s) or c.shape != (s,):
            raise ValueError(f"{self.name}: a must be ({s}, {s}) and c ({s},); got {a.shape}, {c.shape}")
        if np.any(np.triu(a) != 0):
            raise ValueError(f"{self.name}: a must be strictly lower triangular (explicit method)")
        if not np.allclose(a.sum(axis=1), c, atol=_TOL, rtol=0):
            raise ValueError(f"{self.name}: row sums of a {a.sum(axis=1)} differ from c {c}")
        for w in (a, b, c):
            w.setflags(write=False)
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "c", c)
        object.__setattr__(self, "stages", s)
        check_order_conditions(self.name, a, b, self.order)
        if self.b_hat is not None:
            b_hat = np.array(self.b_hat, dtype=float)
            b_hat.setflags(write=False)
            object.__setattr__(self, "b_hat", b_hat)
            if self.order_hat is None:
                raise ValueError(f"{self.name}: give order_hat with b_hat")
            check_order_conditions(self.name + " (embedded)", a, b_hat, self.order_hat)


def check_order_conditions(name, a, b, order):
    """Raise ``ValueError`` unless ``(a, b)`` satisfies every rooted-tree condition up to
    ``order`` (``b . Phi(t) = 1/gamma(t)``) and ``b`` sums to one; ``name`` labels the error."""
    if abs(b.sum() - 1.0) > _TOL:
        raise ValueError(f"{name}: weights sum to {b.sum()!r}, not 1")
    for p in range(1, order + 1):
        for tree in rooted_trees(p):
            lhs = float(b @ _elementary_weights(tree, a))
            rhs = 1.0 / _density(tree)
            if abs(lhs - rhs) > _TOL * max(1.0, abs(rhs)) * 10:
                raise ValueError(
                    f"{name}: fails the order-{p} condition for tree {tree}: "
                    f"b.Phi = {lhs!r}, 1/gamma = {rhs!r}; it is not of order {order}"
                )


def _f(x):
    return float(Fraction(x)) if isinstance(x, str) else float(x)


def tableau_from_text(rows, b, c, order, name, b_hat=None, order_hat=None):
    """A :class:`ButcherTableau` from exact fractions written as strings (``"1/6"``):
    ``rows`` are the non-zero leading entries of each row of ``a``."""
    s = len(b)
    a = np.zeros((s, s))
    for i, row in enumerate(rows):
        a[i, : len(row)] = [_f(x) for x in row]
    return ButcherTableau(a, [_f(x) for x in b], [_f(x) for x in c], order, name,
                          None if b_hat is None else [_f(x) for x in b_hat], order_hat)


EULER = tableau_from_text([[]], ["1"], ["0"], 1, "euler")
HEUN = tableau_from_text([[], ["1"]], ["1/2", "1/2"], ["0", "1"], 2, "heun")
MIDPOINT = tableau_from_text([[], ["1/2"]], ["0", "1"], ["0", "1/2"], 2, "midpoint")
RALSTON = tableau_from_text([[], ["2/3"]], ["1/4", "3/4"], ["0", "2/3"], 2, "ralston")
KUTTA3 = tableau_from_text([[], ["1/2"], ["-1", "2"]], ["1/6", "2/3", "1/6"], ["0", "1/2", "1"], 3, "kutta3")
RK4 = tableau_from_text([[], ["1/2"], ["0", "1/2"], ["0", "0", "1"]], ["1/6", "1/3", "1/3", "1/6"],
           ["0", "1/2", "1/2", "1"], 4, "rk4")
RK38 = tableau_from_text([[], ["1/3"], ["-1/3", "1"], ["1", "-1", "1"]], ["1/8", "3/8", "3/8", "1/8"],
            ["0", "1/3", "2/3", "1"], 4, "rk38")
#: Butcher's 7-stage method of order 6 (J. C. Butcher, "On Runge-Kutta processes of
#: high order", J. Austral. Math. Soc. 4 (1964) 179-194).
BUTCHER6 = tableau_from_text(
    [[], ["1/3"], ["0", "2/3"], ["1/12", "1/3", "-1/12"], ["-1/16", "9/8", "-3/16", "-3/8"],
     ["0", "9/8", "-3/8", "-3/4", "1/2"], ["9/44", "-9/11", "63/44", "18/11", "0", "-16/11"]],
    ["11/120", "0", "27/40", "27/40", "-4/15", "-4/15", "11/120"],
    ["0", "1/3", "2/3", "1/3", "1/2", "1/2", "1"], 6, "butcher6")

#: Every shipped classical tableau, by name.
TABLEAUX = {t.name: t for t in (EULER, HEUN, MIDPOINT, RALSTON, KUTTA3, RK4, RK38, BUTCHER6)}
