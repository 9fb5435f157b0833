"""Uncertainty along the flow: state-transition matrices and covariance propagation.

:func:`linearize` runs a fixed-step solve and, at every step, the derivative of the
method's *discrete* step map in tangent coordinates of the group. Write the perturbed
state as a group product with the nominal one:

* ``perturbation="right"``: ``y = ybar exp(d)`` (a body-frame error; its group error
  ``ybar^{-1} y`` is left-invariant, the invariant EKF's "left-invariant error");
* ``perturbation="left"``: ``y = exp(d) ybar`` (a spatial error; ``y ybar^{-1}`` is
  right-invariant, the "right-invariant error" of Barrau & Bonnabel, IEEE TAC 2017).

Then one step ``y_{k+1} = S_k(y_k, w_k)`` of the chosen method, with ``w_k`` the value of
an optional noise input held over the step, satisfies

    ``d_{k+1} = F_k d_k + G_k w_k + O(|d_k|^2 + |w_k|^2)``,

``F_k = dd_{k+1}/dd_k`` (``dim x dim``) and ``G_k = dd_{k+1}/dw_k`` (``dim x m``), and the
state-transition matrix of the whole solve is ``Phi_k = F_{k-1} ... F_0``:
``y(t_k; y0 exp(d)) = y(t_k) exp(Phi_k d + O(|d|^2))`` for the right perturbation.
These are the derivatives of the discrete flow that the method computes (not of the
exact flow), so a filter built on them is consistent with the integrator it runs.

The covariance of ``d`` follows the linearised recursion

    ``P_{k+1} = F_k P_k F_k^T + G_k (S / h_k) G_k^T``,

where ``S`` (``m x m``) is the power spectral density of a continuous white noise
``w(t)`` entering the generator: a step of length ``h_k`` sees the average of ``w`` over
the step, whose covariance is ``S / h_k``. For noise given per sample (the usual IMU
specification: each sample's error has covariance ``Sigma`` at sample interval
``Delta``) with one step per sample, ``S = Sigma Delta`` gives ``Sigma`` back.

How the derivatives are computed:

* ``backend="jax"``: forward-mode differentiation of the step map inside the compiled
  ``lax.scan``, one ``jvp`` vmapped over the ``dim + m`` directions (the start point's
  velocities ``y hat(e_j)`` or ``hat(e_j) y`` and the noise's unit vectors), the new
  point's tangents read in the algebra as ``vee(ybar^{-1} dY)`` or ``vee(dY ybar^{-1})``;
  exact to round-off.
* ``backend="numpy"``: the fourth-order central difference
  ``(8 (D(e) - D(-e)) - (D(2e) - D(-2e))) / (12 e)`` of the step map along each of the
  ``dim + m`` coordinate directions, ``D`` the tangent coordinates of the perturbed step
  relative to the nominal one. Its truncation error is ``O(e^4)`` and its round-off
  ``O(eps / e)``: about 1e-12 with ``e = fd_step = 1e-3``, relative to the entries of
  ``F`` (near the identity), on problems whose step map is smooth on that scale. ``G``
  has errors of the same absolute size, but its entries scale with the step ``h``, so
  relative to ``G`` they are larger (the IMU at 200 Hz: ``F`` 3e-12, ``G`` 2.5e-10, its
  smallest blocks 1e-7). The ``4 (dim + m)`` perturbed steps of many steps run as one
  batched step (:class:`_StepJacobians`); the generator is called with each step's
  points at once when it accepts batches (``vectorized=True``), else point by point.
"""

from __future__ import annotations

import dataclasses
import inspect

import numpy as np

from . import jax_runtime as rt
from ._backend import matmul, namespace
from .actions import LeftAction, RightAction
from .compiled import speculates
from .grid import time_grid
from .groups import coefficients
from .methods import GeneratorError, System
from .outcomes import Outcome
from .problem import define
from .recorder import StepFailure, locate_nonfinite
from .result import Linearization
from .validation import (check_callable, check_not_traced, check_positive, check_span,
                         resolve_backend)

PERTURBATIONS = ("right", "left")
SAVES = ("all", "final")

#: The offsets of the fourth-order central difference and their weights over ``12 e``.
_STENCIL = np.array([1.0, -1.0, 2.0, -2.0])
_WEIGHTS = np.array([8.0, -8.0, -1.0, 1.0]) / 12.0


def perturb(group, y, d, perturbation):
    """``y exp(d)`` (``"right"``) or ``exp(d) y`` (``"left"``); batched like the group."""
    return group.right_exp(y, d) if perturbation == "right" else group.left_exp(d, y)


def difference(group, ybar, y, perturbation):
    """The tangent coordinates ``d`` of ``y`` about ``ybar``: ``log(ybar^{-1} y)``
    (``"right"``) or ``log(y ybar^{-1})`` (``"left"``), so that
    ``perturb(group, ybar, d, perturbation) == y``."""
    if perturbation == "right":
        return group.log(group.compose(group.inverse(ybar), y))
    return group.log(group.compose(y, group.inverse(ybar)))


def accumulate(xp, F, G, h, Phi, P, S):
    """One step of ``Phi <- F Phi`` and ``P <- F P F^T + G (S/h) G^T`` on namespace ``xp``;
    ``P`` (and ``S``, ``G``) may be None."""
    Phi = matmul(F, Phi)
    if P is not None:
        P = matmul(matmul(F, P), F.T)
        if S is not None:
            P = P + matmul(matmul(G, S / xp.abs(h)), G.T)
    return Phi, P


def linearize(generator, y0, t_span, h=None, n_steps=None, method="rkmk4", action=None,
              coordinates="exp", perturbation="right", noise_dim=0, P0=None,
              noise_density=None, args=None, backend=None, save="all", vectorized=False,
              fd_step=1e-3, check=True, tol=None) -> Linearization:
    """A fixed-step solve with its state-transition matrices and, optionally, covariances.

    Parameters
    ----------
    generator : callable
        ``generator(t, y)`` as for :func:`lieflow.solve`; with ``args``,
        ``generator(t, y, args)``; with ``noise_dim = m > 0`` it takes the noise input
        last, ``generator(t, y, w)`` or ``generator(t, y, args, w)``, ``w`` of shape
        ``(m,)`` (zeros on the nominal solve; e.g. gyroscope and accelerometer errors
        added to the measured rates). With ``vectorized=True`` (NumPy) it is also called
        with a batch: ``y`` of shape ``(B, *point_shape)`` and ``w`` of shape ``(B, m)``,
        returning ``(B, dim)``; on the JAX backend it must be traceable.
    y0 : array_like
        Initial group element (the points must be group elements: a left or right action).
    t_span : (t0, t1)
    h, n_steps : float or int
        The fixed step, or the number of equal steps (exactly one).
    method, action, coordinates :
        As for :func:`lieflow.solve`; the action is ``lf.LeftAction(G)`` or
        ``lf.RightAction(G)``.
    perturbation : {"right", "left"}
        ``"right"``: ``y = ybar exp(d)``, the left-invariant (body-frame) error;
        ``"left"``: ``y = exp(d) ybar``, the right-invariant (spatial) error.
        ``d`` is in the group's algebra ordering (e.g. SE_2(3)'s ``(nu, rho, omega)``).
    noise_dim : int
        ``m``, the size of the generator's noise input (0: none).
    P0 : array_like of shape ``(dim, dim)``, optional
        Covariance of ``d`` at ``t0``; when given, ``P`` is propagated.
    noise_density : array_like of shape ``(m, m)``, optional
        Power spectral density ``S`` of the white noise ``w`` (see the module docstring:
        per-sample covariance times the sample interval). Needs ``P0`` and ``noise_dim``.
    args : object, optional
        Parameters of the generator, as for :func:`lieflow.solve`.
    backend : {None, "numpy", "jax"}
        ``"jax"``: the compiled path, derivatives by forward-mode differentiation.
    save : {"all", "final"}
        Keep ``Phi`` and ``P`` at every step (``(K, dim, dim)``), or only at ``t0`` and the
        end (for long runs: an hour at 200 Hz is 720 000 matrices).
    vectorized : bool
        NumPy: the generator accepts batches (see ``generator``): it is called once per
        step and stage with the ``4 (dim + m)`` perturbed points of the difference stencil
        (at one time, a float), not once per point. Either way the perturbed steps of many
        steps run as one batched step of the method (module docstring).
    fd_step : float
        NumPy: the stencil's step ``e`` in the tangent coordinates and the noise input.
    check, tol :
        As for :func:`lieflow.solve` (membership of ``y0``).

    Returns
    -------
    Linearization
        ``t``, ``y`` (the nominal solve, time-first), ``Phi`` (``Phi[k]`` maps ``d`` at
        ``t0`` to ``d`` at ``t[k]``), ``F`` and ``G`` per step (``save="all"``), ``P``
        when ``P0`` is given, and how the run ended (``success``, ``message``): a
        generator that fails mid-run keeps the steps before it.
    """
    check_not_traced("lf.linearize", y0, t_span, h, args)
    check_callable(generator, "generator", "generator(t, y)")
    if perturbation not in PERTURBATIONS:
        raise ValueError(f"perturbation must be one of {PERTURBATIONS} ('right': y = ybar exp(d), "
                         f"'left': y = exp(d) ybar); got {perturbation!r}")
    if save not in SAVES:
        raise ValueError(f"save must be one of {SAVES}; got {save!r}")
    if isinstance(noise_dim, bool) or not isinstance(noise_dim, (int, np.integer)) or noise_dim < 0:
        raise ValueError(f"noise_dim must be an int >= 0 (the size of the generator's noise "
                         f"input w); got {noise_dim!r}")
    m = int(noise_dim)
    nominal = _with_noise(generator, args, np.zeros(m)) if m else generator
    _check_signature(generator, args, m)
    t_grid = time_grid(*check_span(t_span), h, n_steps)
    step = abs(t_grid[1] - t_grid[0]) if len(t_grid) > 1 else 1.0
    problem = define(nominal, y0, t_span, step, method, action, coordinates, check, tol,
                     args=None if m else args)
    if not isinstance(problem.action, (LeftAction, RightAction)) or problem.kind != "element":
        raise ValueError("linearize needs the states to be group elements under lf.LeftAction(G) "
                         f"or lf.RightAction(G); got {problem.action!r} with {problem.kind} points")
    d = problem.action.group.dim
    P0, S = _covariances(P0, noise_density, d, m)
    fd_step = check_positive(fd_step, "fd_step")
    spec = _Spec(generator, args, m, perturbation, save)
    if resolve_backend(backend, y0) == "jax":
        return _linearize_jax(problem, spec, t_grid, P0, S)
    return _linearize_numpy(problem, spec, t_grid, P0, S, vectorized, fd_step)


