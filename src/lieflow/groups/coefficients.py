"""Singular scalar coefficients of the closed-form groups (ARCHITECTURE.md, numerics policy).

Every coefficient is an even function of the rotation angle ``theta`` with a removable
singularity at 0, so each one is evaluated from ``theta2 = theta**2`` (what callers
have, as ``w . w``): below its own switch point a Taylor series in ``theta2`` (exact
rational coefficients, from the sin/cos series or the Bernoulli numbers, rounded once),
above it the closed form. The select is branch-free and NaN-free: the closed form is fed
``max(theta, switch)``, so it never divides by zero, and a ``where`` picks the branch;
the same code can be traced and differentiated by JAX.

Switch points and series lengths were chosen so that both branches are accurate on both
sides of the switch. Measured maximum relative error against mpmath (closed form at
40+ digits, evaluated at the exact double input; ``theta`` rounded so ``theta**2`` is
exact), 2000 points each in ``[1e-12, switch)`` (series) and ``[switch, 3]`` (closed
form), then each branch alone within 3% of the switch (NumPy 2.4, glibc, x86-64):

=================  ======  =====  ========  ========  ==============  ==============
coefficient        switch  terms  series    closed    series +3%      closed -3%
=================  ======  =====  ========  ========  ==============  ==============
``sinc``           0.1     5      5.5e-17   1.7e-16   5.8e-17         1.2e-16
``one_minus_cos``  0.1     5      5.5e-17   3.5e-16   5.5e-17         2.6e-16
``t_minus_sin``    1.0     8      1.8e-16   4.1e-16   2.2e-16         4.1e-16
``half_cot``       1.8     15     1.4e-16   7.6e-16   1.9e-16         8.3e-16
``se3_c``          2.2     11     1.9e-16   4.6e-16   1.6e-16         5.2e-16
``se3_d``          2.6     12     1.2e-16   8.4e-16   1.5e-16         8.8e-16
=================  ======  =====  ========  ========  ==============  ==============

``tests/test_coefficients.py`` re-measures these. The closed forms of ``t_minus_sin`` and
``half_cot`` lose digits like ``eps / theta**2`` (1.5e-15 at 0.6 and 1.3e-15 at 1.0),
those of ``se3_c`` and ``se3_d`` like ``eps / theta**4`` (at 1.0: 3.4e-15 and 3.1e-14;
at 2.0, 5.6e-16 and 1.3e-15), hence switches between 1 and 2.6; ``sinc`` and
``one_minus_cos`` (as ``2 sin(t/2)**2 / t**2``) are accurate to a few ulp for every
``theta > 0`` and switch only to avoid ``0/0``. The closed forms are written on
``sin(theta)`` and ``sin(theta/2)`` alone (``cot(t/2) = sin t / (2 sin(t/2)**2)``,
``cos t = 1 - 2 sin(t/2)**2``), so that on the compiled path exp, dexp and dexpinv of one
angle cost two transcendental functions (measured: Example 23 ensembles 23% faster under
JAX); that costs ``half_cot`` and ``se3_d`` about two ulp against their ``tan`` and
``cos`` forms (3.8e-16 and 6.0e-16 then).
"""

from __future__ import annotations

import contextlib
import math
import threading

from fractions import Fraction
from math import comb, factorial

import numpy as np

from .._backend import is_jax_array, namespace

_SCALARS = (float, np.float64)
#: Smallest angle fed to a closed form on the array path (at most every switch point);
#: the closed forms are written on ``sin(t)`` and ``sin(t/2)`` only, so that exp, dexp and
#: dexpinv of one angle need two transcendental functions between them.
CLOSED_FLOOR = 0.1
#: ``CLOSED_FLOOR**2``: below it every coefficient is its Taylor series (no switch is lower).
SERIES_BOUND2 = CLOSED_FLOOR * CLOSED_FLOOR

_MODE = threading.local()  # .series: True while a speculative compiled step is traced


