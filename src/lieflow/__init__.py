"""lieflow: intrinsic ODE solvers on Lie groups and homogeneous spaces.

``import lieflow as lf``; see README.md for a tour, ARCHITECTURE.md for the modules and
docs/design.md for the layers. Docstrings cite the seed note's corrections as "ERRATA n"
(the entries of docs/errata.md) and the literature as "REFERENCES n.m" (the sections of
docs/references.md).
"""

from .actions import ConjugationAction, LeftAction, RightAction
from .coordinates import CayleyCoordinates, ExpCoordinates
from . import groups
from .groups import *  # noqa: F403  every group of groups.__all__ is lf.<name>: one export list
from .methods import (RKMK, ButcherTableau, CommutatorFree, CrouchGrossman, ExtrinsicRK, Method,
                      RKMK4Optimised, get_method, methods)
from .second_order import (SecondOrderEnsembleSolution, SecondOrderSolution, TangentBundle,
                           integrate_second_order, solve_embedded, solve_second_order,
                           solve_second_order_ensemble)
from ._backend import namespace as array_namespace
from .outcomes import Outcome
from .result import EnsembleFailure, EnsembleSolution, Linearization, Solution
from .solve import solve
from .compiled import integrate  # JAX is imported on the first call only
from .ensemble import solve_ensemble
from . import reducers, sampling  # solve_ensemble(reduce=...) and per-trajectory draws
from .linearization import linearize, propagate_covariance
from . import navigation  # strapdown inertial navigation on SE_2(3): lf.navigation.Strapdown

__version__ = "0.1.0"

__all__ = [
    *groups.__all__, "LeftAction", "RightAction", "ConjugationAction", "ExpCoordinates",
    "CayleyCoordinates", "ButcherTableau", "RKMK", "RKMK4Optimised", "CrouchGrossman",
    "CommutatorFree", "ExtrinsicRK", "Method", "get_method", "methods", "solve", "Solution",
    "solve_second_order", "integrate_second_order", "solve_second_order_ensemble",
    "solve_embedded", "SecondOrderSolution", "SecondOrderEnsembleSolution", "TangentBundle",
    "integrate", "solve_ensemble", "EnsembleSolution", "EnsembleFailure", "Outcome",
    "reducers", "sampling", "array_namespace", "linearize", "propagate_covariance",
    "Linearization", "navigation",
]