def _check_signature(generator, args, m):
    """A ``TypeError`` naming how :func:`linearize` calls the generator, when Python says
    the generator does not take those arguments (checked without calling it)."""
    try:
        signature = inspect.signature(generator)
    except (TypeError, ValueError):  # a builtin or C callable: nothing to check
        return
    given = 2 + (args is not None) + (m > 0)
    try:
        signature.bind(*range(given))
    except TypeError:
        call = "generator(t, y" + (", args" if args is not None else "") + (", w" if m else "") + ")"
        hint = (f"with noise_dim={m} the noise input w ({m},) comes last" if m else
                "a generator that takes a noise input w needs noise_dim=len(w)")
        raise TypeError(f"linearize calls {call}, which {generator!r} does not accept ({hint}); "
                        f"its signature is {signature}") from None


def _covariances(P0, S, d, m):
    """``P0`` (``(d, d)``) and ``S`` (``(m, m)``) as float arrays, checked, or None."""
    if S is not None and (P0 is None or m == 0):
        raise ValueError("noise_density needs P0 (the initial covariance) and noise_dim > 0 "
                         "(the generator's noise input)")
    out = []
    for name, M, k in (("P0", P0, d), ("noise_density", S, m)):
        if M is None:
            out.append(None)
            continue
        M = np.array(M, dtype=float)
        if M.shape != (k, k) or not np.isfinite(M).all():
            raise ValueError(f"{name} must be a finite ({k}, {k}) matrix; got shape {M.shape}")
        if not np.allclose(M, M.T, rtol=1e-12, atol=0.0):
            raise ValueError(f"{name} must be symmetric (a covariance)")
        eig = np.linalg.eigvalsh(M)
        if eig[0] < -1e-12 * max(abs(eig[-1]), np.finfo(float).tiny):  # round-off allowed
            raise ValueError(f"{name} must be positive semidefinite (a covariance); its smallest "
                             f"eigenvalue is {eig[0]:.3g}")
        out.append(M)
    return tuple(out)


def _with_noise(generator, args, w):
    """``generator`` with its noise input bound to ``w``: ``(t, y) -> xi``."""
    if args is None:
        return lambda t, y: generator(t, y, w)
    return lambda t, y: generator(t, y, args, w)


class _Spec:
    """What the step maps need besides the problem: the generator as the user wrote it,
    its ``args``, the noise size, the perturbation and what to keep."""

    def __init__(self, generator, args, m, perturbation, save):
        self.generator, self.args, self.m = generator, args, m
        self.perturbation, self.save = perturbation, save

    def system(self, problem, w, system_type=System, batch_shape=()):
        """The problem's generator with noise ``w`` (``(m,)`` or ``(B, m)``) bound."""
        if self.m:
            system = system_type(_with_noise(self.generator, self.args, w), problem.action,
                                 problem.coordinates, batch_shape, problem.kind)
            system.call = ("generator(t, y" + (", args" if self.args is not None else "")
                           + f", w) with the noise input w of shape {np.shape(w)} (noise_dim = "
                           f"{self.m})")
            return system
        return system_type(self.generator, problem.action, problem.coordinates, batch_shape,
                           problem.kind, self.args)


