"""The initial value problem of one solve, checked once and shared by both backends.

:func:`define` turns the arguments of :func:`lieflow.solve` into an
:class:`InitialValueProblem`; the NumPy driver (:mod:`lieflow.solve`) and the compiled
driver (:mod:`lieflow.compiled`) take it as it is and check nothing again.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .control import StepControl
from .coordinates import get_coordinates
from .methods import Method, System, get_method, names_with
from .groups.base import default_tol
from .validation import (check_action, check_callable, check_finite, check_span, check_step,
                         check_t_eval, event_list)


@dataclass(frozen=True)
class InitialValueProblem:
    """``y' = velocity(xi(t, y), y)``, ``y(t0) = y0``, with the method and outputs asked for.

    Attributes
    ----------
    generator : callable
        ``generator(t, y)``, or ``generator(t, y, args)`` when ``args`` is not None.
    y0 : ndarray
        The initial point (float64 NumPy, checked), ``point_shape``.
    t0, t1 : float
    action, coordinates, method :
        The action, coordinate map and :class:`~lieflow.methods.Method`.
    kind : {"element", "vector"}
        What the points are (:meth:`~lieflow.actions.Action.point_kind`).
    h : float or None
        The fixed step; None for adaptive steps, controlled by ``control``.
    control : StepControl or None
    dense_output : bool
    t_eval : ndarray or None
    events : list of callables
    args : object or None
    """

    generator: Any
    y0: np.ndarray
    t0: float
    t1: float
    action: Any
    coordinates: Any
    method: Method
    kind: str
    h: float | None
    control: StepControl | None
    dense_output: bool
    t_eval: np.ndarray | None
    events: list
    args: Any = None

    @property
    def adaptive(self) -> bool:
        return self.h is None

    @property
    def direction(self) -> float:
        return 1.0 if self.t1 >= self.t0 else -1.0

    @property
    def needs_dense(self) -> bool:
        """Whether the steps' continuous extensions are needed (dense output, t_eval, events)."""
        return self.dense_output or self.t_eval is not None or bool(self.events)

    def system(self, batch_shape=()) -> System:
        """The generator bound to the action, coordinates and ``args``, for NumPy."""
        return System(self.generator, self.action, self.coordinates, batch_shape, self.kind,
                      self.args)


def bind(action, method, coordinates, kind="element", batch_shape=()):
    """``(action, method, coordinates)`` checked against each other (the method accepts the
    action and the coordinate map, which suits the group)."""
    action = check_action(action)
    coords = get_coordinates(coordinates, action.group)
    method = get_method(method)
    method.validate(System(None, action, coords, batch_shape, kind))
    return action, method, coords


#: The options of adaptive steps; None means "not given" (then StepControl's defaults).
ADAPTIVE_OPTIONS = ("rtol", "atol", "first_step", "max_step", "max_steps")


def define(generator, y0, t_span, h=None, method="rkmk4", action=None, coordinates="exp",
           check=True, tol=None, rtol=None, atol=None, first_step=None, max_step=None,
           max_steps=None, dense_output=False, t_eval=None, events=None,
           args=None) -> InitialValueProblem:
    """The :class:`InitialValueProblem` of :func:`lieflow.solve`'s arguments, each checked.

    Raises ``ValueError``/``TypeError`` naming what is wrong: the span, the step, the
    action, ``y0`` (shape, finiteness, membership when ``check``), the method and its
    capabilities (an error estimate for adaptive steps, a continuous extension for
    dense output, ``t_eval`` and events), the step-control options.
    """
    check_callable(generator, "generator", "generator(t, y)")
    t0, t1 = check_span(t_span)
    action = check_action(action)
    tol = default_tol(y0) if tol is None else tol
    y0 = check_finite(np.array(y0, dtype=float))
    kind = action.check_point(y0, tol) if check else action.point_kind(y0)
    action, method, coords = bind(action, method, coordinates, kind)
    options = dict(zip(ADAPTIVE_OPTIONS, (rtol, atol, first_step, max_step, max_steps)))
    control = None
    if h is None:
        if not method.adaptive:
            embedded = getattr(getattr(method, "tableau", None), "b_hat", None) is not None
            raise ValueError(f"method {method.name!r} has no error estimate: give a step size h, "
                             f"or choose an adaptive method ({names_with('adaptive')})"
                             + ("; a tableau's b_hat is checked for its order, but lf.RKMK of "
                                "a custom tableau runs fixed steps only" if embedded else ""))
        control = StepControl.checked(**{k: v for k, v in options.items() if v is not None})
    else:
        given = [k for k, v in options.items() if v is not None]
        if given:
            raise ValueError(f"h = {h!r} asks for fixed steps, which do not use "
                             f"{', '.join(given)}: leave out h for adaptive steps controlled by "
                             "them, or leave them out")
        h = check_step(h)
    t_eval, events = check_t_eval(t_eval, t0, t1), event_list(events)
    problem = InitialValueProblem(generator, y0, t0, t1, action, coords, method, kind, h, control,
                                  bool(dense_output), t_eval, events, args)
    if problem.needs_dense and method.dense_order is None:
        raise ValueError(f"method {method.name!r} has no continuous extension; dense output, "
                         f"t_eval and events need one of: {names_with('dense_order')}")
    return problem