@contextlib.contextmanager
def series_only(on=True):
    """Within: every coefficient of a JAX array is its Taylor series alone for
    ``theta2 < SERIES_BOUND2`` and NaN at or above (this thread, while JAX traces).

    Below :data:`SERIES_BOUND2` every coefficient takes its series anyway, so a traced
    function gives the same numbers without the closed forms, their two sines, square
    root and four divisions per angle, which a compiled loop otherwise computes for every
    angle beside the series and discards (a ``where`` evaluates both branches). The same
    to round-off, not always bit for bit: XLA may fuse the kernels around a coefficient
    otherwise once its closed form is gone (SO(3) and Example 23: bit for bit; SE(3),
    SE_2(3), S3 x| s3: within 2 ulp over 20 steps). At or above the bound every
    coefficient of the angle is NaN, which reaches the result (see
    :func:`lieflow.jax_runtime.speculate`, which then runs the full kernels).
    Measured on Example 23 (rkmk4, ``benchmarks/compiled.py --quick``): an ensemble's
    trajectory-step on one CPU device 535 -> 451 ns (1.42 -> 1.10 times the bare loop),
    lieflow's own part of it (a field of negligible cost, two devices) 94 -> 35 ns.
    """
    before = getattr(_MODE, "series", False)
    _MODE.series = on
    try:
        yield
    finally:
        _MODE.series = before


def speculating() -> bool:
    """Whether :func:`series_only` is on in this thread."""
    return getattr(_MODE, "series", False)


def square(x):
    """``x * x``. The closed forms square with a product, not ``x ** 2``: on a Python float
    ``**`` calls the C library's ``pow``, which for 1-3 angles in 10^4 was not the rounded
    product that NumPy's ``**2`` computes, and the float path of one angle must give the
    array path's numbers (:meth:`Coefficient._scalar`)."""
    return x * x


class _NumpySine:
    """The ``sin`` of the float path when the math module's is not NumPy's (below)."""

    @staticmethod
    def sin(x):
        return float(np.sin(x))


def _float_math():
    """The module whose ``sin`` the float path of a closed form calls: ``math`` when its
    sine is NumPy's to the bit on 4096 angles in [-8, 8] (the C library's, as NumPy uses
    where it has no vectorised sine of its own), else NumPy's on one float (a NumPy
    built with SVML on AVX-512 computes its own, which can differ in the last bit).
    Either way one angle gets the numbers of the array path."""
    angles = np.random.default_rng(0).uniform(-8.0, 8.0, 4096)
    same = np.sin(angles).tolist() == [math.sin(a) for a in angles.tolist()]
    return math if same else _NumpySine


_FLOAT_MATH = _float_math()


