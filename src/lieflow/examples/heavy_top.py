"""The heavy top on TSO(3) (REFERENCES 7.2, problem P4).

``R' = R hat(omega)``, ``I omega' = (I omega) x omega + Mgl gamma x chi`` with
``gamma = R^T e3`` (the vertical in the body frame) and ``chi = e3`` (the centre of mass
direction in the body): :func:`lieflow.solve_second_order` on ``SO(3) x| so(3)``.
Data: ``Mgl = 20``, ``I = diag(1, 1, 0.2)``, ``R0 = exp(pi/10 e_y)``, ``omega0 = (0, 0, 100)``,
a fast symmetric top; ``R(0.4)`` and ``omega(0.4)`` are published (DOP853 at 1e-13).

Invariants reported, with their drift:

* the energy ``H = omega . I omega / 2 + Mgl gamma . chi`` (1019.0211303259031);
* the vertical component of the spatial angular momentum ``L_z = e3 . R I omega``
  (19.021130325903073), conserved because gravity exerts no torque about the vertical;
* the spin ``I3 omega3`` (20), conserved by the symmetry ``I1 = I2`` and ``chi = e3``.

Run ``python -m lieflow.examples.heavy_top [--t1 T] [--method M] [--h H] [--plot FILE]``.
"""

from __future__ import annotations

import numpy as np

from ..groups.so3 import SO3, cross
from ..plotting import curves, pair
from ..second_order import solve_embedded, solve_second_order
from .free_rigid_body import drift, euler, orthogonality
from .studies import (METHODS, Study, begin_simulation, example_main, formulation_table,
                      second_order_study)

INERTIA = np.array([1.0, 1.0, 0.2])
MGL = 20.0
CHI = np.array([0.0, 0.0, 1.0])
R0 = SO3.exp(np.array([0.0, np.pi / 10, 0.0]))
W0 = np.array([0.0, 0.0, 100.0])
T1 = 0.4
#: ``R(0.4)`` and ``omega(0.4)``, DOP853 at rtol = atol = 1e-13 (REFERENCES 7.2, P4).
R_REF = np.array([[-0.665307899137, -0.686189901703, 0.294123814313],
                  [0.737470186463, -0.665368748747, 0.115854012747],
                  [0.116202940688, 0.293986134012, 0.948719679138]])
W_REF = np.array([0.303220853, 0.0391228941, 100.000000])
H_EXACT, LZ_EXACT, SPIN_EXACT = 1019.0211303259031, 19.021130325903073, 20.0


def accel(t, R, w):
    """Euler's equations with the gravity torque ``Mgl gamma x chi``, ``gamma = R^T e3 = R[2]``."""
    return euler(INERTIA, w, MGL * cross(R[2], CHI))


def run(method="rkmk4_opt", h=1e-3, t1=T1, formulation="semidirect"):
    """The top from ``(R0, omega0)``: a :class:`SecondOrderSolution` on SO(3)."""
    return solve_second_order(accel, R0, W0, (0.0, t1), h=h, group=SO3, method=method,
                              formulation=formulation)


def reference_solution(t1=T1, t_eval=None):
    """SciPy DOP853 (rtol = atol = 1e-13) on the embedded system (``R`` as 9 numbers, ``omega``)."""
    return solve_embedded(accel, R0, W0, (0.0, t1), SO3, t_eval=t_eval)


def invariants(sol):
    """``{"H", "L_z", "I3 omega3"}``, each of shape ``(K,)``, along a solution."""
    m = INERTIA * sol.w
    gamma = sol.g[..., 2, :]
    return {"H": 0.5 * np.sum(m * sol.w, axis=-1) + MGL * gamma @ CHI,
            "L_z": np.sum(gamma * m, axis=-1), "I3 omega3": m[..., 2]}


def study() -> Study:
    """The convergence study of ``lieflow convergence heavy-top``: ``(R, omega)`` at ``T1``
    against :func:`reference_solution`, steps 4e-3 to 5e-4 (the top spins at 100 rad/s)."""
    return second_order_study(run, reference_solution, T1,
                              f"heavy top on TSO(3), t in [0, {T1:g}]", (4e-3, 2e-3, 1e-3, 5e-4))


def _references(t1: float):
    """``(R(t1), omega(t1), what)``: the published values at ``T1``, else DOP853's."""
    if t1 == T1:
        return R_REF, W_REF, "the published R(0.4), omega(0.4)"
    ref = reference_solution(t1)
    return ref.g[-1], ref.w[-1], "DOP853 (1e-13)"


def draw(sol, path, h: float):
    """``omega_1``, ``omega_2`` and the invariants' errors against ``t``, saved to ``path``."""
    def rates(ax):
        curves(ax, sol.t, sol.w, ("omega_1", "omega_2"), xlabel="t", ylabel="rad/s",
               title="body angular velocity (omega_3 = 100)")

    def errors(ax):
        for key, value in invariants(sol).items():
            ax.semilogy(sol.t, np.abs(value - value[0]), label=f"|{key} - initial|")
        ax.set(xlabel="t", title="invariants' errors")
        ax.legend()

    return pair(path, f"heavy top on TSO(3), {sol.method}, h = {h:g}", rates, errors,
                size=(12, 4.2), dpi=110)


def simulate(t1: float = T1, method=None, h: float = 1e-3, plot=None) -> dict:
    """Print errors, invariant drifts and cost of both formulations; draw one run.

    Parameters
    ----------
    t1, h : float
        Final time and fixed step.
    method : str, optional
        One method (default: every method of :data:`METHODS`).
    plot : str or path-like, optional
        Write :func:`draw` of ``method`` (default rkmk4_opt), semidirect, to this file
        (matplotlib is checked first).

    Returns
    -------
    dict
        ``{(method, formulation): SecondOrderSolution}``.
    """
    begin_simulation(__doc__, plot)
    ref_R, ref_w, what = _references(t1)
    print(f"t in [0, {t1:g}], h = {h:g}; error against {what}\n")

    def row(sol, seconds):
        inv = invariants(sol)
        return (f"{np.linalg.norm(sol.g[-1] - ref_R):>11.2e} {np.linalg.norm(sol.w[-1] - ref_w):>11.2e} "
                f"{drift(inv['H'])[0]:>9.2e} {drift(inv['L_z'])[0]:>9.2e} "
                f"{drift(inv['I3 omega3'])[0]:>10.2e} {orthogonality(sol):>8.1e} {seconds:>6.2f}")

    header = (f"{'method':<10} {'form':<10} {'|R - R_ref|':>11} {'|w - w_ref|':>11} {'max|dH|':>9} "
              f"{'max|dLz|':>9} {'max|dI3w3|':>10} {'|RtR-I|':>8} {'s':>6}")
    runs = formulation_table(run, [method] if method else METHODS, h, t1, header, row)
    if plot:
        draw(runs[method or "rkmk4_opt", "semidirect"], plot, h)
    return runs


def main(argv=None):
    """``python -m lieflow.examples.heavy_top [--t1 T] [--method M] [--h H] [--plot FILE]``."""
    example_main(argv, simulate, __doc__, "write omega and the invariants' errors (PNG)")


if __name__ == "__main__":
    main()
