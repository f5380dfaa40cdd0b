"""The blocks' quaternion maths, written once: a scalar-first attitude quaternion q0..q3, body to
inertial, Z-Y-X Euler angles and C(q) as the paper's eqs. 20-23 (pitch nose up positive, see
docs/model.md).  Kernel helpers: numba inlines them, the tracer follows them, numpy broadcasts."""
import numpy as np

from ..framework import kernel_helper


@kernel_helper
def euler_from_q(q):
    """(roll φ, pitch θ, yaw ψ) of q, eqs. (20)-(22); the arcsine's argument clamped to [-1, 1]."""
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    roll = np.arctan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))  # (20)
    s = 2.0 * (q0 * q2 - q1 * q3)  # (21) in the standard sense, nose up positive
    pitch = np.arcsin(np.minimum(np.maximum(s, -1.0), 1.0))
    yaw = np.arctan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))  # (22)
    return roll, pitch, yaw


@kernel_helper
def gravity_in_body(q, g):
    """Rᵀ [0, 0, g]: gravity (inertial Z down) in body coordinates, g times the third row of C(q)
    (eq. 23; equal to eq. 12)."""
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    return (g * 2.0 * (q1 * q3 - q0 * q2), g * 2.0 * (q0 * q1 + q2 * q3),
            g * (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3))
