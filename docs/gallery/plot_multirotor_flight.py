"""
A multirotor flight on SE(3)
============================

Seed Example 2: a multirotor whose pose ``q`` is on SE(3) and whose body velocity
``v = (rho, omega)`` (translation first) obeys ``q' = q hat(v)``,
``I v' = ad_v^T I v + F``. :mod:`lieflow.examples.multirotor` supplies ``accel`` with a
simple altitude and attitude controller: the vehicle hovers at 10 m, then banks into a
climbing turn. :func:`lieflow.solve_second_order` integrates it on ``SE(3) x| se(3)``.

The axes are NED, so the altitude is ``-p_z``; the path is drawn in east, north and
altitude axes.
"""

import matplotlib.pyplot as plt
import numpy as np

import lieflow as lf
from lieflow.examples import multirotor as mr

sol = lf.solve_second_order(mr.accel, mr.Q0, mr.V0, (0.0, 25.0), h=0.05, group=lf.SE3,
                            method="rkmk4_opt")
R, p = sol.g[:, :3, :3], sol.g[:, :3, 3]
print(sol.message, f"{len(sol.t) - 1} steps, {sol.nfev} accel calls")
print("altitude at t = 25:", round(float(-p[-1, 2]), 3), "m")
print("max ||R^T R - I|| along the flight:",
      f"{np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max():.1e}")

fig = plt.figure(figsize=(11, 4.5), layout="constrained")
ax = fig.add_subplot(1, 2, 1, projection="3d")
east, north, altitude = p[:, 1], p[:, 0], -p[:, 2]
ax.plot(east, north, altitude)
ax.scatter(east[0], north[0], altitude[0], color="green", label="start")
ax.scatter(east[-1], north[-1], altitude[-1], color="red", label="end")
ax.set(xlabel="east (m)", ylabel="north (m)", zlabel="altitude (m)", title="path")
ax.view_init(elev=20, azim=-150)
ax.legend()

ax2 = fig.add_subplot(1, 2, 2)
roll, pitch, yaw = mr.euler_angles(R)
for angle, label in ((roll, "roll"), (pitch, "pitch"), (np.unwrap(yaw), "yaw (unwrapped)")):
    ax2.plot(sol.t, angle, label=label)
ax2.set(xlabel="t (s)", ylabel="angle (rad)", title="attitude")
ax2.legend()
plt.show()
