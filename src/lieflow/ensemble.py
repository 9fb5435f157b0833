"""Many trajectories at once: :func:`solve_ensemble`.

One method, action and step grid; ``N`` initial values and/or ``N`` parameter sets. On
the NumPy backend the batch is one array: the group kernels broadcast over leading axes,
so each step is the same handful of array operations for every ``N`` (the generator is
called with the whole batch). On the JAX backend (extra ``lieflow[jax]``) the step of one
trajectory is ``jax.vmap``-ed and the steps run as one compiled ``lax.scan``.

This module imports JAX only when ``backend="jax"`` is asked for.
"""

from __future__ import annotations

import numpy as np

from . import jax_runtime as rt
from .compiled import march
from .grid import time_grid
from .methods import GeneratorError, System
from .outcomes import Outcome
from .problem import bind
from .result import EnsembleSolution
from .groups.base import default_tol
from .validation import check_callable, check_not_traced, check_span, resolve_backend


def solve_ensemble(generator, y0s, t_span, h=None, method="rkmk4", action=None, coordinates="exp",
                   args=None, backend="numpy", n_steps=None, save="all", args_axis=0,
                   check=True, tol=None, unroll=1, devices=None, points=None,
                   block=64) -> EnsembleSolution:
    """Integrate ``N`` trajectories with fixed steps; the leading axis of ``y0s`` is ``N``.

    Parameters
    ----------
    generator : callable
        ``generator(t, y)`` or, with ``args``, ``generator(t, y, args)``. On the NumPy
        backend it gets the whole batch ``y`` of shape ``(N, *point_shape)`` (and the
        batched ``args``) and returns ``(N, dim)``; write it with ``...`` indexing
        (``y[..., 2, 1]``, ``np.swapaxes(y, -1, -2)``). On the JAX backend it gets one
        trajectory's point and parameters (``jax.vmap``), and must be traceable. A
        generator written with :func:`lieflow.array_namespace` and ``...`` indexing serves
        both.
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
        trajectory); with ``args_axis=None`` they are shared by all trajectories. On the
        JAX backend ``args_axis`` may also be a pytree prefix of ``args``, as for
        ``jax.vmap``'s ``in_axes``, and the generator sees one trajectory's parameters; on
        the NumPy backend it gets ``args`` as given (batched leaves whole), alongside the
        whole batch of points.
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
        device of the default backend; padded to a multiple of their number). JAX sees
        a CPU as one device that runs on one core: to use ``k`` cores, start Python with
        ``XLA_FLAGS=--xla_force_host_platform_device_count=k`` (2 on a 2-core machine
        halves the time). Pass ``jax.devices()[:1]`` to keep everything on one device.
    block : int
        JAX with ``save="final"``: each device integrates its trajectories in blocks of
        this many (all steps of one block, then the next), which keeps a block's arrays
        in cache (the default was the fastest measured on a CPU: ``benchmarks/README.md``).
        On a GPU pass a large value (e.g. ``block=N``) to keep the whole batch in flight.

    Returns
    -------
    EnsembleSolution
        ``y.shape == (len(t), N) + point_shape``; NumPy arrays, or JAX arrays on the JAX
        backend. ``nfev`` counts evaluations per trajectory.
    """
    check_not_traced(y0s, t_span, h, args)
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
    if y0_np.shape[0] == 0:
        raise ValueError("y0s holds no trajectories (leading axis of length 0)")
    action, method, coords = bind(action, method, coordinates, batch_shape=y0_np.shape[:1])
    kind = _point_kind(action, y0_np, points)
    if check:
        _check_points(action, kind, y0_np, default_tol(y0s) if tol is None else tol)
    if backend == "jax":
        return _ensemble_jax(generator, y0s, t, method, action, coords, kind, args, args_axis,
                             save, unroll, devices, block)
    return _ensemble_numpy(generator, y0_np, t, method, action, coords, kind, args, save)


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
    if not np.all(np.isfinite(y0s)):
        raise ValueError("y0s contains NaN or inf")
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


def _ended(t, y, nfev, method, backend, outcome=Outcome.COMPLETED, **facts):
    """The :class:`~lieflow.result.EnsembleSolution` of one run (its message says when the
    JAX backend ran in float32)."""
    note = rt.precision_note(y) if backend == "jax" else ""
    return EnsembleSolution(t=t, y=y, nfev=nfev, outcome=outcome,
                            message=outcome.message(**facts) + note, method=method.name,
                            backend=backend)


def _nonfinite(finite, when):
    """The facts of :data:`~lieflow.outcomes.Outcome.TRAJECTORIES_NONFINITE` from the
    per-trajectory mask ``finite`` (``(N,)``)."""
    bad = np.flatnonzero(~finite)
    return dict(count=bad.size, n=finite.size, index=int(bad[0]), when=when)


