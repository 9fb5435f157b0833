"""Array-namespace selection, so that one copy of the math runs on NumPy or JAX.

Every kernel in lieflow calls :func:`namespace` on its inputs and uses the module it
returns (``numpy`` or ``jax.numpy``) for array operations; nothing mutates arrays in
place, and singular branches are ``where`` selects, so the same code can be traced.
"""

from __future__ import annotations

import numpy as np


def is_jax_array(x) -> bool:
    """True for a JAX array or tracer, without importing JAX."""
    return type(x).__module__.startswith("jax")


def namespace(*arrays):
    """Return ``jax.numpy`` if any argument is a JAX array, else ``numpy``.

    Public as :func:`lieflow.array_namespace`: a generator written as
    ``xp = lf.array_namespace(y)`` then ``xp.sin``, ``xp.stack`` runs on both backends.
    """
    for a in arrays:
        t = type(a)
        if t is np.ndarray or t is float:  # the common case, decided without a string test
            continue
        if is_jax_array(a):
            import jax.numpy as jnp

            return jnp
    return np


def asarray(x, xp=None):
    """``x`` as a float array of namespace ``xp`` (float64 unless ``x`` is already floating)."""
    if type(x) is np.ndarray and xp in (None, np) and x.dtype.kind == "f":
        return x  # the common case, with no namespace lookup (it runs in every kernel call)
    xp = namespace(x) if xp is None else xp
    a = xp.asarray(x)
    if a.dtype.kind != "f":  # a cheap test: this runs in every kernel call
        if a.dtype.kind == "c":  # astype would drop the imaginary part (with a warning only)
            raise TypeError("lieflow's groups take real arrays; got a complex array")
        a = a.astype(xp.float64)
    return a


def matmul(a, b):
    """``a @ b`` for (stacks of) small matrices, ``(..., n, k) @ (..., k, p)``; on JAX
    written as a broadcast product summed over ``k``.

    XLA:CPU (JAX 0.10) hands a dot whose matrices reach 8 on a side (or whose flattened
    batch does) to its YNNPACK library fusion, and a compiled loop that contains one is
    not compiled into one function (the small-loop hoisting that
    :data:`lieflow.jax_runtime.LOOP_FLAG` enables skips it): every kernel of the step is
    then dispatched on its own. A 9 x 9 product in a ``lax.scan`` took 558 ns per step
    as a dot and 66 ns as this sum (measured). NumPy keeps its matrix product.
    """
    if type(a) is np.ndarray and type(b) is np.ndarray:
        return a @ b
    return (a[..., :, :, None] * b[..., None, :, :]).sum(axis=-2)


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
    parts = xp.broadcast_arrays(*parts)
    if xp is not np and len(parts) > _FUSED_CONCATENATE:
        out = _stack_in_rows(parts, xp, shape[-1] if shape is not None else None)
    else:
        out = xp.stack(parts, axis=-1)
    return out if shape is None else out.reshape(out.shape[:-1] + shape)


#: The most operands XLA's CPU compiler fuses into one concatenation (JAX 0.10, measured:
#: a stack of eight computed scalars is one kernel, of nine it is nine kernels and a copy).
_FUSED_CONCATENATE = 8


def _stack_in_rows(parts, xp, width=None):
    """``xp.stack(parts, axis=-1)`` for JAX, built as a stack of rows of at most eight
    (``width``, e.g. a matrix's row length; the last row padded), which XLA fuses with the
    entries' arithmetic into one kernel. Stacked flat, the nine entries of SO(3)'s
    exponential were ten kernels per call (figures: ``benchmarks/README.md``)."""
    n = len(parts)
    if width is None or width > _FUSED_CONCATENATE:
        width = _FUSED_CONCATENATE
    padded = list(parts) + [xp.zeros_like(parts[0])] * (-n % width)
    rows = xp.stack([xp.stack(padded[i:i + width], axis=-1)
                     for i in range(0, len(padded), width)], axis=-2)
    return rows.reshape(rows.shape[:-2] + (-1,))[..., :n]
