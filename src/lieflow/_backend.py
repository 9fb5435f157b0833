"""Array-namespace selection, so that one copy of the math runs on NumPy or JAX.

Every kernel in lieflow calls :func:`namespace` on its inputs and uses the module it
returns (``numpy`` or ``jax.numpy``) for array operations; nothing mutates arrays in
place, and singular branches are ``where`` selects, so the same code can be traced.
"""

from __future__ import annotations

import numpy as np


def namespace(*arrays):
    """Return ``jax.numpy`` if any argument is a JAX array, else ``numpy``."""
    for a in arrays:
        t = type(a)
        if t is np.ndarray or t is float:  # the common case, decided without a string test
            continue
        if t.__module__.startswith("jax"):
            import jax.numpy as jnp

            return jnp
    return np


def asarray(x, xp=None):
    """``x`` as a float array of namespace ``xp`` (float64 unless ``x`` is already floating)."""
    xp = namespace(x) if xp is None else xp
    a = xp.asarray(x)
    if a.dtype.kind != "f":  # a cheap test: this runs in every kernel call
        a = a.astype(xp.float64)
    return a



class _Floats:
    """Marker namespace of :func:`kernel_namespace`: every input is one float64 NumPy vector."""

    def __repr__(self):
        return "lieflow._backend.FLOATS"


#: The scalar path of the component kernels: their entries are Python floats.
FLOATS = _Floats()


def kernel_namespace(*arrays):
    """:data:`FLOATS` when every argument is one float64 NumPy vector, else :func:`namespace`.

    For kernels written on :func:`components` and :func:`assemble` only: on the scalar
    path they evaluate their expressions on Python floats (a fraction of the cost of NumPy
    calls on 3-element arrays) and :func:`assemble` makes the one result array.
    """
    for a in arrays:
        if type(a) is not np.ndarray or a.ndim != 1 or a.dtype.char != "d":
            return namespace(*arrays)
    return FLOATS


def components(x, xp):
    """The entries of ``x`` along its last axis, as a list: Python floats for one float64
    NumPy vector, otherwise the arrays ``x[..., i]`` (of namespace ``xp``)."""
    if xp is FLOATS:
        return x.tolist()
    x = asarray(x, xp)
    if type(x) is np.ndarray and x.ndim == 1 and x.dtype.char == "d":
        return x.tolist()  # one vector in a batched call: broadcasts as scalars
    return [x[..., i] for i in range(x.shape[-1])]


def assemble(parts, xp, shape=None):
    """Stack ``parts`` (what a component kernel computed) along a new last axis.

    On the :data:`FLOATS` path the parts are floats and make one NumPy array; otherwise
    they are broadcast together first, so constant entries may be plain numbers.
    ``shape`` reshapes that last axis (e.g. ``(3, 3)`` for a matrix given row by row).
    """
    if xp is FLOATS:
        return np.array(parts) if shape is None else np.array(parts).reshape(shape)
    out = xp.stack(xp.broadcast_arrays(*parts), axis=-1)
    return out if shape is None else out.reshape(out.shape[:-1] + shape)