def _ensemble_numpy(generator, y0, t, method, action, coords, kind, args, save):
    """The whole batch as one array through the NumPy steps (the generator sees it all)."""
    n = y0.shape[0]
    system = System(generator, action, coords, batch_shape=(n,), kind=kind, args=args)
    ys, y, f0, done = [y0], y0, None, 0  # done: completed steps
    outcome, facts = Outcome.NOTHING_TO_DO if len(t) == 1 else Outcome.COMPLETED, {}
    for k in range(len(t) - 1):
        try:
            result = method.step(system, t[k], y, t[k + 1] - t[k], f0)
        except GeneratorError as err:
            outcome, facts = err.outcome, err.facts
            break
        finite = np.isfinite(result.y.reshape(n, -1)).all(axis=1)
        if not finite.all():
            outcome = Outcome.TRAJECTORIES_NONFINITE
            facts = _nonfinite(finite, f"in the step from t = {float(t[k])!r} to {float(t[k + 1])!r}")
            break
        y, f0, done = result.y, result.f_new, k + 1
        if save == "all":
            ys.append(y)
    if save == "all" or len(t) == 1:
        tt, yy = t[: done + 1], np.stack(ys)
    else:
        tt, yy = np.array([t[0], t[done]]), np.stack([y0, y])
    return _ended(tt, yy, system.nfev, method, "numpy", outcome, **facts)


def _ensemble_jax(generator, y0s, t, method, action, coords, kind, args, args_axis, save, unroll,
                  devices, block):
    """The trajectories vmapped and compiled, split over ``devices``, in blocks (``save="final"``)."""
    jax = rt.load()
    jnp = jax.numpy
    y0 = rt.float_array(y0s)
    n, t_j = y0.shape[0], jnp.asarray(t)
    if len(t) == 1:
        return _ended(t_j, y0[None], 0, method, "jax", Outcome.NOTHING_TO_DO)
    args_key, batched, shared = _split_args(jax, args, args_axis if args is not None else None, n)
    collect = save == "all"
    devices = list(jax.local_devices() if devices is None else devices)
    y0_run, batched, shared = _layout(jax, y0, batched, shared, devices, collect, block)
    run = rt.cached(_compiled_ensemble, generator, method, action, coords, kind, args_key,
                    int(unroll), collect)
    out = run(y0_run, t_j, batched, shared)
    nfev = method.fevals * (len(t) - 1) + int(method.fsal)
    if collect:
        return _collected(jnp.concatenate([y0[None], out[:, :n]]), t, nfev, method)
    out = out.reshape((-1,) + y0.shape[1:])[:n]
    finite = np.asarray(jnp.isfinite(out.reshape(n, -1)).all(axis=1))
    ends, ys = jnp.asarray([t[0], t[-1]]), jnp.stack([y0, out])
    if finite.all():
        return _ended(ends, ys, nfev, method, "jax")
    return _ended(ends, ys, nfev, method, "jax", Outcome.TRAJECTORIES_NONFINITE,
                  **_nonfinite(finite, f"before t = {float(t[-1])!r} (save='all' locates the step)"))


def _collected(ys, t, nfev, method):
    """The result of a ``save="all"`` JAX run, ``ys`` ``(K, N, ...)``, cut before the first
    step in which a trajectory left the finite numbers."""
    jnp = rt.load().numpy
    finite = np.asarray(jnp.isfinite(ys.reshape(ys.shape[0], ys.shape[1], -1)).all(axis=2))
    ok = finite.all(axis=1)
    t_j = jnp.asarray(t)
    if ok.all():
        return _ended(t_j, ys, nfev, method, "jax")
    k = int(np.argmin(ok))
    facts = _nonfinite(finite[k], f"in the step from t = {float(t[k - 1])!r} to {float(t[k])!r}")
    return _ended(t_j[:k], ys[:k], nfev, method, "jax", Outcome.TRAJECTORIES_NONFINITE, **facts)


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


def _compiled_ensemble(generator, method, action, coords, kind, args_key, unroll, collect):
    """A jitted ``(y0s, t, batched, shared) -> states``: :func:`lieflow.compiled.march`
    vmapped over the trajectories (the batch rides in the scan's carry); with ``collect``
    the states of every step, time first, else the final states of blocks of trajectories
    (leading axis) mapped one after the other (``lax.map``), each block kept in cache."""
    jax = rt.load()

    def one(y0, batched, t, shared):
        system = rt.JaxSystem(generator, action, coords, kind=kind,
                              args=_merge(jax, args_key, batched, shared))
        out = march(system, method, y0, t, unroll, collect)
        return out.states if collect else out.final

    # the scan stacks states with the batch second: keep it there (time first, no transpose)
    marched = jax.vmap(one, in_axes=(0, 0, None, None), out_axes=1 if collect else 0)

    def run(y0s, t, batched, shared):
        if collect:
            return marched(y0s, batched, t, shared)
        return jax.lax.map(lambda blk: marched(blk[0], blk[1], t, shared), (y0s, batched))

    return rt.jit(run)