def _directions(d, m, e):
    """The stencil's perturbations: ``(4 (d + m), d)`` tangent and ``(4 (d + m), m)`` noise
    offsets, ordered direction-major (``+e, -e, +2e, -2e`` for each direction)."""
    offsets = np.kron(np.eye(d + m), (_STENCIL * e)[:, None])  # (4(d+m), d+m)
    return offsets[:, :d], offsets[:, d:]


def _finish(problem, spec, t, ys, Phis, Ps, Fs, Gs, nfev, outcome, facts, xp=np):
    """The :class:`Linearization` of the kept steps: ``t`` (``(K,)``) and the stacked ``ys``,
    ``Phis``, ``Ps`` (or None) at those times, ``Fs``, ``Gs`` per step (or None)."""
    stack = xp.asarray if xp is not np else np.array
    return Linearization(t=xp.asarray(t), y=stack(ys), Phi=stack(Phis),
                         P=None if Ps is None else stack(Ps),
                         F=None if Fs is None else stack(Fs),
                         G=None if Gs is None or not spec.m else stack(Gs),
                         perturbation=spec.perturbation, nfev=nfev, outcome=outcome,
                         message=outcome.message(**facts), method=problem.method.name)


def _linearize_numpy(problem, spec, t, P0, S, vectorized, e):
    method, d = problem.method, problem.action.group.dim
    nominal = spec.system(problem, np.zeros(spec.m))
    jacobians = _StepJacobians(problem, spec, vectorized, e)
    y, f0, Phi, P = problem.y0, None, np.eye(d), P0
    ys, Phis, Ps, Fs, Gs = [y], [Phi], [P], [], []
    done, n, failure = 0, len(t) - 1, None
    # a block of nominal steps, then their derivatives together: the memory of a block,
    # whatever the length of the solve
    while done < n and failure is None:
        block, f0, failure = _march(method, nominal, t, done, min(done + jacobians.block, n), y, f0)
        J, unlinearised = jacobians.of(t[done:done + len(block) + 1], [y] + block)
        failure = unlinearised or failure  # the earlier of the two, when both fail
        for k, Jk in enumerate(J, start=done):
            F, G = Jk[:, :d], Jk[:, d:]
            Phi, P = accumulate(np, F, G, t[k + 1] - t[k], Phi, P, S)
            if spec.save == "all":
                Phis.append(Phi), Ps.append(P), Fs.append(F), Gs.append(G)
        if J:
            y = block[len(J) - 1]
            if spec.save == "all":
                ys.extend(block[:len(J)])
        done += len(J)
    outcome, facts = (Outcome.COMPLETED, {}) if failure is None else (failure.outcome, failure.facts)
    nfev = nominal.nfev + jacobians.nfev
    if spec.save == "final":
        return _finish(problem, spec, t[[0, done]], [ys[0], y], [Phis[0], Phi],
                       None if P0 is None else [P0, P], None, None, nfev, outcome, facts)
    return _finish(problem, spec, t[:done + 1], ys, Phis, None if P0 is None else Ps, Fs, Gs,
                   nfev, outcome, facts)


def _march(method, system, t, k0, k1, y, f0):
    """The nominal fixed steps ``k0 .. k1 - 1`` of the grid ``t`` from ``y`` (``f0``: the
    generator there, or None): ``(states, f0, failure)``, the states reached after ``y``,
    the generator at the last (first same as last), and the
    :class:`~lieflow.recorder.StepFailure` of a step that failed (None if none did)."""
    states = []
    for k in range(k0, k1):
        hk = t[k + 1] - t[k]
        try:
            r = method.step(system, t[k], y, hk, f0)
            if not np.isfinite(r.y).all():
                raise locate_nonfinite(method, system, t[k], y, hk)
        except GeneratorError as err:
            return states, f0, StepFailure.of(err)
        except StepFailure as failure:
            return states, f0, failure
        y, f0 = r.y, r.f_new
        states.append(y)
    return states, f0, None


#: Perturbed points per batched step of :class:`_StepJacobians`: the per-point cost of a
#: batched rkmk4 step on SE_2(3) (the IMU) fell from 0.15 of a one-point step at 60 points
#: to 0.014 at 6000 and 0.0136 at 30 720; past a few thousand nothing more is gained.
BLOCK_POINTS = 8192


