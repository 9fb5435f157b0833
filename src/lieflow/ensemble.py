"""Many trajectories at once: :func:`solve_ensemble`.

One method, action and step grid; ``N`` initial values and/or ``N`` parameter sets. On
the NumPy backend the batch is one array: the group kernels broadcast over leading axes,
so each step is the same handful of array operations for every ``N`` (the generator is
called with the whole batch). On the JAX backend (extra ``lieflow[jax]``) the step of one
trajectory is ``jax.vmap``-ed and the steps run as one compiled ``lax.scan``.

This module imports JAX only when ``backend="jax"`` is asked for.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .actions import as_action
from .coordinates import get_coordinates
from .methods import GeneratorError, System, get_method
from .solve import _check_span, _check_step, step_times

BACKENDS = ("numpy", "jax")


@dataclass
class EnsembleSolution:
    """Result of :func:`solve_ensemble`.

    Attributes
    ----------
    t : (K,) array
        Times of the stored states: every step (``save="all"``) or ``(t0, t_end)``
        (``save="final"``).
    y : (K, N, *point_shape) array
        States, time first, then trajectories.
    nfev : int
        Generator evaluations per trajectory.
    success : bool
    status : int
        0 reached ``t1``; -1 failed (a trajectory became NaN/inf, or the generator
        raised): the steps before the failing one are kept.
    message : str
    method, backend : str
    """

    t: object
    y: object
    nfev: int
    success: bool
    status: int
    message: str
    method: str = ""
    backend: str = "numpy"

    def __repr__(self):
        return (f"EnsembleSolution(method={self.method!r}, backend={self.backend!r}, "
                f"trajectories={self.y.shape[1]}, stored={len(self.t)}, success={self.success}, "
                f"message={self.message!r})")


def solve_ensemble(generator, y0s, t_span, h=None, method="rkmk4", action=None, coordinates="exp",
                   args=None, backend="numpy", n_steps=None, save="all", args_axis=0,
                   check=True, tol=1e-10, unroll=1, devices=None,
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
        generator written with ``lieflow._backend.namespace`` and ``...`` indexing serves
        both.
    y0s : array_like, (N, *point_shape)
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
    backend : {"numpy", "jax"}
    save : {"all", "final"}
        Store every step, or only the initial and final states (``10^5`` trajectories of
        SO(3) over 1000 steps would need 7 GB stored in full).
    check : bool
        Verify that every initial value lies on the manifold (to ``tol``).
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
        in cache. On a 2-core x86-64 CPU (Example 23, rkmk4) 64 per device was fastest,
        5-15% ahead of 128-512 and 20-25% ahead of one batch of 10^4. On a GPU pass a
        large value (e.g. ``block=N``) to keep the whole batch in flight.

    Returns
    -------
    EnsembleSolution
        ``y.shape == (len(t), N) + point_shape``; NumPy arrays, or JAX arrays on the JAX
        backend. ``nfev`` counts evaluations per trajectory.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}; got {backend!r}")
    if save not in ("all", "final"):
        raise ValueError(f"save must be 'all' or 'final'; got {save!r}")
    if not callable(generator):
        raise TypeError(f"generator must be callable as generator(t, y); got {generator!r}")
    if action is None:
        raise ValueError("give the action, e.g. action=lf.LeftAction(lf.SO3) for y' = hat(xi) y")
    action = as_action(action)
    method = get_method(method)
    coords = get_coordinates(coordinates, action.group)
    t0, t1 = _check_span(t_span)
    if (h is None) == (n_steps is None):
        raise ValueError("give exactly one of h (fixed step) and n_steps (number of equal steps); "
                         "ensembles run at fixed steps")
    if h is not None:
        t = step_times(t0, t1, _check_step(h))
    else:
        if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
            raise ValueError(f"n_steps must be a positive int; got {n_steps!r}")
        t = t0 + (t1 - t0) / int(n_steps) * np.arange(int(n_steps) + 1)
        t[-1] = t1
    if t0 == t1:
        t = np.array([t0])

    y0_np = np.array(y0s, dtype=float)
    if y0_np.ndim < 2:
        raise ValueError(f"y0s must have a leading trajectory axis, (N, *point_shape); got shape "
                         f"{y0_np.shape}")
    n = y0_np.shape[0]
    if n == 0:
        raise ValueError("y0s holds no trajectories (leading axis of length 0)")
    kind = action.point_kind(y0_np[0])
    if check:
        if not np.all(np.isfinite(y0_np)):
            raise ValueError("y0s contains NaN or inf")
        if kind == "element":
            for label, value in action.defects(y0_np).items():
                per = np.reshape(value, (n, -1)).max(axis=1)
                if per.max() > tol:
                    bad = int(np.argmax(per))
                    raise ValueError(f"y0s[{bad}] is not an element of {action.group.name}: {label} "
                                     f"= {per[bad]:.3g} > tol = {tol:g}; project it onto the group "
                                     "first, or pass check=False")
    system = System(None, action, coords, batch_shape=(n,), kind=kind)
    method.validate(system)

    if backend == "jax":
        return _ensemble_jax(generator, y0s, t, method, action, coords, kind, args, args_axis,
                             save, unroll, devices, block)
    return _ensemble_numpy(generator, y0_np, t, method, action, coords, kind, args, args_axis, save)


def _ensemble_numpy(generator, y0, t, method, action, coords, kind, args, args_axis, save):
    n = y0.shape[0]
    if args is None:
        gen = generator
    else:  # the whole batch of parameters goes to the generator with the whole batch of points
        def gen(tt, y):
            return generator(tt, y, args)
    system = System(gen, action, coords, batch_shape=(n,), kind=kind)
    fsal = bool(getattr(method, "adaptive", False))
    ys = [y0]
    y, f0 = y0, None
    done = 0  # completed steps
    status, message = 0, "reached the end of the interval"
    for k in range(len(t) - 1):
        hk = t[k + 1] - t[k]
        try:
            if fsal:
                y_new, _, stats = method.step(system, t[k], y, hk, f0)
                f0 = stats["f_new"]
            else:
                y_new = method.step(system, t[k], y, hk)[0]
        except GeneratorError as err:
            status, message = -1, f"step failed: {err}"
            break
        finite = np.isfinite(y_new.reshape(n, -1)).all(axis=1)
        if not finite.all():
            bad = np.flatnonzero(~finite)
            status, message = -1, _nonfinite_message(bad, n, f"in the step from t = "
                                                     f"{float(t[k])!r} to {float(t[k + 1])!r}")
            break
        y, done = y_new, k + 1
        if save == "all":
            ys.append(y)
    if save == "all" or len(t) == 1:
        tt, yy = t[: done + 1], np.stack(ys)
    else:
        tt, yy = np.array([t[0], t[done]]), np.stack([y0, y])
    return EnsembleSolution(tt, yy, system.nfev, status == 0, status, message, method.name,
                            "numpy")


def _ensemble_jax(generator, y0s, t, method, action, coords, kind, args, args_axis, save, unroll,
                  devices, block):
    from . import compiled

    jax = compiled._jax()
    jnp = jax.numpy
    y0 = compiled._float_array(y0s)
    n = y0.shape[0]
    t_j = jnp.asarray(t)
    if len(t) == 1:
        return EnsembleSolution(t_j, y0[None], 0, True, 0, "t0 == t1: nothing to do",
                                method.name, "jax")
    args_key, batched, shared = _split_args(jax, args, args_axis if args is not None else None, n)
    collect = save == "all"
    devices = list(jax.local_devices() if devices is None else devices)
    k = len(devices) if n >= len(devices) else 1
    if collect:  # states are stored per step: the trajectories stay one batch
        size = -(-n // k) * k
    else:  # blocks of `block` trajectories per device, each kept in cache over all the steps
        per_device = min(max(int(block), 1), -(-n // k))
        size = per_device * k
    n_pad = -(-n // size) * size
    y0_run, batched = _pad([y0], n_pad)[0], _pad(batched, n_pad)
    if not collect:
        y0_run = y0_run.reshape((n_pad // size, size) + y0.shape[1:])
        batched = [b.reshape((n_pad // size, size) + b.shape[1:]) for b in batched]
    if k > 1:
        from jax.sharding import Mesh, NamedSharding, PartitionSpec

        mesh = Mesh(np.array(devices[:k]), ("trajectories",))
        split = NamedSharding(mesh, PartitionSpec(*([] if collect else [None]), "trajectories"))
        y0_run = jax.device_put(y0_run, split)
        batched = [jax.device_put(b, split) for b in batched]
        shared = [jax.device_put(x, NamedSharding(mesh, PartitionSpec())) for x in shared]
    else:
        y0_run = jax.device_put(y0_run, devices[0])
    run = compiled._cached(_compiled_ensemble, generator, method, action, coords, kind, args_key,
                           int(unroll), collect)
    out = run(y0_run, t_j, batched, shared)
    if collect:
        out = out[:, :n]
    else:
        out = out.reshape((n_pad,) + y0.shape[1:])[:n]

    def one_system():
        one = [b[0] for b in _split_args(jax, args, args_axis, n)[1]] if args_key else []
        return compiled.JaxSystem(generator, action, coords, kind=kind,
                                  args=_merge(jax, args_key, one, shared))

    per_step = compiled._trace_fevals(method, one_system, y0[0])
    nfev = per_step * (len(t) - 1) + (1 if compiled._fsal(method) else 0)
    if collect:
        ys = jnp.concatenate([y0[None], out])
        finite = np.asarray(jnp.isfinite(ys.reshape(ys.shape[0], ys.shape[1], -1)).all(axis=2))
        ok = finite.all(axis=1)
        if ok.all():
            return EnsembleSolution(t_j, ys, nfev, True, 0, "reached the end of the interval",
                                    method.name, "jax")
        first = int(np.argmin(ok))
        bad = np.flatnonzero(~finite[first])
        message = _nonfinite_message(bad, n, f"in the step from t = {float(t[first - 1])!r} "
                                             f"to {float(t[first])!r}")
        return EnsembleSolution(t_j[:first], ys[:first], nfev, False, -1, message, method.name,
                                "jax")
    ys = jnp.stack([y0, out])
    finite = np.asarray(jnp.isfinite(out.reshape(n, -1)).all(axis=1))
    t_ends = jnp.asarray([t[0], t[-1]])
    if finite.all():
        return EnsembleSolution(t_ends, ys, nfev, True, 0, "reached the end of the interval",
                                method.name, "jax")
    bad = np.flatnonzero(~finite)
    message = _nonfinite_message(bad, n, f"before t = {float(t[-1])!r} (save='all' locates "
                                         "the step)")
    return EnsembleSolution(t_ends, ys, nfev, False, -1, message, method.name, "jax")


def _nonfinite_message(bad, n, when):
    """The failure message for the trajectories ``bad`` (indices) of ``n`` that left the
    finite numbers ``when``."""
    return (f"step failed: {bad.size} of {n} trajectories (first: index {int(bad[0])}) became "
            f"NaN or inf {when}")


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
    """The pytree of :func:`_split_args` back from its leaves (``_NO_ARGS`` without args)."""
    from . import compiled

    if key is None:
        return compiled._NO_ARGS
    tree, mask = key
    b, s = iter(batched), iter(shared)
    return jax.tree_util.tree_unflatten(tree, [next(b) if m else next(s) for m in mask])


def _pad(arrays, n_pad):
    """Each array (trajectories first) padded to ``n_pad`` with copies of its last one."""
    out = []
    for a in arrays:
        extra = n_pad - a.shape[0]
        if extra:
            from . import compiled
            jnp = compiled._jax().numpy
            a = jnp.concatenate([a, jnp.broadcast_to(a[-1:], (extra,) + a.shape[1:])])
        out.append(a)
    return out


def _compiled_ensemble(generator, method, action, coords, kind, args_key, unroll, collect):
    """A jitted ``(y0s, t, batched, shared) -> states``: a ``lax.scan`` over the steps of the
    vmapped step; without ``collect`` the trajectories come in blocks (leading axis), mapped
    one after the other (``lax.map``), each block's scan keeping it in cache."""
    from . import compiled

    jax = compiled._jax()
    lax = jax.lax
    step = compiled._step_function(method)
    fsal = compiled._fsal(method)

    def system(batched, shared):
        return compiled.JaxSystem(generator, action, coords, kind=kind,
                                  args=_merge(jax, args_key, batched, shared))

    def run(y0s, t, batched, shared):
        def march(y0, batched):
            vstep = jax.vmap(lambda y, f, b, tk, hk: step(system(b, shared), tk, y, hk, f),
                             in_axes=(0, 0 if fsal else None, 0, None, None))
            f0 = jax.vmap(lambda y, b: system(b, shared).f(t[0], y))(y0, batched) if fsal else None

            def body(carry, th):
                y, f = carry
                y_new, f_new = vstep(y, f, batched, th[0], th[1])
                return (y_new, f_new), (y_new if collect else None)

            (y, _), ys = lax.scan(body, (y0, f0), (t[:-1], t[1:] - t[:-1]), unroll=unroll)
            return ys if collect else y

        if collect:
            return march(y0s, batched)
        return lax.map(lambda block: march(*block), (y0s, batched))

    return compiled.jit(run)