def _sin_taylor(k: int) -> Fraction:
    """Coefficient of ``t**k`` in ``sin t``."""
    return Fraction((-1) ** ((k - 1) // 2), factorial(k)) if k % 2 else Fraction(0)


def _cos_taylor(k: int) -> Fraction:
    """Coefficient of ``t**k`` in ``cos t``."""
    return Fraction(0) if k % 2 else Fraction((-1) ** (k // 2), factorial(k))


def bernoulli(m: int) -> Fraction:
    """Bernoulli number ``B_m`` (``B_1 = -1/2``), exactly, from ``sum_k C(m+1, k) B_k = 0``.

    (``scipy.special.bernoulli`` returns ``B_4`` with relative error 1.7e-12 in SciPy 1.17.)
    """
    b = [Fraction(1)]
    for j in range(1, m + 1):
        b.append(-sum(comb(j + 1, k) * b[k] for k in range(j)) / (j + 1))
    return b[m]


def _half_cot_taylor(k: int) -> Fraction:
    """Coefficient of ``t**k`` in ``1 - (t/2) cot(t/2) = -sum_{n>=1} (-1)^n B_2n t^2n / (2n)!``."""
    if k == 0 or k % 2:
        return Fraction(0)
    return -(-1) ** (k // 2) * bernoulli(k) / factorial(k)


class Coefficient:
    """A scalar ``f(theta)``, even and smooth at 0, evaluated from ``theta2 = theta**2``.

    Parameters
    ----------
    name : str
        The formula, for ``repr``.
    closed : callable
        ``(xp, theta) -> f(theta)``, used for ``theta >= switch``.
    numerator : callable
        ``k -> Fraction``: coefficient of ``t**k``, for ``k >= power``, in the Taylor
        series of ``f(t) * t**power`` (the closed form's numerator; lower ones vanish).
    power : int
        ``f(t) = numerator(t) / t**power``, so the series of ``f`` in ``t**2`` has
        coefficients ``numerator(2 m + power)``.
    switch : float
        Angle below which the series is used.
    terms : int
        Number of series terms (powers ``theta2**0 .. theta2**(terms-1)``).
    """

    def __init__(self, name, closed, numerator, power, switch, terms):
        if switch < CLOSED_FLOOR:  # the array path feeds closed forms max(theta, floor)
            raise ValueError(f"{name}: switch {switch} is below CLOSED_FLOOR = {CLOSED_FLOOR}")
        self.name = name
        self.switch = switch
        self.switch2 = switch * switch
        self.closed = closed
        self.exact_series = tuple(numerator(2 * m + power) for m in range(terms))
        self.series = tuple(float(c) for c in self.exact_series)
        self._last, self._rest = self.series[-1], self.series[-2::-1]  # Horner's order
        self._memo = (math.nan, math.nan)  # (theta2, value) of the last scalar call

    def taylor(self, theta2):
        """The series branch alone: ``sum_m series[m] theta2**m`` (Horner)."""
        total = self._last
        for c in self._rest:
            total = total * theta2 + c
        return total

    def __call__(self, theta2):
        """``f(theta)`` for ``theta2 = theta**2 >= 0`` (any shape, NumPy or JAX)."""
        if type(theta2) is float:
            # one angle from a component kernel (lieflow._backend.components): a float
            # back. The kernels of one RKMK stage (exp(U), dexpinv_U) share the angle, so
            # the last value is kept (one tuple, replaced whole: safe across threads).
            memo = self._memo
            if memo[0] == theta2:
                return memo[1]
            value = self._scalar(theta2)
            self._memo = (theta2, value)
            return value
        if type(theta2) in _SCALARS or (type(theta2) is np.ndarray and theta2.ndim == 0):
            # one angle (every unbatched step): the same formulas on floats, through the
            # math module, cost a tenth of the array path's per-call overhead
            return np.float64(self._scalar(float(theta2)))
        xp = namespace(theta2)
        if speculating() and is_jax_array(theta2):
            return self.series_alone(theta2, xp)
        small = theta2 < self.switch2
        # the closed form only ever sees theta >= CLOSED_FLOOR, so it makes no 0/0 (nor a
        # NaN gradient: maximum passes no gradient to the side it drops). One floor for
        # all coefficients: the coefficients of one angle then share theta, sin(theta) and
        # sin(theta/2), which a compiler (XLA) computes once
        theta = xp.sqrt(xp.maximum(theta2, CLOSED_FLOOR * CLOSED_FLOOR))
        return xp.where(small, self.taylor(theta2), self.closed(xp, theta))

    def series_alone(self, theta2, xp):
        """The series where it is this coefficient's value on every path (``theta2 <
        SERIES_BOUND2``), NaN elsewhere (:func:`series_only`)."""
        return xp.where(theta2 < SERIES_BOUND2, self.taylor(theta2), xp.nan)

    def _scalar(self, t2):
        """The value for one float ``t2``, through the math module: the array path's
        operations in the array path's order (every series term, ``x * x`` for squares),
        so that one point and a batch get the same numbers bit for bit. Summing only the
        terms an angle needs (the tail below 2**-57 of the value) differed from the array
        path in the last bit for 0.2-0.9% of angles below the switch, enough to set an
        ensemble's trajectory apart from its single solve. The whole series cost nothing
        measurable: Example 23's rkmk87 solve at tolerance 1e-8 took 29.8-30.3 ms against
        30.7-31.3 before (alternating processes, best of 15)."""
        if t2 < self.switch2:
            total = self._last
            for c in self._rest:
                total = total * t2 + c
            return total
        if t2 < math.inf:
            return self.closed(_FLOAT_MATH, math.sqrt(t2))  # sqrt: correctly rounded in both
        return math.nan  # as the array path does for inf or NaN, not math's ValueError

    def __repr__(self):
        return f"Coefficient({self.name}, switch={self.switch}, terms={len(self.series)})"


#: ``sin(t) / t`` -> 1.
sinc = Coefficient(
    "sin(t)/t", lambda xp, t: xp.sin(t) / t,
    _sin_taylor, 1, switch=0.1, terms=5)

#: ``(1 - cos t) / t**2`` -> 1/2, evaluated as ``2 sin(t/2)**2 / t**2`` (no cancellation).
one_minus_cos = Coefficient(
    "(1-cos t)/t^2", lambda xp, t: 0.5 * square(xp.sin(0.5 * t) / (0.5 * t)),
    lambda k: -_cos_taylor(k), 2, switch=0.1, terms=5)

#: ``(t - sin t) / t**3`` -> 1/6.
t_minus_sin = Coefficient(
    "(t-sin t)/t^3", lambda xp, t: (t - xp.sin(t)) / (t * t * t),
    lambda k: -_sin_taylor(k), 3, switch=1.0, terms=8)

#: ``g(t) = (1 - (t/2) cot(t/2)) / t**2`` -> 1/12, the ``ad_u**2`` coefficient of
#: SO(3) ``dexpinv``; poles at ``t = 2 pi k``, ``k != 0``. Evaluated through
#: ``cot(t/2) = sin t / (2 sin(t/2)**2)``.
half_cot = Coefficient(
    "(1-(t/2)cot(t/2))/t^2",
    lambda xp, t: (1.0 - t * xp.sin(t) / (4.0 * square(xp.sin(0.5 * t)))) / (t * t),
    _half_cot_taylor, 2, switch=1.8, terms=15)

#: Seed note's SE(3) ``c_t = -sin t / t**3 + 2 (1 - cos t) / t**4`` -> 1/12.
se3_c = Coefficient(
    "(2(1-cos t)-t sin t)/t^4",
    lambda xp, t: (4.0 * square(xp.sin(0.5 * t)) - t * xp.sin(t)) / square(t * t),
    lambda k: -2 * _cos_taylor(k) - _sin_taylor(k - 1), 4, switch=2.2, terms=11)

#: Seed note's SE(3) ``d_t = -2 / t**4 + 3 sin t / t**5 - cos t / t**4`` -> -1/60, with
#: ``2 + cos t = 3 - 2 sin(t/2)**2``.
se3_d = Coefficient(
    "(3 sin t-t(2+cos t))/t^5",
    lambda xp, t: (3.0 * xp.sin(t) - t * (3.0 - 2.0 * square(xp.sin(0.5 * t)))) / (t * square(t * t)),
    lambda k: 3 * _sin_taylor(k) - _cos_taylor(k - 1), 5, switch=2.6, terms=12)

ALL = (sinc, one_minus_cos, t_minus_sin, half_cot, se3_c, se3_d)

# --- derivatives in theta2, for the closed-form dexp of the tangent bundles -------------
# d/d(theta2) of one_minus_cos is -se3_c/2 and of t_minus_sin is se3_d/2, so the
# derivative of SO(3)'s dexp in its base point needs no new coefficient; SE(3)'s also
# needs those of se3_c and se3_d below (lieflow.groups.se3.SE3.dexp_right_derivative).
# Their closed forms cancel like eps / theta**4 and eps / theta**6 (measured against
# mpmath: se3_c_prime 2e-15 at 1.9, se3_d_prime 7e-15 at 3 and 1.5e-15 up to 4.5), so
# they switch late, at 3 and 4.5; their series (16 and 20 terms) are good to 3e-16 up to
# there. tests/test_closed_forms.py measures both branches.

#: ``d se3_c / d(t**2) = (5 t sin t - t**2 cos t - 8 (1 - cos t)) / (2 t**6)`` -> -1/180.
se3_c_prime = Coefficient(
    "d/d(t^2) se3_c",
    lambda xp, t: (5.0 * t * xp.sin(t) - t * t * (1.0 - 2.0 * square(xp.sin(0.5 * t)))
                   - 16.0 * square(xp.sin(0.5 * t))) / (2.0 * square(t * t) * (t * t)),
    lambda k: (5 * _sin_taylor(k - 1) - _cos_taylor(k - 2) + 8 * _cos_taylor(k)) / 2, 6,
    switch=3.0, terms=16)

#: ``d se3_d / d(t**2) = (t**2 sin t + 7 t cos t + 8 t - 15 sin t) / (2 t**7)`` -> 1/1260.
se3_d_prime = Coefficient(
    "d/d(t^2) se3_d",
    lambda xp, t: (t * t * xp.sin(t) + t * (15.0 - 14.0 * square(xp.sin(0.5 * t)))
                   - 15.0 * xp.sin(t)) / (2.0 * t * square(t * t) * (t * t)),
    lambda k: (_sin_taylor(k - 2) + 7 * _cos_taylor(k - 1) - 15 * _sin_taylor(k)) / 2, 7,
    switch=4.5, terms=20)

#: ``d half_cot / d(t**2) = (t sin t + t**2 - 8 sin(t/2)**2) / (8 sin(t/2)**2 t**4)`` -> 1/720,
#: the derivative of SO(3)'s dexpinv in its base point
#: (:meth:`lieflow.groups.so3.RotationAlgebra.dexpinv_right_derivative`); its series is
#: ``half_cot``'s differentiated term by term (poles at ``t = 2 pi k``, ``k != 0``).
half_cot_prime = Coefficient(
    "d/d(t^2) half_cot",
    lambda xp, t: (t * xp.sin(t) + t * t - 8.0 * square(xp.sin(0.5 * t)))
    / (8.0 * square(xp.sin(0.5 * t)) * square(t * t)),
    lambda k: Fraction(k // 2 + 1) * _half_cot_taylor(k + 4), 0, switch=3.2, terms=30)


# --- the coefficients of one angle as one compiled kernel -------------------------------

#: ``d c / d(theta2)`` of each coefficient of :data:`ALL`, as ``(weight, coefficient)``
#: terms: ``sinc' = (t_minus_sin - one_minus_cos) / 2``, ``one_minus_cos' = -se3_c / 2``,
#: ``t_minus_sin' = se3_d / 2``, and the ``*_prime`` coefficients above for the others.
SLOPES = {sinc: ((0.5, t_minus_sin), (-0.5, one_minus_cos)), one_minus_cos: ((-0.5, se3_c),),
          t_minus_sin: ((0.5, se3_d),), half_cot: ((1.0, half_cot_prime),),
          se3_c: ((1.0, se3_c_prime),), se3_d: ((1.0, se3_d_prime),)}

_KERNELS = {}  # (which, series only) -> the custom_jvp function of together, built on first use


def together(theta2, which):
    """The coefficients ``which`` (a tuple of members of :data:`ALL`) at ``theta2``, as a list.

    NumPy: each evaluated alone. JAX: all of them computed together and held together by
    ``lax.optimization_barrier``, so that XLA evaluates them in one kernel (one square root,
    two sines) which every consumer of the same angle shares after common-subexpression
    elimination (an RKMK stage's ``exp`` and ``dexpinv`` of one ``u``), instead of
    recomputing the sines in each consumer's kernel; differentiated by :data:`SLOPES` (one
    kernel for the values and the slopes), not through the series and closed forms with
    their selects and divisions. Measured: Example 23's compiled rkmk4 15% less per step
    (SO(3)'s three); the IMU's rkmk4 from 44 to 28 kernels and 5.3 to 2.3 us per step
    (SE_2(3)'s six, with the entrywise navigation generator); the scalar kernels of a
    compiled ``lf.linearize`` step, 242 of 437 before the closed-form slopes.
    """
    if type(theta2) is float or not is_jax_array(theta2):
        return [c(theta2) for c in which]
    key = (which, speculating())
    if key not in _KERNELS:
        _KERNELS[key] = _kernel(*key)
    values = _KERNELS[key](theta2)
    return [values[..., i] for i in range(len(which))]


def _kernel(which, series):
    """The custom_jvp ``theta2 -> (..., len(which))`` of :func:`together`; ``series``: of
    :func:`series_only` (the barrier kept: without it XLA compiled the series otherwise
    than on the full path, and SO(3)'s numbers differed in the last bit)."""
    import jax  # only reached with JAX arrays

    jnp, barrier = jax.numpy, jax.lax.optimization_barrier
    # what the slopes need beyond ``which``, in a second stack: XLA fuses a concatenation
    # of at most eight computed operands
    extra = tuple(dict.fromkeys(c for w in which for _, c in SLOPES[w] if c not in which))

    def evaluate(coefficients, theta2):
        return jnp.stack([c.series_alone(theta2, jnp) if series else c(theta2)
                          for c in coefficients], axis=-1)

    @jax.custom_jvp
    def kernel(theta2):
        return barrier(evaluate(which, theta2))

    @kernel.defjvp
    def kernel_jvp(primals, tangents):
        (theta2,), (dtheta2,) = primals, tangents
        values, more = barrier((evaluate(which, theta2), evaluate(extra, theta2)))
        known = {c: values[..., i] for i, c in enumerate(which)}
        known.update({c: more[..., i] for i, c in enumerate(extra)})
        slopes = jnp.stack([sum(w * known[c] for w, c in SLOPES[v]) for v in which], axis=-1)
        return values, slopes * dtheta2[..., None]

    return kernel
