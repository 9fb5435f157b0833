"""How a solve ends: one enumeration of outcomes, each with its status and message.

Every driver (the NumPy loop, the compiled loops, ensembles) ends with one of these, and
the message is always made here, from the outcome's template and the facts of the run
(the time, the step, the limit), so the same failure reads the same on every backend.
``status`` follows ``scipy.integrate.solve_ivp``: 0 reached the end, 1 a terminal event,
-1 a failure.
"""

from __future__ import annotations

import enum


class Outcome(enum.IntEnum):
    """The ways a solve ends. The integer values are the codes the compiled loops carry.

    ``RUNNING`` is the state of a loop that has not ended; it never appears in a result.
    """

    RUNNING = 0
    COMPLETED = 1
    NOTHING_TO_DO = 2
    TERMINAL_EVENT = 3
    MAX_STEPS = 4
    STEP_UNDERFLOW = 5
    GENERATOR_NONFINITE = 6
    GENERATOR_RAISED = 7
    GENERATOR_SHAPE = 8
    STATE_NONFINITE = 9
    TRAJECTORIES_NONFINITE = 10
    SOLVER_FAILED = 11
    EVENT_FAILED = 12

    @property
    def status(self) -> int:
        """SciPy's status: 0 (end reached), 1 (terminal event) or -1 (failed)."""
        if self in (Outcome.COMPLETED, Outcome.NOTHING_TO_DO):
            return 0
        return 1 if self is Outcome.TERMINAL_EVENT else -1

    @property
    def success(self) -> bool:
        return self.status >= 0

    def describe(self, **facts) -> str:
        """What happened, with ``facts`` (``t``, ``h``, ...) filled into the template."""
        return _TEMPLATES[self].format(**facts)

    def message(self, **facts) -> str:
        """:meth:`describe`, after ``"step failed: "`` for a failure (a result's message)."""
        text = self.describe(**facts)
        return text if self.success else "step failed: " + text


#: What happened, when, and what to do. Times are printed with ``!r`` (all digits), so a
#: user can restart a solve exactly there.
_TEMPLATES = {
    Outcome.RUNNING: "not finished",
    Outcome.COMPLETED: "reached the end of the interval",
    Outcome.NOTHING_TO_DO: "t0 == t1: nothing to do",
    Outcome.TERMINAL_EVENT: "a terminal event occurred",
    Outcome.MAX_STEPS: ("max_steps = {max_steps} reached at t = {t!r}; raise max_steps, or "
                        "loosen rtol/atol if the solution is smooth there"),
    Outcome.STEP_UNDERFLOW: ("step size {h:.3g} fell below the spacing of floats at t = {t!r}; "
                             "the solution may be singular there (check the generator near t), "
                             "or the tolerances too tight for float64"),
    Outcome.GENERATOR_NONFINITE: ("{who} returned NaN or inf at t = {t!r}; the steps before it "
                                  "are kept (check {who} there, or end the solve before t)"),
    Outcome.GENERATOR_RAISED: "{who} raised {error} at t = {t!r}",
    Outcome.GENERATOR_SHAPE: ("{who} returned shape {shape} at t = {t!r}; {group} needs "
                              "algebra vectors of shape {expected}"),
    Outcome.STATE_NONFINITE: ("the state became NaN or inf in the step from t = {t!r} to "
                              "{t_end!r} (the step may be too large for the group's coordinate "
                              "map: take a smaller h, or tighter rtol/atol)"),
    Outcome.TRAJECTORIES_NONFINITE: ("{count} of {n} trajectories (first: index {index}) became "
                                     "NaN or inf {when}"),
    Outcome.SOLVER_FAILED: "{reason}",
    Outcome.EVENT_FAILED: ("event {index} ({name}) {problem} at t = {t!r}; the steps before "
                           "it are kept"),
}