class _BlockFailure(Exception):
    """The generator failed on the ``index``-th step of a block (``error``, a
    :class:`~lieflow.methods.GeneratorError`)."""

    def __init__(self, index, error):
        super().__init__(str(error))
        self.index, self.error = index, error


class _StepJacobians:
    """The derivatives ``J_k = [F_k, G_k]`` (``(dim, dim + m)``) of the steps of a nominal
    solve by the fourth-order central difference (module docstring), many steps at once.

    A step's derivative needs only its start ``(t_k, y_k)`` and size ``h_k``, all known once
    the nominal solve has run, so the ``4 (dim + m)`` perturbed steps of up to
    :data:`BLOCK_POINTS` / ``(4 (dim + m))`` consecutive steps are one batched step of the
    method: NumPy's per-operation cost is then spread over thousands of points (the IMU's
    hour: about 0.8 one-point steps for a step's 60 perturbed points, against 9 when they
    were batched step by step). Steps of different sizes and times share the batch through
    a change of time: the step of size ``h_k`` from ``t_k`` for the generator ``xi`` is the
    step of size 1 from 0 for ``s -> h_k xi(t_k + s h_k, .)``, which every method computes
    with the same formulas (each uses ``h`` only to scale generator values), so the
    perturbed steps differ from the nominal ones in rounding alone, which the central
    difference cancels to first order. The generator is still called once per step and
    stage with that step's points (``vectorized``) or once per point: its time is then one
    float, as :func:`lieflow.solve` gives it.
    """

    def __init__(self, problem, spec, vectorized, e):
        self.problem, self.spec, self.vectorized, self.e = problem, spec, vectorized, e
        d, m = problem.action.group.dim, spec.m
        self.deltas, self.noises = _directions(d, m, e)
        self.block = max(1, BLOCK_POINTS // len(self.deltas))
        self.nfev = 0

    def of(self, t, ys):
        """``(J, failure)``: the list of the ``J_k`` of the steps from ``ys[k]`` to
        ``ys[k + 1]`` on the grid ``t``, up to the first step whose derivative cannot be
        computed (its :class:`~lieflow.recorder.StepFailure`, else None)."""
        out, k0, n = [], 0, len(ys) - 1
        k1 = min(self.block, n)
        while k0 < n:
            try:
                J = self._block(t, ys, k0, k1)
            except _BlockFailure as failure:
                if failure.index == 0:
                    return out, StepFailure.of(failure.error)
                k1 = k0 + failure.index  # the steps before the failing one, again
                continue
            finite = np.isfinite(J).reshape(len(J), -1).all(axis=1)
            if not finite.all():
                bad = k0 + int(np.argmin(finite))
                out.extend(J[: bad - k0])
                return out, StepFailure(Outcome.SOLVER_FAILED, reason=(
                    f"the linearisation of the step from t = {float(t[bad])!r} is not finite "
                    f"(a step perturbed by fd_step = {self.e:g} left the generator's domain: "
                    f"take a smaller fd_step)"))
            out.extend(J)
            k0, k1 = k1, min(k1 + self.block, n)
        return out, None

    def _block(self, t, ys, k0, k1):
        """The ``J_k`` of steps ``k0 .. k1 - 1``, ``(k1 - k0, dim, dim + m)``."""
        group, perturbation = self.problem.action.group, self.spec.perturbation
        K, g, d = k1 - k0, len(self.deltas), group.dim
        start, end = np.array(ys[k0:k1]), np.array(ys[k0 + 1:k1 + 1])
        Y = perturb(group, np.repeat(start, g, axis=0), np.tile(self.deltas, (K, 1)), perturbation)
        system = _RescaledSteps(self, t[k0:k1], t[k0 + 1:k1 + 1] - t[k0:k1], g)
        Yn = self.problem.method.step(system, 0.0, Y, 1.0).y
        D = difference(group, np.repeat(end, g, axis=0), Yn, perturbation)
        return np.einsum("s,kjsi->kij", _WEIGHTS, D.reshape(K, g // 4, 4, d)) / self.e


class _RescaledSteps(System):
    """The perturbed points of ``K`` steps as one batch (``g`` points per step, step-major),
    each step's time rescaled to ``[0, 1]`` (:class:`_StepJacobians`): ``f(s, Y)`` is
    ``h_k xi(t_k + s h_k, Y)`` for the points of step ``k``."""

    def __init__(self, owner: _StepJacobians, t, h, g):
        problem = owner.problem
        super().__init__(None, problem.action, problem.coordinates, (len(t) * g,), problem.kind)
        self.owner, self.t, self.h, self.g = owner, t.tolist(), h.tolist(), g
        self.scale = np.repeat(h, g)[:, None]
        self.dim = problem.action.group.dim

    def evaluate(self, s, y):
        g, dim, spec, noises = self.g, self.dim, self.owner.spec, self.owner.noises
        out = np.empty((len(y), dim))
        for j, (tk, hk) in enumerate(zip(self.t, self.h)):
            tj = tk + s * hk
            try:
                if self.owner.vectorized:
                    xi = self._call(spec, tj, y[j * g:(j + 1) * g], noises, (g, dim))
                    self.owner.nfev += g  # evaluations at one point each, as in a loop
                    out[j * g:(j + 1) * g] = xi
                    continue
                for i in range(g):
                    out[j * g + i] = self._call(spec, tj, y[j * g + i], noises[i], (dim,))
                    self.owner.nfev += 1
            except GeneratorError as err:
                if self.owner.nfev == 0:  # no perturbed step has run: a mistake, not a failure
                    raise self._mistake(err, y) from err
                raise _BlockFailure(j, err) from err
        return out * self.scale

    def _mistake(self, err, y):
        """The exception for a generator that fails on its first perturbed point(s)."""
        if self.owner.vectorized:
            how = (f"with vectorized=True linearize calls generator(t, y, ...) once per step "
                   f"and stage with the {self.g} perturbed points, y of shape "
                   f"{(self.g,) + y.shape[1:]}" + (f" and w of shape {(self.g, self.owner.spec.m)}"
                                                   if self.owner.spec.m else "")
                   + f", and needs {(self.g, self.dim)} back (pass vectorized=False for a "
                   "generator of one point)")
        else:
            how = f"linearize calls it with one perturbed point of shape {y.shape[1:]}"
        kind = ValueError if err.outcome is Outcome.GENERATOR_SHAPE else TypeError
        return kind(f"{err} (its first call on a perturbed point): {how}")

    def _call(self, spec, t, y, w, expected):
        """The user's generator at one time, checked: its value as a float array."""
        try:
            if spec.m:
                xi = _with_noise(spec.generator, spec.args, w)(t, y)
            else:
                xi = spec.generator(t, y) if spec.args is None else spec.generator(t, y, spec.args)
            xi = np.asarray(xi, dtype=float)
        except Exception as err:  # the user's code failed
            raise GeneratorError(Outcome.GENERATOR_RAISED, who="generator", t=float(t),
                                 error=f"{type(err).__name__}: {err}") from err
        if xi.shape != expected:
            raise GeneratorError(Outcome.GENERATOR_SHAPE, who="generator", t=float(t),
                                 shape=xi.shape, group=self.group.name, expected=expected)
        return xi

    def f(self, s, y):
        self.nfev += 1
        return self.evaluate(s, y)


def _linearize_jax(problem, spec, t, P0, S):
    jnp = rt.load().numpy
    d, m = problem.action.group.dim, spec.m
    inputs = (rt.float_array(problem.y0), rt.device_array(np.asarray(t)), spec.args,
              rt.float_array(P0 if P0 is not None else np.zeros((d, d))),
              rt.float_array(S if S is not None else np.zeros((m, m))))
    # the series-only kernels first (lieflow.jax_runtime.speculate): the same numbers
    y, Phi, P, F, G = rt.speculate(
        _compiled_linearization,
        (spec.generator, problem.method, problem.action, problem.coordinates, problem.kind,
         spec.perturbation, m, spec.args is None, spec.save, P0 is not None, S is not None),
        lambda run: run(*inputs),
        lambda out: bool(jnp.isfinite(out[0]).all() & jnp.isfinite(out[1]).all()),
        speculates(problem.method))
    nfev = (len(t) - 1) * problem.method.fevals * (1 + d + m)
    P = None if P0 is None else P
    if spec.save == "final":
        if bool(jnp.isfinite(y).all() & jnp.isfinite(Phi).all()):
            return _finish(problem, spec, t[[0, -1]], [problem.y0, y], [jnp.eye(d), Phi],
                           None if P is None else [P0, P], None, None, nfev, Outcome.COMPLETED,
                           {}, jnp)
        # a failure: run again keeping every step, to name the step and keep those before it
        full = _linearize_jax(problem, _Spec(spec.generator, spec.args, m, spec.perturbation,
                                             "all"), t, P0, S)
        ends = jnp.array([0, len(full.t) - 1])
        return dataclasses.replace(full, t=full.t[ends], y=full.y[ends], Phi=full.Phi[ends],
                                   P=None if full.P is None else full.P[ends], F=None, G=None)
    finite = np.asarray(jnp.isfinite(y.reshape(len(t), -1)).all(axis=1)
                        & jnp.isfinite(Phi.reshape(len(t), -1)).all(axis=1))
    k = len(t) if finite.all() else int(np.argmin(finite))
    outcome, facts = Outcome.COMPLETED, {}
    if k < len(t):
        failure = locate_nonfinite(problem.method, spec.system(problem, np.zeros(m)), t[k - 1],
                                   np.asarray(y[k - 1]), t[k] - t[k - 1])
        outcome, facts = failure.outcome, failure.facts
    return _finish(problem, spec, t[:k], y[:k], Phi[:k], None if P is None else P[:k], F[:k - 1],
                   G[:k - 1], nfev, outcome, facts, jnp)


def _compiled_linearization(generator, method, action, coords, kind, perturbation, m, no_args,
                            save, with_P, with_S, series=False):
    """A jitted ``(y0, t, args, P0, S) -> (y, Phi, P, F, G)``: one ``lax.scan`` whose step
    is differentiated in forward mode along all ``dim + m`` directions at once;
    ``series``: traced under :func:`lieflow.groups.coefficients.series_only`.

    The directions enter as tangents of the step's start point (:func:`_start_tangents`,
    the velocities of :func:`perturb` at ``d = 0``) and of the noise, through one ``jvp``
    vmapped over them, so the step is evaluated once; the tangents of the new point are
    read in the algebra by :func:`_tangent_coordinates`. Differentiating ``perturb`` and
    ``difference`` themselves (``jax.jacfwd`` of their composition with the step) cost 437
    kernels and 220 us per rkmk4 step on the IMU, 18 times the solve; this, 87 kernels and
    98 us, 13 times (``benchmarks/imu.py``'s covariance part over 60 s, busy 2 cores).

    Measured and slower (rkmk4 on the IMU over 20 s, each against this path in the same
    run, busy 2 cores; kernels: the ``fusion``, ``dot`` and ``copy`` instructions of the
    loop body, 110 for this path): the step's tangent map chained stage by stage, explicit
    ``(dim, dim + m)`` tangent matrices multiplied by each primitive's local Jacobian (a
    ``jvp`` of ``f``, ``move``, ``dinv`` or ``bracket`` alone along its arguments' bases),
    exact to 1e-14 for every method: 413 kernels, 171 of them scalar (the unbatched
    primal's componentwise group kernels: each stage's coefficients in dozens of kernels),
    89 instead of 71 us per step (1.26 times; in a busier run 2.4 times, lie_euler 2.7 and
    cf4 1.7); with the move's Jacobians in closed form (``Ad_{exp(-u)}``, ``dexp_u``), 393
    kernels and 1.75 times; each primitive's tangents passed through a product with the
    identity in this path, no change; reverse mode (``jacrev`` of the step read in the
    tangent coordinates), 357 kernels and 2.7 times.

    The floor of this route on XLA:CPU (JAX 0.10): the undifferentiated rkmk4 step of the
    IMU vmapped over 16 copies of the point costs 16.6 us against 1.21 for one point
    (13.7 times; the same with the batch as the last axis), so XLA gains nothing from the
    batch here, and the 15 tangent lanes of the ``jvp`` cost 50 us per step (41 times one
    solve step; 20 s flight, busy 2 cores). A covariance at a few times the solve's cost
    needs the tangents at a fraction of a primal lane each, which no forward-mode route
    measured here reaches.
    """
    jax = rt.load()
    jnp, lax = jax.numpy, jax.lax
    group = action.group
    d = group.dim

    def run(y0, t, args, P0, S):
        spec = _Spec(generator, None if no_args else args, m, perturbation, save)
        noise = jnp.concatenate([jnp.zeros((d, m)), jnp.eye(m)])  # (d + m, m)

        def body(carry, th):
            y, Phi, P = carry

            def step(Y, w):
                with coefficients.series_only(series):
                    system = spec.system(_Problem(action, coords, kind), w, rt.JaxSystem)
                    return method.step(system, th[0], Y, th[1]).y

            starts = _start_tangents(group, y, perturbation, m)
            ys = jnp.broadcast_to(y, starts.shape)
            news, moved = jax.vmap(lambda Y, dY, dw: jax.jvp(step, (Y, jnp.zeros(m)), (dY, dw)))(
                ys, starts, noise)
            y_new = news[0]
            J = _tangent_coordinates(group, y_new, moved, perturbation).T  # (d, d + m)
            F, G = J[:, :d], J[:, d:]
            Phi, P = accumulate(jnp, F, G, th[1], Phi, P if with_P else None,
                                S if with_S else None)
            P = jnp.zeros_like(Phi) if P is None else P
            out = (y_new, Phi, P, F, G) if save == "all" else None
            return (y_new, Phi, P), out

        start = (y0, jnp.eye(d), P0)
        (y, Phi, P), out = lax.scan(body, start, (t[:-1], t[1:] - t[:-1]))
        if save == "final":
            return y, Phi, P, None, None
        ys, Phis, Ps, Fs, Gs = out
        return (jnp.concatenate([y0[None], ys]), jnp.concatenate([jnp.eye(d)[None], Phis]),
                jnp.concatenate([P0[None], Ps]), Fs, Gs)

    return rt.jit(run)


def _start_tangents(group, y, perturbation, m):
    """The tangents at ``y`` of ``perturb(group, y, d, perturbation)`` along each coordinate
    direction of ``d`` at ``d = 0`` (``y hat(e_j)`` or ``hat(e_j) y``, the group's
    velocities), then ``m`` zero tangents for the noise directions: ``(dim + m, *shape)``."""
    xp = namespace(y)
    basis = xp.eye(group.dim)
    Y = xp.broadcast_to(y, (group.dim,) + y.shape)
    tangents = (group.right_velocity(Y, basis) if perturbation == "right"
                else group.left_velocity(basis, Y))
    return xp.concatenate([tangents, xp.zeros((m,) + y.shape)])


def _tangent_coordinates(group, ybar, dY, perturbation):
    """``d/ds difference(group, ybar, Y(s), perturbation)`` at ``Y(0) = ybar`` for tangents
    ``dY = Y'(0)`` (batched over a leading axis): ``vee(ybar^{-1} dY)`` (``"right"``) or
    ``vee(dY ybar^{-1})`` (``"left"``), ``log`` having the identity as its derivative at the
    identity. For groups that store points otherwise than as matrices, the derivative of
    :func:`difference` itself."""
    if not group.matrix_points:
        jax = rt.load()
        return jax.vmap(lambda v: jax.jvp(lambda Y: difference(group, ybar, Y, perturbation),
                                          (ybar,), (v,))[1])(dY)
    xp, inverse = namespace(ybar, dY), group.inverse(ybar)
    n = inverse.shape[-1]
    # one matrix product over the flattened batch: the tangents are then computed once,
    # in their own kernel (fused into a product written as broadcast sums, each of the
    # step's tangents was recomputed for every term: 12 us per rkmk4 step on SE_2(3))
    if perturbation == "right":
        X = xp.swapaxes(xp.matmul(xp.swapaxes(dY, -1, -2).reshape(-1, n), inverse.T)
                        .reshape(dY.shape), -1, -2)
    else:
        X = xp.matmul(dY.reshape(-1, n), inverse).reshape(dY.shape)
    return group.vee(X)


class _Problem:
    """The parts of an :class:`~lieflow.problem.InitialValueProblem` a step map needs,
    inside a trace (where the checked problem itself is not at hand)."""

    def __init__(self, action, coordinates, kind):
        self.action, self.coordinates, self.kind = action, coordinates, kind


def propagate_covariance(lin: Linearization, P0, noise_density=None):
    """``P_k`` along a :class:`Linearization` kept with ``save="all"``:
    ``P_{k+1} = F_k P_k F_k^T + G_k (S / h_k) G_k^T`` (the module docstring's recursion).

    Parameters
    ----------
    lin : Linearization
    P0 : array_like of shape ``(dim, dim)``
        Covariance of the perturbation ``d`` at ``lin.t[0]`` (``lin.perturbation``'s
        convention).
    noise_density : array_like of shape ``(m, m)``, optional
        ``S``, the power spectral density of the generator's noise input.

    Returns
    -------
    ndarray of shape ``(len(lin.t), dim, dim)``
    """
    if lin.F is None:
        raise ValueError("propagate_covariance needs the steps' F and G: linearize with "
                         "save='all', or pass P0 (and noise_density) to linearize itself")
    F = np.asarray(lin.F)
    d = F.shape[-1]
    m = 0 if lin.G is None else np.asarray(lin.G).shape[-1]
    P0, S = _covariances(P0, noise_density, d, m)
    G = None if lin.G is None else np.asarray(lin.G)
    h = np.diff(np.asarray(lin.t))
    Ps, P, Phi = [P0], P0, np.eye(d)
    for k in range(len(F)):
        Phi, P = accumulate(np, F[k], None if G is None else G[k], h[k], Phi, P, S)
        Ps.append(P)
    return np.array(Ps)
