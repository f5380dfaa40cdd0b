"""The blocks' attitude maths, written once: a scalar-first attitude quaternion q0..q3, body to
inertial, its rotation matrix C(q) (eq. 23), Z-Y-X Euler angles (eqs. 20-22, pitch nose up positive,
see docs/model.md) and angles wrapped into [-π, π).  Kernel helpers: numba inlines them, the tracer
follows them, numpy broadcasts."""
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
def body_to_inertial(q, v):
    """C(q) v: a body-frame 3-vector in inertial coordinates (eq. 19's Ẋ = C(q) V, C of eq. 23)."""
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    vx, vy, vz = v[0], v[1], v[2]
    return ((q0*q0 + q1*q1 - q2*q2 - q3*q3) * vx + 2*(q1*q2 - q0*q3) * vy + 2*(q1*q3 + q0*q2) * vz,
            2*(q1*q2 + q0*q3) * vx + (q0*q0 - q1*q1 + q2*q2 - q3*q3) * vy + 2*(q2*q3 - q0*q1) * vz,
            2*(q1*q3 - q0*q2) * vx + 2*(q0*q1 + q2*q3) * vy + (q0*q0 - q1*q1 - q2*q2 + q3*q3) * vz)


@kernel_helper
def gravity_in_body(q, g):
    """Rᵀ [0, 0, g]: gravity (inertial Z down) in body coordinates, g times the third row of C(q)
    (eq. 23; equal to eq. 12)."""
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    return (g * 2.0 * (q1 * q3 - q0 * q2), g * 2.0 * (q0 * q1 + q2 * q3),
            g * (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3))


@kernel_helper
def wrap_angle(angle):
    """Angle into [-π, π) [rad]."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi
