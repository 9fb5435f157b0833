"""What a solve keeps of its steps: the states, ``t_eval`` samples, dense pieces, events.

Both backends hand their accepted steps to one :class:`Recorder` (the compiled path
after its loop has run), so interpolation, ``t_eval`` sampling, event location and
terminal stops have one implementation, and the :class:`~lieflow.result.Solution` is
built in one place.
"""

from __future__ import annotations

import numpy as np

from .dense import DenseSolution, StepInterpolant
from .events import EventTracker
from .methods import GeneratorError, System
from .outcomes import Outcome
from .result import Solution


class StepFailure(Exception):
    """Ends the steps: ``outcome`` says why, ``facts`` (``t``, ``h``, ...) when."""

    def __init__(self, outcome: Outcome, **facts):
        self.outcome, self.facts = outcome, facts
        super().__init__(outcome.describe(**facts))

    @classmethod
    def of(cls, err: GeneratorError) -> "StepFailure":
        return cls(err.outcome, **err.facts)


class Recorder:
    """Collects the accepted steps of a solve of ``problem`` (an
    :class:`~lieflow.problem.InitialValueProblem`) whose interpolants move points with
    ``system`` (a NumPy :class:`~lieflow.methods.System`)."""

    def __init__(self, problem, system: System):
        self.method, self.system = problem.method, system
        self.t, self.y = [problem.t0], [problem.y0]
        self.t_eval, self.eval_index = problem.t_eval, 0
        self.pieces = [] if problem.dense_output else None
        self.tracker = EventTracker(problem.events, problem.t0, problem.y0) if problem.events else None
        self.dense = problem.needs_dense
        self.n_steps = 0
        if self.t_eval is not None:
            self.t, self.y = [], []
            self._take_eval_points(None, problem.t0, problem.t0, problem.y0)

    def run(self, steps) -> tuple[Outcome, dict]:
        """Record ``steps``, an iterable of accepted steps ``(t_old, y_old, t_new, y_new,
        data)`` (``data``: the method's interpolation data) that may raise
        :class:`StepFailure`; returns the outcome and its facts."""
        try:
            for t_old, y_old, t_new, y_new, data in steps:
                piece = None
                if self.dense:
                    u = self.method.interpolant(self.system, t_old, y_old, t_new - t_old, data)
                    piece = StepInterpolant(t_old, t_new, y_old, u, self.system)
                if self.tracker is not None:
                    stop = self.tracker.check(piece, t_new, y_new)
                    if stop is not None:
                        self.add(t_old, t_new, stop[1], piece, t_end=stop[0])
                        return Outcome.TERMINAL_EVENT, {"t": stop[0]}
                self.add(t_old, t_new, y_new, piece)
        except StepFailure as failure:
            return failure.outcome, failure.facts
        except GeneratorError as err:  # an event's or the interpolant's generator call
            return err.outcome, err.facts
        return Outcome.COMPLETED, {}

    def _take_eval_points(self, piece, t_old, t_end, y_end):
        te = self.t_eval
        while self.eval_index < len(te):
            tk = te[self.eval_index]
            inside = (tk - t_old) * (t_end - tk) >= 0 if t_end != t_old else tk == t_end
            if not inside:
                break
            self.t.append(tk)
            self.y.append(y_end if tk == t_end or piece is None else piece(tk))
            self.eval_index += 1

    def add(self, t_old, t_new, y_new, piece, t_end=None):
        """One accepted step; ``t_end`` inside it when a terminal event cut it."""
        t_end = t_new if t_end is None else t_end
        self.n_steps += 1
        if self.t_eval is not None:
            self._take_eval_points(piece, t_old, t_end, y_new)
        else:
            self.t.append(t_end)
            self.y.append(y_new)
        if self.pieces is not None:
            self.pieces.append(piece if t_end == t_new else piece.truncated(t_end))

    def solution(self, outcome: Outcome, facts: dict, nfev: int, n_rejected: int = 0,
                 asarray=np.asarray, note: str = "") -> Solution:
        """The :class:`~lieflow.result.Solution`; ``asarray`` makes its ``t`` and ``y``
        (``jax.numpy.asarray`` on the compiled path), ``note`` ends its message."""
        t = np.array(self.t, dtype=float)
        y = np.array(self.y) if self.y else np.empty((0,))
        ev_t, ev_y = self.tracker.results() if self.tracker is not None else (None, None)
        return Solution(t=asarray(t), y=asarray(y), nfev=nfev, outcome=outcome,
                        message=outcome.message(**facts) + note, method=self.method.name,
                        sol=DenseSolution(self.pieces) if self.pieces else None,
                        t_events=ev_t, y_events=ev_y, n_steps=self.n_steps, n_rejected=n_rejected)


def locate_nonfinite(method, system: System, t, y, h) -> StepFailure:
    """The failure of a step from ``(t, y)`` of size ``h`` whose result is not finite:
    replayed on NumPy with a generator that checks its values, so the failure names the
    time where the generator first returned NaN or inf, or else says the state did.
    The replay's evaluations are added to ``system.nfev``."""
    found = []

    def checked(tt, yy):
        xi = np.asarray(system.evaluate(tt, yy), dtype=float)
        if not np.all(np.isfinite(xi)) and not found:
            found.append(float(tt))
        return xi

    replay = System(checked, system.action, system.coordinates, kind=system.kind)
    try:
        method.step(replay, t, y, h)
    except GeneratorError as err:
        return StepFailure.of(err)
    finally:
        system.nfev += replay.nfev
    if found:
        # the user's own function by its name: a second-order system's is accel
        who = getattr(system.generator, "who", "generator")
        return StepFailure(Outcome.GENERATOR_NONFINITE, who=who, t=found[0])
    return StepFailure(Outcome.STATE_NONFINITE, t=float(t), t_end=float(t + h))
