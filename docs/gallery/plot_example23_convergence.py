"""
Convergence on Example 23 (a small Figure 1)
============================================

The seed's Figure 1 experiment at coarse steps: seed Example 23 on SO(3), with the
corrected field ``xi(y) = vee(A y + y^T A)``, ``A = 3 sin(y - y^T)`` (ERRATA 1), from
``y0 = exp((0.3, -0.2, 0.5))`` over ``t in [0, 10]``. The error of ``R(10)`` is the
angle ``||log(R_ref^T R)||`` to SciPy's DOP853 at ``rtol = atol = 1e-13``.

Left: error against step size; as ``h`` shrinks, each slope tends to the method's order
(these steps are coarse, and some methods are not there yet). Right: how far
``R(10)`` is from SO(3). Classical RK4 on the 9 matrix entries leaves the group at
order 4; the Lie group methods stay on it to round-off, whatever the step.
``make demo`` runs the full experiment (7 methods, ``h`` down to ``1e-4``).
"""

import matplotlib.pyplot as plt
import numpy as np

import lieflow as lf
from lieflow.examples import example23

R_ref = example23.reference()                    # DOP853 on the embedding, cached
hs = [0.2, 0.1, 0.05, 0.025, 0.0125]
methods = ["cg3", "rk4", "rkmk4_opt", "cf4", "rkmk6"]

fig, (ax_err, ax_det) = plt.subplots(1, 2, figsize=(10, 4), layout="constrained")
for name in methods:
    errors, defects = [], []
    for h in hs:
        sol = lf.solve(example23.generator, example23.Y0, (0.0, 10.0), h=h, method=name,
                       action=lf.LeftAction(lf.SO3))
        R = sol.y[-1]
        errors.append(np.linalg.norm(lf.SO3.log(R_ref.T @ R)))
        defects.append(abs(np.linalg.det(R) - 1.0))
    order = np.polyfit(np.log(hs[-3:]), np.log(errors[-3:]), 1)[0]
    print(f"{name:10s} order {lf.get_method(name).order}, observed slope {order:4.2f}, "
          f"error at h = {hs[-1]}: {errors[-1]:.1e}")
    ax_err.loglog(hs, errors, "o-", label=f"{name} (slope {order:.1f})")
    ax_det.loglog(hs, np.maximum(defects, 1e-17), "o-", label=name)

ax_err.set(xlabel="step h", ylabel="error ||log(R_ref^T R)|| at t = 10",
           title="error against step")
ax_det.set(xlabel="step h", ylabel="|det R - 1| at t = 10 (floored at 1e-17)",
           title="distance from SO(3)")
for ax in (ax_err, ax_det):
    ax.set_xticks(hs, [f"{h:g}" for h in hs])
    ax.minorticks_off()
ax_err.legend()
ax_det.legend()
plt.show()
