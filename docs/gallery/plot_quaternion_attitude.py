"""
Attitude as a unit quaternion, read out as Euler angles
=======================================================

A torque-free rigid body spun close to its intermediate axis tumbles (the Dzhanibekov
effect). The attitude is integrated on the unit quaternions ``lf.S3``, stored as
``(x, y, z, w)`` (scalar last, as SciPy), with the body rates ``w``:
``q' = q (w/2, 0)``, ``I w' = (I w) x w``. SciPy's ``Rotation`` converts the stored
quaternions to Euler angles (``lf.S3.to_scipy(sol.g).as_euler("ZYX")``), and the same
problem on SO(3) gives the same trajectory. Near pitch +-90 degrees the Euler angles are
singular (gimbal lock), which is where yaw and roll swing fast: the quaternions
themselves have no such trouble.
"""

import matplotlib.pyplot as plt
import numpy as np
from scipy.spatial.transform import Rotation

import lieflow as lf

inertia = np.array([10.0, 20.0, 30.0])           # kg m^2


def accel(t, q, w):                              # Euler's equations, no torque
    return np.cross(inertia * w, w) / inertia


q0 = lf.S3.from_scipy(Rotation.from_euler("ZYX", [30.0, 10.0, 0.0], degrees=True))
w0 = np.array([0.1, 2.0, 0.05])                  # rad/s, near the intermediate axis
sol = lf.solve_second_order(accel, q0, w0, (0.0, 20.0), h=0.02, group=lf.S3, method="rkmk4")

angles = lf.S3.to_scipy(sol.g).as_euler("ZYX")   # (yaw, pitch, roll) in rad, each in (-pi, pi]
angles = np.degrees(np.unwrap(angles, axis=0))   # without the jumps at +-180 degrees
unit = np.abs(np.linalg.norm(sol.g, axis=1) - 1).max()
same = lf.solve_second_order(accel, lf.S3.to_matrix(q0), w0, (0.0, 20.0), h=0.02,
                             group=lf.SO3, method="rkmk4")
print(f"max | |q| - 1 |: {unit:.1e}")
print(f"S3 and SO(3) runs differ by {np.abs(lf.S3.to_matrix(sol.g) - same.g).max():.1e}")

fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4), layout="constrained")
for k, label in enumerate(["yaw", "pitch", "roll"]):
    ax1.plot(sol.t, angles[:, k], label=label)
ax1.set(xlabel="t (s)", ylabel="angle (deg)", title="Euler angles ZYX (SciPy), unwrapped")
ax1.legend()
for k, label in enumerate(["w1", "w2", "w3"]):
    ax2.plot(sol.t, sol.w[:, k], label=label)
ax2.set(xlabel="t (s)", ylabel="body rate (rad/s)", title="body rates: the flips")
ax2.legend()
plt.show()
