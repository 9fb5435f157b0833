"""The driver (layer 5): ``solve`` walks the steps and returns a :class:`Solution`.

Conventions follow ``scipy.integrate.solve_ivp`` where they apply: ``t``, ``y``,
``nfev``, ``success``, ``status`` (0: reached ``t1``, 1: a terminal event, -1:
failed), ``message``, ``rtol``/``atol``, ``first_step``, ``max_step``,
``dense_output``, ``t_eval``, ``events``. Unlike SciPy, ``y`` is time-first: ``y[k]``
is the state at ``t[k]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._backend import namespace
from .actions import as_action
from .coordinates import get_coordinates
from .dense import DenseSolution, StepInterpolant
from .events import EventTracker
from .methods import METHODS, GeneratorError, System, get_method

#: Step-size controller (Hairer, Norsett & Wanner I, II.4; Gustafsson's PI form):
#: safety factor, bounds on the change per step, and the PI exponents times (p+1).
SAFETY, MIN_FACTOR, MAX_FACTOR = 0.9, 0.2, 5.0
PI_ALPHA, PI_BETA = 0.7, 0.4


@dataclass
class Solution:
    """Result of :func:`solve`.

    Attributes
    ----------
    t : (K,) array
        Times of the stored states (the steps, or ``t_eval``).
    y : (K, *point_shape) array
        States, time first.
    nfev : int
        Generator evaluations.
    success : bool
    status : int
        0 reached the end; 1 stopped at a terminal event; -1 failed (generator raised
        or returned NaN/inf, step size underflow, ``max_steps`` reached).
    message : str
    method : str
    sol : DenseSolution or None
        With ``dense_output=True``: ``sol.sol(t)`` gives points on the manifold.
    t_events, y_events : list of arrays or None
        Per event function, the times and states where it fired.
    n_steps, n_rejected : int
    """

    t: np.ndarray
    y: np.ndarray
    nfev: int
    success: bool
    status: int
    message: str
    method: str = ""
    sol: DenseSolution | None = None
    t_events: list | None = None
    y_events: list | None = None
    n_steps: int = 0
    n_rejected: int = 0

    def __repr__(self):
        return (f"Solution(method={self.method!r}, success={self.success}, steps={self.n_steps}, "
                f"nfev={self.nfev}, t=[{self.t[0]:g} .. {self.t[-1]:g}], message={self.message!r})")


class StepFailure(Exception):
    """Ends the march; the message says why and when."""


def _check_span(t_span):
    try:
        t0, t1 = (float(v) for v in t_span)
    except (TypeError, ValueError):
        raise ValueError(f"t_span must be a pair (t0, t1) of real numbers; got {t_span!r}") from None
    if not (math.isfinite(t0) and math.isfinite(t1)):
        raise ValueError(f"t_span must be finite; got {t_span!r}")
    return t0, t1


def _check_positive(value, what):
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a positive number; got {value!r}") from None
    if math.isnan(value) or value <= 0:
        raise ValueError(f"{what} must be positive (its sign follows t_span); got {what} = {value!r}")
    return value


def _check_step(h):
    h = _check_positive(h, "step h")
    if not math.isfinite(h):
        raise ValueError(f"step h must be finite; got h = {h!r}")
    return h


def step_times(t0: float, t1: float, h: float) -> np.ndarray:
    """Grid from ``t0`` to ``t1`` with spacing ``h`` (direction from the span); the last
    step is shortened to land exactly on ``t1``. A last step within 1e-9 h of a full
    one is merged, so ``10 / 0.1`` gives 100 steps, not 100 and a sliver."""
    span = abs(t1 - t0)
    n = max(1, math.ceil(span / h - 1e-9))
    direction = 1.0 if t1 >= t0 else -1.0
    t = t0 + direction * h * np.arange(n + 1)
    t[-1] = t1
    return t


def prepare(generator, y0, action, method, coordinates, check, tol):
    """Shared set-up of the solvers: validated ``y0``, bound :class:`System`, method."""
    if not callable(generator):
        raise TypeError(f"generator must be callable as generator(t, y); got {generator!r}")
    if action is None:
        raise ValueError("give the action, e.g. action=lf.LeftAction(lf.SO3) for y' = hat(xi) y")
    action = as_action(action)
    y0 = np.array(y0, dtype=float)
    kind = action.check_point(y0, tol) if check else action.point_kind(y0)
    coords = get_coordinates(coordinates, action.group)
    method = get_method(method)
    system = System(generator, action, coords, kind=kind)
    method.validate(system)
    return y0, system, method


def _adaptive_names():
    return ", ".join(sorted(n for n, m in METHODS.items() if getattr(m, "adaptive", False)))


def solve(generator, y0, t_span, h=None, method="rkmk4", action=None, coordinates="exp",
          check=True, tol=1e-10, rtol=1e-6, atol=1e-9, first_step=None, max_step=np.inf,
          max_steps=1_000_000, dense_output=False, t_eval=None, events=None,
          backend=None) -> Solution:
    """Integrate an ODE on a manifold by a Lie group method, with fixed or adaptive steps.

    Parameters
    ----------
    generator : callable
        ``generator(t, y) -> xi``, an algebra vector of shape ``(dim,)`` such that
        ``y' = hat(xi) y`` (left action), ``y hat(xi)`` (right) or ``[hat(xi), y]``
        (conjugation).
    y0 : array_like
        Initial point: a group element ``(n, n)`` or, for a left action, a vector ``(n,)``.
    t_span : (t0, t1)
        ``t1 < t0`` integrates backward; ``t0 == t1`` returns ``y0``.
    h : float, optional
        Fixed step size (positive; the last step is shortened to land on ``t1``). Leave
        it out for adaptive steps, which need an embedded method (``rkmk45``,
        ``rkmk23``, ``rkmk87``, ``cf43``).
    method : str or Method
        A name from :func:`lieflow.methods` or e.g. ``lf.RKMK(tableau)``.
    action : Action
        ``lf.LeftAction(G)``, ``lf.RightAction(G)`` or ``lf.ConjugationAction(G)``.
    coordinates : {"exp", "cayley"}
    check : bool
        Verify that ``y0`` lies on the group (to ``tol``) before starting.
    rtol, atol : float
        Adaptive steps keep the local error, measured as the displacement
        ``velocity(e, y1)`` (``hat(e) y1`` for a left action) that the algebra error
        estimate ``e`` of the step causes at the new point, below
        ``atol + rtol * max(|y0|, |y1|)`` elementwise in the RMS norm (SciPy's rule
        applied to the entries of the state).
    first_step, max_step : float, optional
        Initial step (default: Hairer's heuristic) and bound on the step size.
    max_steps : int
        Failure (``success=False``) after this many attempted steps.
    dense_output : bool
        Attach ``sol.sol``, the continuous extension mapped through the action.
    t_eval : array_like, optional
        Return the solution at exactly these times (within the span, sorted in the
        direction of integration), interpolated on the manifold.
    events : callable or list of callables, optional
        ``event(t, y) -> float``; zeros are located on the dense output to round-off.
        Attributes ``terminal`` (bool or count) and ``direction`` as in SciPy.
    backend : {None, "numpy", "jax"}
        ``"jax"`` runs the compiled path (:func:`lieflow.compiled.solve_jax`, extra
        ``lieflow[jax]``; the generator must be traceable); None picks it when ``y0``
        is a JAX array.

    Returns
    -------
    Solution
        ``y[k]`` is the state at ``t[k]``. If the generator raises or returns NaN/inf,
        ``success`` is False, ``message`` names the time and the cause, and every
        accepted step before it is kept.
    """
    if backend == "jax" or (backend is None and type(y0).__module__.startswith("jax")):
        from .compiled import solve_jax
        return solve_jax(generator, y0, t_span, h, method, action, coordinates, check, tol, rtol,
                         atol, first_step, max_step, max_steps, dense_output, t_eval, events)
    if backend not in (None, "numpy"):
        raise ValueError(f"backend must be 'numpy' or 'jax'; got {backend!r}")
    t0, t1 = _check_span(t_span)
    y0, system, method = prepare(generator, y0, action, method, coordinates, check, tol)
    adaptive = h is None
    if adaptive and not getattr(method, "adaptive", False):
        raise ValueError(f"method {method.name!r} has no error estimate: give a step size h, or "
                         f"choose an adaptive method ({_adaptive_names()})")
    if not adaptive:
        h = _check_step(h)
    else:
        rtol, atol = _check_positive(rtol, "rtol"), _check_positive(atol, "atol")
        max_step = _check_positive(max_step, "max_step")
        if first_step is not None:
            first_step = _check_step(first_step)
    record, tracker = recorder(method, y0, t0, t1, dense_output, t_eval, events)
    if t0 == t1:
        return record.solution(system, method, True, 0, "t0 == t1: nothing to do", tracker, 0)

    if adaptive:
        steps = _AdaptiveSteps(system, method, y0, t0, t1, rtol, atol, first_step, max_step, max_steps)
    else:
        steps = _fixed_steps(system, method, y0, t0, t1, h)
    status, message = record_steps(steps, system, method, record, tracker)
    return record.solution(system, method, status >= 0, status, message, tracker,
                           getattr(steps, "rejected", 0))


def needs_dense(dense_output, t_eval, events) -> bool:
    """Whether the steps' continuous extensions are needed."""
    return bool(dense_output) or t_eval is not None or bool(events)


def recorder(method, y0, t0, t1, dense_output, t_eval, events):
    """The checked ``(_Recorder, EventTracker or None)`` for :func:`record_steps`."""
    event_list = [] if events is None else (list(events) if isinstance(events, (list, tuple)) else [events])
    if needs_dense(dense_output, t_eval, events) and not hasattr(method, "interpolant"):
        raise ValueError(f"method {method.name!r} has no continuous extension; dense output, "
                         f"t_eval and events need one of: {_adaptive_names()}")
    direction = 1.0 if t1 >= t0 else -1.0
    record = _Recorder(y0, t0, _check_t_eval(t_eval, t0, t1, direction), dense_output)
    return record, (EventTracker(event_list, t0, y0) if event_list else None)


def record_steps(steps, system, method, record, tracker):
    """Hand the accepted steps ``(t_old, y_old, t_new, y_new, stats)`` to ``record`` and
    ``tracker``, building each step's interpolant when they need it; a
    :class:`StepFailure` raised by ``steps`` ends them. Returns ``(status, message)``."""
    dense = record.t_eval is not None or record.pieces is not None or tracker is not None
    try:
        for t_old, y_old, t_new, y_new, stats in steps:
            piece = None
            if dense:
                u = method.interpolant(system, t_old, y_old, t_new - t_old, stats)
                piece = StepInterpolant(t_old, t_new, y_old, u, system)
            if tracker is not None:
                stop = tracker.check(piece, t_new, y_new)
                if stop is not None:
                    record.add(t_old, t_new, stop[1], piece, t_end=stop[0])
                    return 1, "a terminal event occurred"
            record.add(t_old, t_new, y_new, piece)
    except StepFailure as failure:
        return -1, f"step failed: {failure}"
    return 0, "reached the end of the interval"


def _check_t_eval(t_eval, t0, t1, direction):
    if t_eval is None:
        return None
    t_eval = np.atleast_1d(np.asarray(t_eval, dtype=float))
    if t_eval.ndim != 1 or not np.all(np.isfinite(t_eval)):
        raise ValueError("t_eval must be a 1-d array of finite times")
    lo, hi = min(t0, t1), max(t0, t1)
    if np.any(t_eval < lo) or np.any(t_eval > hi):
        raise ValueError(f"t_eval must lie within t_span ({t0:g}, {t1:g})")
    if np.any(direction * np.diff(t_eval) < 0):
        raise ValueError("t_eval must be sorted in the direction of integration")
    return t_eval


class _Recorder:
    """Collects accepted steps, ``t_eval`` samples and dense pieces."""

    def __init__(self, y0, t0, t_eval, dense):
        self.t, self.y = [t0], [y0]
        self.t_eval, self.eval_index = t_eval, 0
        self.pieces = [] if dense else None
        self.n_steps = 0
        self.t_eval_y = []
        if t_eval is not None:
            self.t, self.y = [], []
            self._take_eval_points(None, t0, t0, y0)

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
        t_end = t_new if t_end is None else t_end
        self.n_steps += 1
        if self.t_eval is not None:
            self._take_eval_points(piece, t_old, t_end, y_new)
        else:
            self.t.append(t_end)
            self.y.append(y_new)
        if self.pieces is not None:
            self.pieces.append(piece if t_end == t_new else piece.truncated(t_end))

    def solution(self, system, method, success, status, message, tracker, rejected):
        t = np.array(self.t, dtype=float)
        y = np.array(self.y) if self.y else np.empty((0,))
        dense = DenseSolution(self.pieces) if self.pieces else None
        ev_t = ev_y = None
        if tracker is not None:
            ev_t, ev_y = tracker.results()
        return Solution(t, y, system.nfev, success, status, message, method.name, dense, ev_t, ev_y,
                        self.n_steps, rejected)


def _guarded(fn):
    """Run one step attempt, turning a failing generator into :class:`StepFailure`."""
    try:
        return fn()
    except GeneratorError as err:
        raise StepFailure(str(err)) from None


def _fixed_steps(system, method, y0, t0, t1, h):
    """Yield ``(t_old, y_old, t_new, y_new, stats)`` on the fixed grid."""
    t = step_times(t0, t1, h)
    y = y0
    step = method.step
    fsal = {} if not getattr(method, "adaptive", False) else {"f0": None}
    for k in range(len(t) - 1):
        hk = t[k + 1] - t[k]
        y_new, _, stats = _guarded(lambda: step(system, t[k], y, hk, **fsal))
        if not np.isfinite(y_new).all():
            raise StepFailure(_locate_nonfinite(method, system, t[k], y, hk))
        yield t[k], y, t[k + 1], y_new, stats
        y = y_new
        if fsal:  # the generator at the new point starts the next step
            fsal["f0"] = stats["f_new"]


class _AdaptiveSteps:
    """Iterator over accepted adaptive steps; counts rejections."""

    def __init__(self, system, method, y0, t0, t1, rtol, atol, first_step, max_step, max_steps):
        self.args = (system, method, y0, t0, t1, rtol, atol, first_step, max_step, max_steps)
        self.rejected = 0
        self.just_rejected = False

    def __iter__(self):
        system, method, y, t, t1, rtol, atol, first_step, max_step, max_steps = self.args
        direction = 1.0 if t1 >= t else -1.0
        k = method.error_order + 1
        f0 = _guarded(lambda: system.f(t, y))
        h = first_step if first_step is not None else \
            _guarded(lambda: _initial_step(system, method, t, y, f0, t1, rtol, atol, max_step))
        h = min(h, max_step, abs(t1 - t))
        err_prev = 1e-4  # neutral start of the PI controller
        attempts = 0
        while direction * (t1 - t) > 0:
            attempts += 1
            if attempts > max_steps:
                raise StepFailure(f"max_steps = {max_steps} reached at t = {float(t)!r}")
            spacing = 10 * abs(np.nextafter(t, direction * np.inf) - t)
            if h < spacing:
                raise StepFailure(f"step size {h:.3g} fell below the spacing of floats at t = {float(t)!r}")
            t_new = t + direction * h
            if direction * (t_new - t1) > 0 or abs(t1 - t_new) < spacing:
                t_new = t1
            hs = t_new - t
            y_new, e, stats = _guarded(lambda: method.step(system, t, y, hs, f0))
            if not (np.isfinite(y_new).all() and np.isfinite(stats["f_new"]).all()):
                raise StepFailure(_locate_nonfinite(method, system, t, y, hs))
            err = method.error_norm(system, y, y_new, e, rtol, atol)
            if err <= 1.0:
                factor = _growth(err, err_prev, k, self.just_rejected)
                yield t, y, t_new, y_new, stats
                t, y, f0 = t_new, y_new, stats["f_new"]
                err_prev = max(err, 1e-4)
                h = min(abs(hs) * factor, max_step)
                self.just_rejected = False
            else:
                self.rejected += 1
                self.just_rejected = True
                h = abs(hs) * _shrink(err, k)


# The controller's formulas are written with selects on a namespace (NumPy or JAX), so
# that the compiled adaptive loop (lieflow.compiled) runs these same lines.


def _growth(err, err_prev, k, just_rejected):
    """Step-size factor after an accepted step with error ``err`` (PI control, exponents
    over ``k = error order + 1``), bounded to ``[MIN_FACTOR, MAX_FACTOR]``, and no growth
    right after a rejection."""
    xp = namespace(err, err_prev)
    factor = SAFETY * xp.maximum(err, 1e-10) ** (-PI_ALPHA / k) * err_prev ** (PI_BETA / k)
    factor = xp.minimum(MAX_FACTOR, xp.maximum(MIN_FACTOR, factor))
    return xp.where(just_rejected, xp.minimum(1.0, factor), factor)[()]


def _shrink(err, k):
    """Step-size factor after a rejected step with error ``err > 1``."""
    return namespace(err).maximum(MIN_FACTOR, SAFETY * err ** (-1.0 / k))[()]


def _initial_step(system, method, t0, y0, f0, t1, rtol, atol, max_step):
    """Hairer's starting step (Solving ODEs I, II.4), measured on the state's entries."""
    xp = namespace(y0, f0)
    velocity = system.velocity
    scale = atol + xp.abs(y0) * rtol
    d0 = xp.sqrt(xp.mean((y0 / scale) ** 2))
    v0 = velocity(f0, y0)
    d1 = xp.sqrt(xp.mean((v0 / scale) ** 2))
    h0 = xp.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6, 0.01 * d0 / xp.where(d1 == 0.0, 1.0, d1))
    h0 = xp.minimum(xp.minimum(h0, abs(t1 - t0)), max_step)[()]
    direction = xp.where(t1 >= t0, 1.0, -1.0)[()]
    y1 = system.move(direction * h0 * f0, y0)
    f1 = system.f(t0 + direction * h0, y1)
    d2 = xp.sqrt(xp.mean(((velocity(f1, y1) - v0) / scale) ** 2)) / h0
    p = method.error_order + 1
    big = xp.maximum(d1, d2)
    flat = big <= 1e-15
    h1 = xp.where(flat, xp.maximum(1e-6, h0 * 1e-3), (0.01 / xp.where(flat, 1.0, big)) ** (1.0 / p))
    h = xp.minimum(xp.minimum(100 * h0, h1), max_step)
    return xp.where(xp.isfinite(d2), h, h0)[()]  # a non-finite probe: keep h0


def _locate_nonfinite(method, system, t, y, h) -> str:
    """Replay a step whose result is not finite with a checking generator, to name the time."""
    found = []

    def checked(tt, yy):
        xi = np.asarray(system.generator(tt, yy), dtype=float)
        if not np.all(np.isfinite(xi)) and not found:
            found.append(tt)
        return xi

    replay = System(checked, system.action, system.coordinates, kind=system.kind)
    method.step(replay, t, y, h)
    system.nfev += replay.nfev
    if found:
        return f"generator returned NaN or inf at t = {float(found[0])!r}"
    return (f"the state became NaN or inf in the step from t = {float(t)!r} to {float(t + h)!r} "
            "(the step may be too large for the group's coordinate map)")
