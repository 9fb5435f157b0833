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

import numpy as np
from scipy.special import ellipj, ellipk

from ..groups.so3 import SO3, cross
from ..plotting import finish, panels
from ..second_order import solve_embedded, solve_second_order
from .rigid_body import INERTIA, M0
from .studies import (Study, begin_simulation, example_main, formulation_table,
                      second_order_study)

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


def run(method="rkmk4_opt", h=0.1, t1=10 * PERIOD, formulation="direct"):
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


def reference_solution(t1: float = PERIOD, t_eval=None):
    """SciPy DOP853 (rtol = atol = 1e-13) on the embedded system from ``(R0, omega0)``."""
    return solve_embedded(accel, R0, W0, (0.0, t1), SO3, t_eval=t_eval)


def study() -> Study:
    """The convergence study of ``lieflow convergence free-rigid-body``: ``(R, omega)``
    after one period against :func:`reference_solution`."""
    return second_order_study(run, reference_solution, PERIOD,
                              f"free rigid body on TSO(3), one period t in [0, {PERIOD:.4g}]")


def draw(runs: dict, path, h: float):
    """``|H - H0|``, ``| |m| - |m0| |`` and ``|pi - pi0|`` against ``t`` for every run.

    Parameters
    ----------
    runs : dict
        ``{(method, formulation): SecondOrderSolution}``.
    path : str or path-like
    h : float
        The step, for the title.
    """
    fig, axes = panels(3, (12, 4.2))
    for (name, form), sol in runs.items():
        inv = invariants(sol)
        for ax, key in zip(axes, ("H", "|m|", "pi")):
            d = inv[key] - inv[key][0]
            ax.semilogy(sol.t, np.abs(d) if d.ndim == 1 else np.linalg.norm(d, axis=-1),
                        label=f"{name} ({form})", lw=0.8)
    for ax, title in zip(axes, ("|H - H0|", "| |m| - |m0| |", "|pi - pi0|")):
        ax.set(xlabel="t", title=title)
    axes[0].legend(fontsize="small")
    return finish(fig, f"free rigid body on TSO(3), h = {h:g}", path, dpi=110, announce=True)


def simulate(t1: float = 10 * PERIOD, method=None, h: float = 0.1, plot=None) -> dict:
    """Print the momentum error, invariant drifts and cost of both formulations; draw them.

    Parameters
    ----------
    t1, h : float
        Final time (default 10 periods) and fixed step.
    method : str, optional
        One method (default: rkmk4, rkmk4_opt, cf4, rk4).
    plot : str or path-like, optional
        Write :func:`draw` of all runs to this file (matplotlib is checked first).

    Returns
    -------
    dict
        The runs by ``(method, formulation)``, as :func:`lieflow.examples.studies.formulation_table`
        returns them.
    """
    begin_simulation(__doc__, plot)
    print(f"t in [0, {t1:g}] = {t1 / PERIOD:g} periods, h = {h:g}\n")

    def row(sol, seconds):
        inv = invariants(sol)
        err = np.linalg.norm(INERTIA * sol.w[-1] - exact_momentum(sol.t[-1]))
        return (f"{err:>11.2e} {drift(inv['H'])[0]:>9.2e} {drift(inv['|m|'])[0]:>10.2e} "
                f"{drift(inv['pi'])[0]:>10.2e} {orthogonality(sol):>8.1e} {seconds:>7.2f}")

    header = (f"{'method':<10} {'form':<10} {'|m - exact|':>11} {'max|dH|':>9} {'max|d|m||':>10} "
              f"{'max|d pi|':>10} {'|RtR-I|':>8} {'s':>7}")
    methods = [method] if method else ["rkmk4", "rkmk4_opt", "cf4", "rk4"]
    runs = formulation_table(run, methods, h, t1, header, row)
    if plot:
        draw(runs, plot, h)
    return runs


def main(argv=None):
    """``python -m lieflow.examples.free_rigid_body [--t1 T] [--method M] [--h H] [--plot FILE]``."""
    example_main(argv, simulate, __doc__, "write the invariants' errors against t (PNG)")


if __name__ == "__main__":
    main()
