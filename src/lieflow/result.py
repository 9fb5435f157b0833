"""The results of the solvers, each built once (keyword-only) and never changed after.

Conventions follow ``scipy.integrate.solve_ivp`` where they apply (``t``, ``y``,
``nfev``, ``success``, ``status``, ``message``, ``sol``, ``t_events``, ``y_events``),
except that ``y`` is time-first: ``y[k]`` is the state at ``t[k]``. ``success`` and
``status`` are read from the :class:`~lieflow.outcomes.Outcome`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .outcomes import Outcome


@dataclass(frozen=True, kw_only=True)
class Ended:
    """What every result has: the stored times and states, the evaluations, how the run
    ended (``outcome``, and ``success`` and ``status`` read from it), the message and the
    method's name."""

    t: Any
    y: Any
    nfev: int
    outcome: Outcome
    message: str
    method: str = ""

    @property
    def success(self) -> bool:
        return self.outcome.success

    @property
    def status(self) -> int:
        return self.outcome.status


@dataclass(frozen=True, kw_only=True)
class Solution(Ended):
    """Result of :func:`lieflow.solve`.

    Attributes
    ----------
    t : (K,) array
        Times of the stored states (the steps, or ``t_eval``).
    y : array of shape ``(K, *point_shape)``
        States, time first.
    nfev : int
        Generator evaluations.
    outcome : Outcome
        How the solve ended (:class:`lieflow.outcomes.Outcome`).
    message : str
        What happened, at what time, and what to do.
    method : str
    sol : callable or None
        With ``dense_output=True``: ``sol(t)`` gives points on the manifold.
    t_events, y_events : list of arrays or None
        Per event function, the times and states where it fired.
    n_steps, n_rejected : int
    success : bool
        ``outcome.success``: the end of the interval or a terminal event was reached.
    status : int
        ``outcome.status``: 0 reached the end; 1 stopped at a terminal event; -1 failed
        (generator raised or returned NaN/inf, step size underflow, ``max_steps``).
    """

    sol: Any = None
    t_events: list | None = None
    y_events: list | None = None
    n_steps: int = 0
    n_rejected: int = 0

    def __repr__(self):
        return (f"{type(self).__name__}(method={self.method!r}, success={self.success}, "
                f"steps={self.n_steps}, nfev={self.nfev}, t=[{self.t[0]:g} .. {self.t[-1]:g}], "
                f"message={self.message!r})")


@dataclass(frozen=True, kw_only=True)
class EnsembleFailure:
    """Trajectories of an ensemble that did not reach ``t1``, and why.

    Attributes
    ----------
    indices : (m,) int array
        Their indices in ``y0s`` (ascending).
    reason : str
        The message of the run that ended them (the time and what to do).
    """

    indices: Any
    reason: str


@dataclass(frozen=True, kw_only=True)
class EnsembleSolution(Ended):
    """Result of :func:`lieflow.solve_ensemble`.

    Attributes
    ----------
    t : (K,) array
        Times of the stored states: every step (``save="all"``) or ``(t0, t_end)``
        (``save="final"``).
    y : array of shape ``(K, N, *point_shape)``, or None
        States, time first, then trajectories; None with ``reduce``, whose result is
        ``reduced`` instead.
    nfev : int
        Generator evaluations per trajectory (of those that reached ``t1``).
    outcome : Outcome
    message : str
    method, backend : str
    workers : int
        How many ran the trajectories at once: processes (NumPy), devices (JAX) or the
        Dask cluster's worker threads.
    chunks : int
        How many pieces the ensemble was solved in.
    failures : tuple of EnsembleFailure
        The trajectories that did not reach ``t1``, with the reason, none left out.
    reduced : object
        With ``reduce``: its ``finish`` of the combined chunks.
    success, status : bool, int
        As for :class:`Solution`: status 0 reached ``t1``; -1 failed (a trajectory
        became NaN/inf, or the generator raised): the steps before the failing one are
        kept (see :func:`lieflow.solve_ensemble` for a run in several chunks).
    """

    backend: str = "numpy"
    workers: int = 1
    chunks: int = 1
    failures: tuple = ()
    reduced: Any = None

    def __repr__(self):
        size = "reduced" if self.y is None else self.y.shape[1]
        return (f"EnsembleSolution(method={self.method!r}, backend={self.backend!r}, "
                f"trajectories={size}, stored={len(self.t)}, workers={self.workers}, "
                f"chunks={self.chunks}, success={self.success}, message={self.message!r})")


@dataclass(frozen=True, kw_only=True)
class Linearization(Ended):
    """Result of :func:`lieflow.linearize`: a fixed-step solve and its tangent linearisation.

    Attributes
    ----------
    t : (K,) array
        Times: every step (``save="all"``) or ``(t0, t_end)`` (``save="final"``).
    y : array of shape ``(K, *point_shape)``
        The nominal states, time first.
    Phi : array of shape ``(K, dim, dim)``
        State-transition matrices: ``d(t[k]) = Phi[k] d(t0)`` to first order, ``d`` the
        perturbation in ``perturbation``'s convention; ``Phi[0]`` is the identity.
    P : array of shape ``(K, dim, dim)`` or None
        Covariances of ``d``, when ``P0`` was given.
    F : array of shape ``(K - 1, dim, dim)`` or None
        Each step's derivative with respect to ``d`` (``save="all"``).
    G : array of shape ``(K - 1, dim, m)`` or None
        Each step's derivative with respect to the noise input held over it.
    perturbation : {"right", "left"}
        ``"right"``: ``y = ybar exp(d)`` (left-invariant error ``ybar^{-1} y``);
        ``"left"``: ``y = exp(d) ybar`` (right-invariant error ``y ybar^{-1}``).
    nfev : int
        Evaluations of the generator, each at one point: the nominal solve's, and on
        NumPy the ``4 (dim + m)`` perturbed points of each stage of each step (batched or
        not), on JAX one forward-mode lane per direction (``dim + m``) and stage.
    outcome, message, method, success, status :
        As for :class:`Solution`.
    """

    Phi: Any
    P: Any = None
    F: Any = None
    G: Any = None
    perturbation: str = "right"

    def __repr__(self):
        return (f"Linearization(method={self.method!r}, perturbation={self.perturbation!r}, "
                f"stored={len(self.t)}, success={self.success}, message={self.message!r})")
