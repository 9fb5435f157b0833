"""Integrators (layer 4): one registry of named methods, which also feeds the tests."""

from __future__ import annotations

from .base import GeneratorError, Method, StepResult, System
from .embedded import embedded_methods
from .extrinsic import ExtrinsicRK
from .frozen import CommutatorFree, CrouchGrossman
from .rkmk import RKMK, RKMK4Optimised
from .tableau import BUTCHER6, EULER, RK4, TABLEAUX, ButcherTableau, tableau_from_text

#: Crouch-Grossman order 3 (Owren & Marthinsen 1999, Table 6.1; REFERENCES 2.1).
CG3_TABLEAU = tableau_from_text([[], ["3/4"], ["119/216", "17/108"]], ["13/51", "-2/3", "24/17"],
                   ["0", "3/4", "17/24"], 3, "cg3")

#: Commutator-free order 4 (Celledoni, Marthinsen & Owren 2003; REFERENCES 3.1): the
#: fourth stage reuses exp(F1/2) y0, and y1 applies the (3, 2, 2, -1)/12 factor first.
CF4 = CommutatorFree(
    stage_factors=[[], [["1/2"]], [["0", "1/2"]], [["1/2"], ["-1/2", "0", "1"]]],
    final_factors=[["1/4", "1/6", "1/6", "-1/12"], ["-1/12", "1/6", "1/6", "1/4"]],
    c=["0", "1/2", "1/2", "1"], order=4, name="cf4")


def _registry() -> dict:
    named = [RKMK(EULER, name="lie_euler"), RKMK(RK4, name="rkmk4"), RKMK4Optimised(),
             RKMK(BUTCHER6, name="rkmk6"), CrouchGrossman(CG3_TABLEAU, "cg3"), CF4,
             ExtrinsicRK(RK4, "rk4")]
    # every other shipped tableau as RKMK, named rkmk_<tableau>
    taken = {EULER.name, RK4.name, BUTCHER6.name}
    named += [RKMK(t) for t in TABLEAUX.values() if t.name not in taken]
    named += embedded_methods(CF4)
    return {m.name: m for m in named}


METHODS = _registry()


def get_method(method) -> Method:
    """A :class:`Method` from a name or an instance; unknown names list the valid ones."""
    if isinstance(method, Method):
        return method
    if isinstance(method, str) and method in METHODS:
        return METHODS[method]
    raise ValueError(f"unknown method {method!r}; valid names: {', '.join(sorted(METHODS))}")


def names_with(capability: str) -> str:
    """The registered methods whose boolean or order attribute ``capability`` (e.g.
    ``"adaptive"``, ``"dense_order"``) is set, as a comma-separated list for messages."""
    return ", ".join(sorted(n for n, m in METHODS.items() if getattr(m, capability)))


def methods() -> list[dict]:
    """One row per registered method: name, order, stages, fevals, exponentials, commutators, ..."""
    return [m.describe() for m in METHODS.values()]


__all__ = ["ButcherTableau", "RKMK", "RKMK4Optimised", "CrouchGrossman", "CommutatorFree",
           "ExtrinsicRK", "Method", "StepResult", "System", "GeneratorError", "METHODS", "get_method",
           "methods", "names_with",
           "TABLEAUX"]
