"""Many trajectories at once: :func:`solve_ensemble`.

One method, action and step grid; ``N`` initial values and/or ``N`` parameter sets. On
the NumPy backend the batch is one array: the group kernels broadcast over leading axes,
so each step is the same handful of array operations for every ``N`` (the generator is
called with the whole batch). On the JAX backend (extra ``lieflow[jax]``) the step of one
trajectory is ``jax.vmap``-ed and the steps run as one compiled ``lax.scan``.

This module imports JAX only when ``backend="jax"`` is asked for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from . import chunking
from . import jax_runtime as rt
from .compiled import march, speculates
from .grid import time_grid
from .groups import coefficients
from .methods import GeneratorError, System
from .outcomes import Outcome
from .problem import bind
from .result import EnsembleFailure, EnsembleSolution
from .groups.base import default_tol
from .validation import (check_callable, check_count, check_not_traced, check_span,
                         resolve_backend)

#: The NumPy backend forks a process per core only where each gets at least ``MIN_CHUNK``
#: trajectories (a step's cost is per array operation, so smaller batches gain little)
#: and ``MIN_WORK`` trajectory-steps (about a second of one core's work: forking the
#: processes and collecting their states measured about 0.4 s per run on 2 cores, so
#: 600 one-second multirotor flights ran 0.94 times as fast on both cores as on one, and
#: 2048 ten-second flights 1.84 times; ``benchmarks/ensemble_scaling.py``).
MIN_CHUNK = 256
MIN_WORK = 100_000


def solve_ensemble(generator, y0s, t_span, h=None, method="rkmk4", action=None, coordinates="exp",
                   args=None, backend="numpy", n_steps=None, save="all", args_axis=0,
                   check=True, tol=None, unroll=1, devices=None, points=None,
                   block=64, workers=None, chunk_size=None, client=None, reduce=None,
                   store=None, progress=False, retries=2) -> EnsembleSolution:
    """Integrate ``N`` trajectories with fixed steps; the leading axis of ``y0s`` is ``N``.

    Parameters
    ----------
    generator : callable
        ``generator(t, y)`` or, with ``args``, ``generator(t, y, args)``. On the NumPy
        backend it gets a batch ``y`` of shape ``(n, *point_shape)`` (all trajectories, or
        one chunk's, with the matching rows of batched ``args``) and returns ``(n, dim)``;
        write it with ``...`` indexing (``y[..., 2, 1]``, ``np.swapaxes(y, -1, -2)``). On
        the JAX backend it gets one trajectory's point and parameters (``jax.vmap``), and
        must be traceable. A generator written with :func:`lieflow.array_namespace` and
        ``...`` indexing serves both.
    y0s : array_like of shape ``(N, *point_shape)``
        Initial values (leading axis = trajectories). To share one initial value among
        ``N`` parameter sets, pass ``np.broadcast_to(y0, (N,) + y0.shape)``.
    t_span : (t0, t1)
    h : float, optional
        Fixed step (the last one shortened to land on ``t1``, as in :func:`lieflow.solve`).
    n_steps : int, optional
        Instead of ``h``: this many equal steps.
    method, action, coordinates :
        As for :func:`lieflow.solve` (embedded methods run at fixed steps here).
    args : pytree, optional
        Parameters: with ``args_axis=0`` every leaf has leading axis ``N`` (one set per
        trajectory); with ``args_axis=None`` they are shared by all trajectories;
        ``args_axis`` may also be a pytree prefix of ``args`` (dicts, lists, tuples), as
        for ``jax.vmap``'s ``in_axes``. On the JAX backend the generator sees one
        trajectory's parameters; on the NumPy backend it gets ``args`` with the batched
        leaves cut to the trajectories of its batch.
    backend : {"numpy", "jax", None}
        None picks JAX when ``y0s`` is a JAX array (:func:`lieflow.validation.resolve_backend`).
    save : {"all", "final"}
        Store every step, or only the initial and final states (``10^5`` trajectories of
        SO(3) over 1000 steps would need 7 GB stored in full).
    check : bool
        Verify that every initial value lies on the manifold (to ``tol``; default as for
        :func:`lieflow.solve`).
    points : {None, "elements", "vectors"}
        What the trajectories' points are, when their shape does not say: ``y0s`` shaped
        like one group element (e.g. ``(3, 3)`` under ``LeftAction(SO3)``) is refused as
        ambiguous unless ``points="vectors"``.
    unroll : int
        JAX only: steps per iteration of the compiled loop.
    devices : list of jax.Device, optional
        JAX only: the trajectories are split evenly over these (default: every local
        device of the default backend; padded to a multiple of their number). lieflow asks
        JAX for one CPU device per core when it first imports it (opt out with
        ``LIEFLOW_CPU_DEVICES=1`` or an ``XLA_FLAGS`` of your own:
        :func:`lieflow.jax_runtime.load`); pass ``jax.devices()[:1]`` to keep everything
        on one device.
    block : int
        JAX with ``save="final"``: each device integrates its trajectories in blocks of
        this many (all steps of one block, then the next), which keeps a block's arrays
        in cache (the default was the fastest measured on a CPU: ``benchmarks/README.md``).
        On a GPU pass a large value (e.g. ``block=N``) to keep the whole batch in flight.
    workers : int, optional
        On one machine, how many run at once: default every core. NumPy: processes forked
        from this one, each solving chunks of the batch (where each gets ``MIN_CHUNK =
        256`` trajectories and ``MIN_WORK = 10^5`` trajectory-steps; a smaller run stays
        in one process, where it is faster), except in a process
        that imported JAX, which cannot fork safely (there, ``backend="jax"`` uses every
        core); JAX: the first ``workers`` devices. ``workers=1``: one process, one device. The result's
        ``workers`` says how many ran. Ignored with ``client``.
    chunk_size : int, optional
        Trajectories per chunk (default: the batch split evenly over the workers; with
        ``client``, four chunks per worker thread). Each chunk is one batch; the states
        do not depend on it (bit for bit on NumPy).
    client : dask.distributed.Client or str, optional
        Solve the chunks on this Dask cluster (an address ``"tcp://host:port"`` is
        connected to and closed after); extra ``lieflow[dask]``. See
        :func:`lieflow.distributed.executor`. The result holds NumPy arrays.
    reduce : Reducer, optional
        Instead of the states, a summary: ``reduce.chunk(sol, start)`` is applied to each
        chunk's result where it was solved (``sol.t``, ``sol.y`` of that chunk, ``start``
        the index of its first trajectory), and the partial results are folded with the
        associative ``reduce.combine`` in chunk order, then ``reduce.finish``; the
        result's ``reduced`` is that and its ``y`` is None. Ready reducers are in
        :mod:`lieflow.reducers` (moments, extrema, histograms, crossing times). With
        ``save="final"`` the reducer sees the initial and final states only.
    store : str or path-like, optional
        A folder (created if missing; ``~`` is expanded) where each chunk that ran to
        ``t1`` is saved (``.npz``); run again with the same ``store`` and the chunks found
        there are read, not solved (resume an interrupted run; a chunk whose generator
        raised is not saved, so it is solved again). A folder holding another run is
        refused: one of other initial values, parameters, grid, method, action,
        coordinates, backend, ``save``, chunk size (the default one depends on the number
        of workers: give ``chunk_size`` to resume with other workers) or reducer (its type
        and settings, its functions by their code). The generator's code is not compared:
        use a new folder when it changes. A folder of other files is refused.
    progress : bool
        A progress bar (tqdm) over the chunks.
    retries : int
        With ``client``: how many times Dask reruns a chunk whose task raised outside the
        solve (an import or a pickling error on a worker, say; a chunk on a worker that
        died is rerun elsewhere by Dask in any case). A generator that raises mid-run is
        not retried: it ends its chunk, whose trajectories are then in ``failures`` (and,
        with ``store``, solved again on the next run).

    Returns
    -------
    EnsembleSolution
        ``y.shape == (len(t), N) + point_shape``; NumPy arrays, or JAX arrays on the JAX
        backend in one chunk. ``nfev`` counts evaluations per trajectory; ``workers`` and
        ``chunks`` say how it ran.

    Notes
    -----
    A trajectory that leaves the finite numbers is lost alone: its states are NaN after
    the step where it did, the others run to ``t1``, and ``failures`` lists it with that
    step (success=False; on NumPy and JAX alike, and whatever the chunking). A generator
    that raises ends the chunk it ran in: in one chunk, the result keeps the steps before
    it (the message names the time); in several, the other chunks run to their end, the
    states of that chunk are NaN after its last finite step, and ``failures`` lists its
    trajectories with the reason (never dropped silently). Reducers see every trajectory
    in its place, a lost one as NaN after its last finite step (that of its chunk when the
    generator raised): :class:`~lieflow.reducers.Moments` and ``Extrema`` leave it out,
    ``Histogram`` counts it apart, ``Gather`` keeps it as NaN.
    """
    check_not_traced("lf.solve_ensemble", y0s, t_span, h, args)
    backend = resolve_backend(backend, y0s)
    if save not in ("all", "final"):
        raise ValueError(f"save must be 'all' or 'final'; got {save!r}")
    check_callable(generator, "generator", "generator(t, y)")
    t0, t1 = check_span(t_span)
    try:
        t = time_grid(t0, t1, h, n_steps)
    except ValueError as err:
        raise ValueError(f"{err}; ensembles run at fixed steps") from None
    y0_np = np.array(y0s, dtype=float)
    if y0_np.ndim < 2:
        raise ValueError(f"y0s must have a leading trajectory axis, (N, *point_shape); got shape "
                         f"{y0_np.shape}")
    n = y0_np.shape[0]
    if n == 0:
        raise ValueError("y0s holds no trajectories (leading axis of length 0)")
    action, method, coords = bind(action, method, coordinates, batch_shape=y0_np.shape[:1])
    kind = _point_kind(action, y0_np, points)
    if check:
        _check_points(action, kind, y0_np, default_tol(y0s) if tol is None else tol)
    if isinstance(retries, bool) or not isinstance(retries, (int, np.integer)) or retries < 0:
        raise ValueError(f"retries must be an int >= 0; got {retries!r}")
    if isinstance(reduce, type):
        raise TypeError(f"reduce takes a reducer, an instance: {reduce.__name__}(...), not the "
                        f"class {reduce.__name__}")
    if reduce is not None and not all(callable(getattr(reduce, name, None))
                                      for name in ("chunk", "combine", "finish")):
        raise TypeError("reduce must have the methods chunk(sol, start), combine(a, b) and "
                        "finish(partial): see lieflow.reducers")
    if getattr(reduce, "needs_steps", False) and save != "all":
        raise ValueError(f"{type(reduce).__name__} needs every step stored: pass save='all'")
    if args is not None:
        _check_axes(args, args_axis, n)
    solver = ChunkSolver(generator=generator, t=t, method=method, action=action, coords=coords,
                         kind=kind, args_axis=args_axis if args is not None else None, save=save,
                         backend=backend, unroll=check_count(unroll, "unroll"), block=block,
                         devices=None,
                         reduce=reduce, to_numpy=client is not None,
                         x64=backend == "jax" and bool(rt.load().config.jax_enable_x64))
    if client is not None:
        from .distributed import executor  # imports Dask

        execute, workers, size = executor(client, n, chunk_size, int(retries))
    else:
        execute, workers, size = _local_plan(backend, n, len(t) - 1, workers, chunk_size, devices)
        if backend == "jax":
            solver = replace(solver, devices=_devices(devices, workers))
    whole = y0s if backend == "jax" and size >= n else y0_np
    tasks = [_task(whole, args, solver.args_axis, a, b, size if backend == "jax" else b - a)
             for a, b in chunking.bounds(n, size)]
    if store is not None:
        # what the store can know of the run: not the generator (give a new folder when
        # it changes); the reducer by its type and settings (chunking.fingerprint)
        store = chunking.Store(store, chunking.fingerprint(
            y0_np, *_leaves(args), t, method.name, backend, save, size, args_axis, action,
            type(coords).__name__, reduce))
    parts = chunking.run(solver, tasks, execute, t, store, progress)
    return chunking.combine(parts, t, save, n, reduce, workers)


def _check_axes(args, axis, n, where="args"):
    """Every leaf of ``args`` batched by ``axis`` (an int, None, or a pytree prefix of
    ``args``, as ``jax.vmap``'s ``in_axes``) has ``n`` entries (one per trajectory) along
    its axis; a ``ValueError`` naming the leaf, or the key of ``axis`` that ``args`` lacks."""
    if axis is None:
        return
    if isinstance(axis, bool) or not isinstance(axis, (int, dict, list, tuple)):
        raise ValueError(f"args_axis={axis!r} is not an int, None or a pytree prefix of args")
    if isinstance(axis, dict):
        missing = sorted(set(axis) - set(args)) if isinstance(args, dict) else None
        if missing is None or missing:
            raise ValueError(f"args_axis has the keys {sorted(axis)}, which are not a prefix of "
                             f"{where}" + (f" (it has no {missing})" if missing else
                                           f" (not a dict: {type(args).__name__})"))
        for key, value in args.items():
            _check_axes(value, axis.get(key), n, f"{where}[{key!r}]")
        return
    if isinstance(axis, (list, tuple)):
        if not isinstance(args, (list, tuple)) or len(args) != len(axis):
            raise ValueError(f"args_axis={axis!r} is not a prefix of {where}")
        for i, (value, ax) in enumerate(zip(args, axis)):
            _check_axes(value, ax, n, f"{where}[{i}]")
        return
    for name, leaf in _named_leaves(args, where):
        shape = np.shape(leaf)
        if not -len(shape) <= axis < len(shape) or shape[axis] != n:
            raise ValueError(f"{name} has shape {shape}: with args_axis={axis} each "
                             f"leaf needs one row per trajectory ({n}, the length of y0s) along "
                             f"axis {axis}, or pass args_axis=None to share the parameters "
                             "among all trajectories")


def _local_plan(backend, n, steps, workers, chunk_size, devices):
    """``(execute, workers, chunk size)`` of a run on this machine (see :func:`solve_ensemble`)."""
    if workers is not None:
        workers = check_count(workers, "workers")
    if chunk_size is not None:
        chunk_size = check_count(chunk_size, "chunk_size")
    if backend == "jax":
        if workers is None and devices is None:
            rt.warn_devices_once()
        available = len(rt.load().local_devices() if devices is None else devices)
        used = min(available if workers is None else min(workers, available), n)
        return chunking.serial, used, chunk_size or n
    if not chunking.forkable():
        used = 1
    elif workers is None:
        used = max(1, min(chunking.available_cores(), n // MIN_CHUNK, n * steps // MIN_WORK))
    else:
        used = workers
    size = chunk_size or math.ceil(n / used)
    used = min(used, math.ceil(n / size))
    return chunking.local_executor(used), used, size


def _devices(devices, workers):
    """The JAX devices of a local run: the first ``workers`` of ``devices`` (default: the
    local devices)."""
    jax = rt.load()
    return list(jax.local_devices() if devices is None else devices)[:workers]


def _task(y0s, args, axis, start, stop, rows):
    """The :class:`~lieflow.chunking.Task` of trajectories ``[start, stop)``: ``rows``
    initial values and parameter sets, the last one repeated past ``stop`` (the JAX
    backend pads every chunk to one size, so it compiles once)."""
    index = np.minimum(np.arange(start, start + rows), stop - 1)
    whole = rows == stop - start and start == 0 and stop == len(y0s)
    take = slice(None) if whole else (slice(start, stop) if rows == stop - start else index)
    return chunking.Task(start=start, stop=stop, y0=y0s[take], args=_take(args, axis, take))


def _take(args, axis, index):
    """``args`` with its batched leaves (trajectory axis ``axis``: an int, None, or a
    pytree prefix of ``args``) cut to the trajectories ``index`` (a slice or indices)."""
    if args is None or axis is None:
        return args
    if isinstance(axis, int):
        if isinstance(args, dict):
            return {k: _take(v, axis, index) for k, v in args.items()}
        if isinstance(args, (list, tuple)):
            return _rebuild(args, [_take(v, axis, index) for v in args])
        leaf = args if hasattr(args, "shape") else np.asarray(args)
        axis = axis % leaf.ndim  # a negative axis counts from the end, as in jax.vmap
        return leaf[(slice(None),) * axis + (index,)]
    if isinstance(axis, dict) and isinstance(args, dict):
        return {k: _take(v, axis.get(k), index) for k, v in args.items()}
    if isinstance(axis, (list, tuple)) and isinstance(args, (list, tuple)) and len(axis) == len(args):
        return _rebuild(args, [_take(v, ax, index) for v, ax in zip(args, axis)])
    raise ValueError(f"args_axis={axis!r} is not an int, None or a pytree prefix of args")


def _rebuild(seq, items):
    """A list, tuple or namedtuple like ``seq`` holding ``items``."""
    return type(seq)(*items) if hasattr(seq, "_fields") else type(seq)(items)


def _leaves(args):
    """The leaves of a pytree of dicts, lists and tuples (the store's fingerprint)."""
    return [leaf for _, leaf in _named_leaves(args)]


def _named_leaves(args, where="args"):
    """``(name, leaf)`` of each leaf of a pytree of dicts, lists and tuples, named by its
    path (``args['offset']``, ``args[1]``) for messages."""
    if isinstance(args, dict):
        return [item for k, v in args.items() for item in _named_leaves(v, f"{where}[{k!r}]")]
    if isinstance(args, (list, tuple)):
        return [item for i, v in enumerate(args) for item in _named_leaves(v, f"{where}[{i}]")]
    return [] if args is None else [(where, args)]


@dataclass(frozen=True, eq=False)
class ChunkSolver:
    """Everything of one :func:`solve_ensemble` run but its trajectories: ``solver(task)``
    solves one :class:`~lieflow.chunking.Task` and returns its
    :class:`~lieflow.result.EnsembleSolution` (indices in ``failures`` counted in the
    whole ensemble; with ``reduce``, ``y`` None and ``reduced`` the chunk's partial
    result). Picklable where the generator is, for a Dask worker; there (``to_numpy``) it
    returns NumPy arrays, and JAX runs on one CPU device per worker thread and in float64
    if the caller's JAX has x64 on (``x64``)."""

    generator: object
    t: np.ndarray
    method: object
    action: object
    coords: object
    kind: str
    args_axis: object
    save: str
    backend: str
    unroll: int
    block: int
    devices: object
    reduce: object
    to_numpy: bool
    x64: bool

    def __call__(self, task):
        n = task.stop - task.start
        if self.backend == "jax":
            # on a Dask worker (to_numpy): one CPU device, and the caller's precision
            jax = rt.load(cpu_devices=1 if self.to_numpy else None)
            if self.to_numpy and self.x64:
                jax.config.update("jax_enable_x64", True)
            sol = _ensemble_jax(self.generator, task.y0, self.t, self.method, self.action,
                                self.coords, self.kind, task.args, self.args_axis, self.save,
                                self.unroll, self.devices, self.block, n, task.start)
            if self.to_numpy:
                sol = replace(sol, t=np.asarray(sol.t), y=np.asarray(sol.y))
        else:
            sol = _ensemble_numpy(self.generator, task.y0, self.t, self.method, self.action,
                                  self.coords, self.kind, task.args, self.save, task.start)
        if self.reduce is None:
            return sol
        # every trajectory is summarised, in its place: those lost are NaN after their last
        # finite step, and a chunk that stopped early (its generator raised) is NaN after
        # its last step, on the whole grid (the reducers leave NaN out, count it apart or
        # keep it, each as it says)
        grid = self.t if self.save == "all" or len(self.t) == 1 else self.t[[0, -1]]
        whole = sol if chunking.reached(sol, grid) else replace(sol, t=grid, y=chunking.on_grid(sol, grid))
        return replace(sol, y=None, reduced=self.reduce.chunk(whole, task.start))


def _point_kind(action, y0s, points):
    """What each trajectory's point is; ``y0s`` shaped like one group element is refused
    unless ``points="vectors"`` says it holds vectors (it is far more often one element
    passed where a batch belongs)."""
    G = action.group
    if points not in (None, "elements", "vectors"):
        raise ValueError(f"points must be 'elements' or 'vectors' (or None); got {points!r}")
    kind = action.point_kind(y0s[0])
    if points is None and y0s.shape == G.point_shape and kind == "vector":
        raise ValueError(
            f"y0s of shape {y0s.shape} is one {G.name} element, not a batch: pass y0s[None] for "
            f"one trajectory, np.broadcast_to(y0, (N,) + y0.shape) to share it among N "
            f"parameter sets, or points='vectors' if it holds {y0s.shape[0]} vectors of "
            f"shape {G.vector_shape}")
    if points is not None and kind != points[:-1]:
        raise ValueError(f"y0s holds points of shape {y0s.shape[1:]}, which "
                         f"{type(action).__name__}({G.name}) takes as {kind}s, not {points}")
    return kind


def _check_points(action, kind, y0s, tol):
    """Every initial value finite and, for group elements, on the group to ``tol``."""
    finite = np.isfinite(y0s.reshape(len(y0s), -1)).all(axis=1)
    if not finite.all():
        bad = np.flatnonzero(~finite)
        raise ValueError(f"y0s contains NaN or inf: {len(bad)} of its {len(y0s)} rows (the "
                         f"first: index {int(bad[0])})")
    if kind != "element":
        return
    n = y0s.shape[0]
    for label, value in action.defects(y0s).items():
        per = np.reshape(value, (n, -1)).max(axis=1)
        if per.max() > tol:
            bad = int(np.argmax(per))
            raise ValueError(f"y0s[{bad}] is not an element of {action.group.name}: {label} "
                             f"= {per[bad]:.3g} > tol = {tol:g}; project it onto the group "
                             "first, or pass check=False")


def _ended(t, y, nfev, method, backend, outcome=Outcome.COMPLETED, facts=None, failures=None):
    """The :class:`~lieflow.result.EnsembleSolution` of one batch (its message says when
    the JAX backend ran in float32); ``facts`` make the outcome's message. ``failures``
    (default: every trajectory, for a failure) lists the trajectories that did not reach
    ``t1``, as :class:`~lieflow.result.EnsembleFailure` s."""
    note = rt.precision_note(y) if backend == "jax" else ""
    message = outcome.message(**(facts or {})) + note
    if not outcome.success and failures is None:
        failures = (EnsembleFailure(indices=np.arange(y.shape[1]), reason=message),)
    return EnsembleSolution(t=t, y=y, nfev=nfev, outcome=outcome, message=message,
                            method=method.name, backend=backend, failures=failures or ())


def _lost(died, t, start, save_all):
    """The message facts and the failures of trajectories that left the finite numbers:
    ``died`` ``(N,)`` holds the step in which each did (-1: never), ``t`` the grid,
    ``start`` the index of the batch's first trajectory in the ensemble. One
    :class:`~lieflow.result.EnsembleFailure` per step in which some died; the facts fill
    :data:`~lieflow.outcomes.Outcome.TRAJECTORIES_NONFINITE`'s template."""
    def when(k):
        if not save_all:
            return f"before t = {float(t[-1])!r} (save='all' locates the step)"
        return f"in the step from t = {float(t[k])!r} to {float(t[k + 1])!r}"

    bad = np.flatnonzero(died >= 0)
    failures = []
    for k in np.unique(died[bad]):
        idx = np.flatnonzero(died == k)
        failures.append(EnsembleFailure(indices=idx + start, reason=Outcome.TRAJECTORIES_NONFINITE
                                        .describe(count=idx.size, n=died.size,
                                                  index=int(idx[0]) + start, when=when(k))))
    first = bad[np.argmin(died[bad])]
    facts = dict(count=bad.size, n=died.size, index=int(first) + start,
                 when=when(died[first]) + ("" if len(failures) == 1 else
                                           " (the first; result.failures lists each)")
                 + "; the others ran to t1")
    return facts, tuple(failures)


def _ensemble_numpy(generator, y0, t, method, action, coords, kind, args, save, start=0):
    """The whole batch as one array through the NumPy steps (the generator sees it all).

    A trajectory whose step leaves the finite numbers is held at its last finite state
    (so the generator keeps seeing finite points) while the others go on to ``t1``; its
    states after that step are NaN, and it is listed in ``failures``. A generator that
    raises ends the whole batch (it cannot say which trajectory it failed on).
    ``start``: the index of the batch's first trajectory in the ensemble."""
    n = y0.shape[0]
    system = System(generator, action, coords, batch_shape=(n,), kind=kind, args=args)
    # a mistake in the generator raises at the first chunk's first call; a later chunk's
    # failure at its first call is that chunk's (its trajectories' data, not the code)
    system.first_call_raises = start == 0
    ys, y, f0, done = [y0], y0, None, 0  # done: completed steps
    died = np.full(n, -1)
    outcome, facts = Outcome.NOTHING_TO_DO if len(t) == 1 else Outcome.COMPLETED, {}
    for k in range(len(t) - 1):
        try:
            result = method.step(system, t[k], y, t[k + 1] - t[k], f0)
        except GeneratorError as err:
            outcome, facts = err.outcome, err.facts
            break
        y_new, f0 = result.y, result.f_new
        finite = np.isfinite(y_new.reshape(n, -1)).all(axis=1)
        if not finite.all():
            died[(died < 0) & ~finite] = k
            held = died >= 0
            y_new = np.where(held.reshape((n,) + (1,) * (y.ndim - 1)), y, y_new)
            f0 = None  # the held trajectories' generator values are stale
        y, done = y_new, k + 1
        if save == "all":
            ys.append(y)
    if save == "all" or len(t) == 1:
        tt, yy = t[: done + 1], np.stack(ys)
    else:
        tt, yy = np.array([t[0], t[done]]), np.stack([y0, y])
    if not outcome.success:
        failures = (EnsembleFailure(indices=np.arange(n) + start, reason=outcome.message(**facts)),)
        return _ended(tt, yy, system.nfev, method, "numpy", outcome, facts, failures)
    if (died >= 0).any():
        stored = np.arange(len(tt)) if save == "all" else np.array([0, len(t) - 1])
        yy = np.where(_after(stored, died, yy.ndim), np.nan, yy)
        facts, failures = _lost(died, t, start, save_all=True)
        return _ended(tt, yy, system.nfev, method, "numpy", Outcome.TRAJECTORIES_NONFINITE,
                      facts, failures)
    return _ended(tt, yy, system.nfev, method, "numpy", outcome, facts)


def _after(stored, died, ndim):
    """The mask ``(K, N, 1, ...)`` of the stored states after each trajectory's failure:
    stored step ``stored[k] > died[j] >= 0`` (``stored``: the step index of each stored
    state)."""
    mask = (stored[:, None] > died[None, :]) & (died[None, :] >= 0)
    return mask.reshape(mask.shape + (1,) * (ndim - 2))


def _ensemble_jax(generator, y0s, t, method, action, coords, kind, args, args_axis, save, unroll,
                  devices, block, n=None, start=0):
    """The trajectories vmapped and compiled, split over ``devices``, in blocks
    (``save="final"``); of the rows of ``y0s`` (and batched ``args``) the first ``n``
    (default all) are the trajectories, the rest padding; ``start``: the index of the
    first in the ensemble."""
    jax = rt.load()
    jnp = jax.numpy
    y0 = rt.float_array(y0s)
    rows, t_j = y0.shape[0], rt.device_array(np.asarray(t))
    n = rows if n is None else n
    if len(t) == 1:
        return _ended(t_j, y0[None, :n], 0, method, "jax", Outcome.NOTHING_TO_DO)
    args_key, batched, shared = _split_args(jax, args, args_axis if args is not None else None, rows)
    collect = save == "all"
    devices = list(jax.local_devices() if devices is None else devices)
    y0_run, batched, shared = _layout(jax, y0, batched, shared, devices, collect, block)
    # the series-only kernels first (lieflow.jax_runtime.speculate): the same numbers
    out = rt.speculate(_compiled_ensemble,
                       (generator, method, action, coords, kind, args_key, int(unroll), collect),
                       lambda run: run(y0_run, t_j, batched, shared),
                       lambda out: bool(out[1].all() if collect else jnp.isfinite(out).all()),
                       speculates(method))
    nfev = method.fevals * (len(t) - 1) + int(method.fsal)
    y0 = y0[:n]
    if collect:
        states, finite = out
        return _collected(states[:, :n], np.asarray(finite)[:, :n], t, nfev, method, start)
    out = out.reshape((-1,) + y0.shape[1:])[:n]
    finite = np.asarray(jnp.isfinite(out.reshape(n, -1)).all(axis=1))
    ends, ys = rt.device_array(np.array([t[0], t[-1]])), jnp.stack([y0, out])
    if finite.all():
        return _ended(ends, ys, nfev, method, "jax")
    facts, failures = _lost(np.where(finite, -1, len(t) - 2), t, start, save_all=False)
    return _ended(ends, ys, nfev, method, "jax", Outcome.TRAJECTORIES_NONFINITE, facts, failures)


def _collected(ys, finite, t, nfev, method, start=0):
    """The result of a ``save="all"`` JAX run, ``ys`` ``(K, N, ...)`` and whether each
    state is finite (``finite``, NumPy ``(K, N)``): trajectories are independent under
    ``vmap``, so one that left the finite numbers stays NaN from that step on while the
    others run to ``t1``; it is listed in ``failures``."""
    t_j = rt.device_array(np.asarray(t))
    if finite.all():
        return _ended(t_j, ys, nfev, method, "jax")
    # the step in which each trajectory first left the finite numbers (-1: never)
    died = np.where(finite.all(axis=0), -1, np.argmin(finite, axis=0) - 1)
    facts, failures = _lost(died, t, start, save_all=True)
    return _ended(t_j, ys, nfev, method, "jax", Outcome.TRAJECTORIES_NONFINITE, facts, failures)


def _layout(jax, y0, batched, shared, devices, collect, block):
    """The initial values and batched parameters padded, split into blocks of ``block``
    per device (``save="final"``; with ``collect`` one batch), and placed on ``devices``."""
    n = y0.shape[0]
    k = len(devices) if n >= len(devices) else 1
    if collect:  # states are stored per step: the trajectories stay one batch
        size = -(-n // k) * k
    else:  # blocks of `block` trajectories per device, each kept in cache over all the steps
        size = min(max(int(block), 1), -(-n // k)) * k
    n_pad = -(-n // size) * size
    y0_run, batched = _pad([y0], n_pad)[0], _pad(batched, n_pad)
    if not collect:
        y0_run = y0_run.reshape((n_pad // size, size) + y0.shape[1:])
        batched = [b.reshape((n_pad // size, size) + b.shape[1:]) for b in batched]
    if k == 1:
        return jax.device_put(y0_run, devices[0]), batched, shared
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    mesh = Mesh(np.array(devices[:k]), ("trajectories",))
    split = NamedSharding(mesh, PartitionSpec(*([] if collect else [None]), "trajectories"))
    whole = NamedSharding(mesh, PartitionSpec())
    return (jax.device_put(y0_run, split), [jax.device_put(b, split) for b in batched],
            [jax.device_put(x, whole) for x in shared])


def _split_args(jax, args, axis, n):
    """``args`` as ``(key, batched, shared)``: the leaves with a trajectory axis (moved to
    axis 0) and those without, and a hashable ``key`` (tree structure and which leaves are
    batched) that :func:`_merge` rebuilds the pytree from. ``axis``: an int, None, or a
    pytree prefix of ``args`` (as ``jax.vmap``'s ``in_axes``)."""
    if args is None:
        return None, [], []
    jnp = jax.numpy
    leaves, tree = jax.tree_util.tree_flatten(args)
    if axis is None or isinstance(axis, int):
        axes = [axis] * len(leaves)
    else:
        axes = []
        jax.tree_util.tree_map(lambda ax, sub: axes.extend([ax] * len(jax.tree_util.tree_leaves(sub))),
                               axis, args, is_leaf=lambda x: x is None)
    batched, shared = [], []
    for leaf, ax in zip(leaves, axes):
        leaf = jnp.asarray(leaf)
        if ax is None:
            shared.append(leaf)
            continue
        leaf = jnp.moveaxis(leaf, ax, 0)
        if leaf.shape[0] != n:
            raise ValueError(f"args leaf of shape {leaf.shape} (trajectory axis moved first) does "
                             f"not have the {n} trajectories of y0s along args_axis={ax}; pass "
                             "args_axis=None for parameters shared by all trajectories")
        batched.append(leaf)
    return (tree, tuple(ax is not None for ax in axes)), batched, shared



def _merge(jax, key, batched, shared):
    """The pytree of :func:`_split_args` back from its leaves (None without args)."""
    if key is None:
        return None
    tree, mask = key
    b, s = iter(batched), iter(shared)
    return jax.tree_util.tree_unflatten(tree, [next(b) if m else next(s) for m in mask])


def _pad(arrays, n_pad):
    """Each array (trajectories first) padded to ``n_pad`` with copies of its last one."""
    jnp = rt.load().numpy
    return [a if a.shape[0] == n_pad else
            jnp.concatenate([a, jnp.broadcast_to(a[-1:], (n_pad - a.shape[0],) + a.shape[1:])])
            for a in arrays]


def _compiled_ensemble(generator, method, action, coords, kind, args_key, unroll, collect,
                       series=False):
    """A jitted ``(y0s, t, batched, shared) -> states``: :func:`lieflow.compiled.march`
    vmapped over the trajectories; with ``collect`` the initial states and those of every
    step, time first, with whether each is finite (``(steps + 1, N)``), else the final states of blocks of trajectories (leading axis) mapped one after the
    other (``lax.map``), each block kept in cache; ``series``: traced under
    :func:`lieflow.groups.coefficients.series_only` (:func:`lieflow.jax_runtime.speculate`).

    Inside the loop the batch is the last axis (a structure of arrays: ``(3, 3, N)`` for N
    rotations), so each component the kernels compute on (``R[..., 0, 1]``, ``u[..., 2]``)
    is one contiguous vector of the batch instead of a stride-9 gather; the public layout
    (trajectories first, time first with ``collect``) is restored by one transpose per
    block, outside the steps. Measured on Example 23 (rkmk4, one CPU device, 4096 x 300):
    642 against 742 ns per trajectory-step for the trajectories-first vmap, 205 against
    284 ns on a field of a few additions (``benchmarks/compiled.py``). The numbers are the
    same: the arithmetic of each trajectory is unchanged.
    """
    jax = rt.load()
    jnp = jax.numpy

    def one(y0, batched, t, shared):
        with coefficients.series_only(series):
            system = rt.JaxSystem(generator, action, coords, kind=kind,
                                  args=_merge(jax, args_key, batched, shared))
            out = march(system, method, y0, t, unroll, collect)
        return (out.states, out.finite) if collect else out.final

    marched = jax.vmap(one, in_axes=(-1, -1, None, None), out_axes=-1)

    def batch_last(y0s, batched):
        return jnp.moveaxis(y0s, 0, -1), [jnp.moveaxis(b, 0, -1) for b in batched]

    def run(y0s, t, batched, shared):
        if collect:  # (steps + 1, *point_shape, N) -> time first, then the trajectories;
            # finite: (steps + 1, N)
            states, finite = marched(*batch_last(y0s, batched), t, shared)
            return jnp.moveaxis(states, -1, 1), finite
        return jax.lax.map(
            lambda blk: jnp.moveaxis(marched(*batch_last(*blk), t, shared), -1, 0),
            (y0s, batched))

    return rt.jit(run)
