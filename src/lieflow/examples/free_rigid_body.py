"""The free rigid body on TSO(3): attitude and body angular velocity together.

``R' = R hat(omega)``, ``I omega' = (I omega) x omega`` (Euler's equations), integrated by
:func:`lieflow.solve_second_order` on ``SO(3) x| so(3)``, with the Hairer-Lubich-Wanner
data of :mod:`.rigid_body`: ``I = diag(2, 1, 2/3)``, ``R0 = I``, ``I omega0 = m0 =
(cos 1.1, 0, sin 1.1)``. Unlike the first-order example, which moves ``m`` on its sphere,
the state here is the full ``(R, omega)``.

Invariants reported, with their drift:

* the energy ``H = omega . I omega / 2`` (exact value 0.6471252793138366);
* the body angular momentum norm ``|m| = |I omega| = 1`` (a Casimir of the first-order
  problem; here ``omega`` is advanced in the algebra, so it drifts at the method's order);
* the spatial angular momentum ``pi = R I omega`` (a conserved vector).

The body momentum is compared with the exact Jacobi-elliptic solution (REFERENCES 7.1;
period 10.731465234882803). Run ``python -m lieflow.examples.free_rigid_body [--t1 T]
[--method M] [--h H] [--plot FILE]``; ``--t1 1.0731465234882803e5`` is 10^4 periods.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.special import ellipj, ellipk

from ..groups.so3 import SO3, cross
from ..second_order import solve_second_order
from .rigid_body import INERTIA, M0

W0 = M0 / INERTIA
R0 = np.eye(3)
H_EXACT = 0.6471252793138366


def _elliptic_data():
    """Landau-Lifshitz amplitudes, rate and parameter for ``I_LL = (2/3, 1, 2)`` and ``m0``.

    ``I_HLW^{-1} = 2 Id - I_LL^{-1}`` and ``m x m = 0``, so the HLW flow is the LL flow
    run backward, ``m_HLW(t) = diag(1, -1, 1) m_LL(t)`` (REFERENCES 7.1).
    """
    I1, I2, I3 = 2.0 / 3.0, 1.0, 2.0
    E = 0.5 * np.sum(M0**2 / np.array([I1, I2, I3]))
    M2 = M0 @ M0
    amplitudes = np.array([np.sqrt((2 * E * I3 - M2) / (I1 * (I3 - I1))),
                           np.sqrt((2 * E * I3 - M2) / (I2 * (I3 - I2))),
                           np.sqrt((M2 - 2 * E * I1) / (I3 * (I3 - I1)))])
    rate = np.sqrt((I3 - I2) * (M2 - 2 * E * I1) / (I1 * I2 * I3))
    k2 = (I2 - I1) * (2 * E * I3 - M2) / ((I3 - I2) * (M2 - 2 * E * I1))
    return np.array([I1, I2, I3]) * amplitudes * np.array([1.0, -1.0, 1.0]), rate, k2


_SCALE, _RATE, _K2 = _elliptic_data()
PERIOD = 4.0 * ellipk(_K2) / _RATE  # 10.731465234882803


def exact_momentum(t):
    """Body angular momentum ``m(t) = I omega(t)``, shape ``np.shape(t) + (3,)``."""
    sn, cn, dn, _ = ellipj(_RATE * np.asarray(t, dtype=float), _K2)
    return _SCALE * np.stack([cn, sn, dn], axis=-1)


def euler(inertia, w, torque=0.0):
    """``omega' = I^{-1} ((I omega) x omega + torque)``: Euler's equations in the body frame."""
    return (cross(inertia * w, w) + torque) / inertia


def accel(t, R, w):
    """The torque-free body."""
    return euler(INERTIA, w)


def run(method="rkmk4_opt", h=0.1, t1=10 * PERIOD, formulation="semidirect"):
    """The body from ``(R0, omega0)``: a :class:`SecondOrderSolution` on SO(3)."""
    return solve_second_order(accel, R0, W0, (0.0, t1), h=h, group=SO3, method=method,
                              formulation=formulation)


def invariants(sol):
    """``{"H": (K,), "|m|": (K,), "pi": (K, 3)}`` along a solution."""
    m = INERTIA * sol.w
    return {"H": 0.5 * np.sum(m * sol.w, axis=-1), "|m|": np.linalg.norm(m, axis=-1),
            "pi": (sol.g @ m[..., None])[..., 0]}


def drift(values):
    """``(max_k |x_k - x_0|, |x_K - x_0|)``; for vectors the norm of the difference."""
    d = np.abs(values - values[0]) if np.ndim(values) == 1 else np.linalg.norm(values - values[0], axis=-1)
    return float(np.max(d)), float(d[-1])


def orthogonality(sol):
    """``max_k ||R_k^T R_k - I||`` over a solution."""
    R = sol.g[..., :3, :3]
    return float(np.max(np.linalg.norm(np.swapaxes(R, -1, -2) @ R - np.eye(3), axis=(-2, -1))))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--t1", type=float, default=10 * PERIOD, help="final time (default 10 periods)")
    parser.add_argument("--method", default=None, help="one method (default: rkmk4, rkmk4_opt, cf4, rk4)")
    parser.add_argument("--h", type=float, default=0.1)
    parser.add_argument("--plot", metavar="FILE", help="write the invariants' errors against t (PNG)")
    args = parser.parse_args(argv)
    print(__doc__.split("\n\n")[0])
    print(f"t in [0, {args.t1:g}] = {args.t1 / PERIOD:g} periods, h = {args.h:g}\n")
    header = (f"{'method':<10} {'form':<10} {'|m - exact|':>11} {'max|dH|':>9} {'max|d|m||':>10} "
              f"{'max|d pi|':>10} {'|RtR-I|':>8} {'s':>7}")
    print(header + "\n" + "-" * len(header))
    runs = {}
    for name in [args.method] if args.method else ["rkmk4", "rkmk4_opt", "cf4", "rk4"]:
        for form in ("semidirect", "direct"):
            start = time.perf_counter()
            sol = runs[name, form] = run(name, args.h, args.t1, form)
            seconds = time.perf_counter() - start
            inv = invariants(sol)
            err = np.linalg.norm(INERTIA * sol.w[-1] - exact_momentum(sol.t[-1]))
            print(f"{name:<10} {form:<10} {err:>11.2e} {drift(inv['H'])[0]:>9.2e} "
                  f"{drift(inv['|m|'])[0]:>10.2e} {drift(inv['pi'])[0]:>10.2e} {orthogonality(sol):>8.1e} "
                  f"{seconds:>7.2f}")
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        from matplotlib.figure import Figure

        fig = Figure(figsize=(12, 4.2), layout="constrained")
        axes = fig.subplots(1, 3)
        for (name, form), sol in runs.items():
            inv = invariants(sol)
            for ax, key in zip(axes, ("H", "|m|", "pi")):
                d = inv[key] - inv[key][0]
                ax.semilogy(sol.t, np.abs(d) if d.ndim == 1 else np.linalg.norm(d, axis=-1),
                            label=f"{name} ({form})", lw=0.8)
        for ax, title in zip(axes, ("|H - H0|", "| |m| - |m0| |", "|pi - pi0|")):
            ax.set(xlabel="t", title=title)
            ax.grid(True, alpha=0.4)
        axes[0].legend(fontsize="small")
        fig.suptitle(f"free rigid body on TSO(3), h = {args.h:g}")
        fig.savefig(args.plot, dpi=110)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
