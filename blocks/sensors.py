"""Sampled sensors of the paper's robot (section IV.A): IMU, pressure/depth (eq. 25), overhead camera,
and the Kalman filter that smooths the camera track.

Every sensor samples at ``offset + k / rate`` (k >= 0) and holds its reading in between (zero-order
hold).  The sample instants are structure (``structure: {rate: 50, offset: 0}``) because the whole
batch shares one event schedule; noise, bias and quantisation are parameters, so they can differ per
batch member.  A reading is ``quantise(true + bias + std * N(0, 1), quantum)``; ``quantum = 0``
means no quantisation.  Noise comes from the block's own seeded generator (its state is part of the
simulation state, so a saved and restored run draws the same numbers).
"""
from __future__ import annotations

import numpy as np

from robofish.framework import Block, Param, Port, State, register

DEG = np.pi / 180.0


def _reading(true, bias, std, quantum, rng):
    """true + bias + white noise, then rounded to a multiple of ``quantum`` (0: not rounded)."""
    true = np.asarray(true, dtype=float)
    v = true + bias + std * rng.standard_normal(true.shape)
    q = np.where(quantum > 0, quantum, 1.0)
    return np.where(quantum > 0, np.round(v / q) * q, v)


def _wrap(angle):
    """Angle into [-π, π)."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def euler_from_q(q):
    """Roll, pitch (nose up +), yaw of a scalar-first quaternion, as the RigidBody reports them."""
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    roll = np.arctan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
    pitch = np.arcsin(np.clip(2.0 * (q0 * q2 - q1 * q3), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
    return np.stack([roll, pitch, yaw])


def _cross(a, b):
    """a × b for (3, N) arrays (np.cross is slow on small batches)."""
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def gravity_in_body(q, g):
    """Rᵀ [0, 0, g]: gravity (inertial Z down) in body coordinates."""
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    return np.stack([2.0 * (q1 * q3 - q0 * q2) * g, 2.0 * (q2 * q3 + q0 * q1) * g,
                     (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3) * g])


class Sampled(Block):
    """Base of the sampled blocks: ``rate`` [Hz] and ``offset`` [s] fix the sample instants."""

    feedthrough = {}  # outputs are held discrete states: they break algebraic loops

    def _sampling(self, rate, offset, **structure):
        rate, offset = float(rate), float(offset)
        if not rate > 0:
            raise ValueError(f"rate must be positive (Hz), got {rate}")
        if offset < 0:
            raise ValueError(f"offset must be >= 0 s, got {offset}")
        self.sample = (1.0 / rate, offset)
        self.structure = {"rate": rate, "offset": offset, **structure}


@register
class IMU(Sampled):
    """Attitude, angular rate and specific force, sampled and held (paper: 50 Hz; accuracy
    roll 1°, pitch 1°, yaw 2°, angular rate 0.5°/s — the default noise standard deviations)."""

    summary = "IMU: attitude, angular rate, specific force (sampled, noisy, held)"
    uses_rng = True
    inputs = (
        Port("q", 4, "1", "attitude quaternion (body to inertial)"),
        Port("omega", 3, "rad/s", "body angular velocity"),
        Port("V", 3, "m/s", "body linear velocity"),
        Port("F", 3, "N", "total force on the body (body frame), e.g. sum.F"),
    )
    outputs = (
        Port("attitude", 3, "rad", "measured roll, pitch, yaw"),
        Port("rate", 3, "rad/s", "measured body angular rate"),
        Port("accel", 3, "m/s^2", "measured specific force (V̇ + ω×V − Rᵀg), body frame"),
    )
    discrete_states = (
        State("attitude", 3, "rad", "held attitude reading"),
        State("rate", 3, "rad/s", "held rate reading"),
        State("accel", 3, "m/s^2", "held specific-force reading"),
    )
    params = (
        Param("attitude_std", [1 * DEG, 1 * DEG, 2 * DEG], "rad", "noise std of roll, pitch, yaw", (0.0, None)),
        Param("attitude_bias", [0.0, 0.0, 0.0], "rad", "bias of roll, pitch, yaw"),
        Param("attitude_quantum", 0.0, "rad", "attitude resolution (0: none)", (0.0, None)),
        Param("rate_std", [0.5 * DEG] * 3, "rad/s", "noise std of the angular rate", (0.0, None)),
        Param("rate_bias", [0.0, 0.0, 0.0], "rad/s", "gyro bias"),
        Param("rate_quantum", 0.0, "rad/s", "rate resolution (0: none)", (0.0, None)),
        Param("accel_std", [0.02] * 3, "m/s^2", "noise std of the specific force", (0.0, None)),
        Param("accel_bias", [0.0, 0.0, 0.0], "m/s^2", "accelerometer bias"),
        Param("accel_quantum", 0.0, "m/s^2", "accelerometer resolution (0: none)", (0.0, None)),
        Param("mass", [2.517, 6.257, 6.257], "kg", "m_xx, m_yy, m_zz: must match the body's", (1e-9, None)),
        Param("g", 9.8, "m/s^2", "gravity", (0.0, None)),
    )

    def __init__(self, rate=50.0, offset=0.0):
        self._sampling(rate, offset)

    def update(self, t, x, u, p, rng):
        q, w, V, F, m = u.q, u.omega, u.V, u.F, p.mass
        # eq. 18 solved for V̇, plus the transport term: the kinematic acceleration in body axes
        vdot = (F - _cross(w, m * V)) / m
        specific = vdot + _cross(w, V) - gravity_in_body(q, p.g)
        att = _reading(euler_from_q(q), p.attitude_bias, p.attitude_std, p.attitude_quantum, rng)
        att[0], att[2] = _wrap(att[0]), _wrap(att[2])
        return {"attitude": att,
                "rate": _reading(w, p.rate_bias, p.rate_std, p.rate_quantum, rng),
                "accel": _reading(specific, p.accel_bias, p.accel_std, p.accel_quantum, rng)}

    @staticmethod
    def output(t, x, u, p, y):
        for i in range(3):
            y.attitude[i] = x.attitude[i]
            y.rate[i] = x.rate[i]
            y.accel[i] = x.accel[i]


@register
class PressureSensor(Sampled):
    """Hydrostatic pressure p = p_atm + ρ g h (eq. 25) and the depth it implies."""

    summary = "Pressure sensor and depth estimate, eq. 25 (sampled, noisy, held)"
    uses_rng = True
    inputs = (Port("depth", 1, "m", "true depth h of the sensor (inertial Z, down positive)"),)
    outputs = (
        Port("pressure", 1, "Pa", "measured absolute pressure"),
        Port("depth", 1, "m", "depth estimate (p - p_atm) / (ρ g)"),
    )
    discrete_states = (State("pressure", 1, "Pa", "held pressure reading", start=101325.0),)
    params = (
        Param("rho", 1000.0, "kg/m^3", "water density ρ", (1e-9, None)),
        Param("g", 9.8, "m/s^2", "gravity", (1e-9, None)),
        Param("p_atm", 101325.0, "Pa", "atmospheric pressure at the surface (0: gauge sensor)", (0.0, None)),
        Param("std", 20.0, "Pa", "noise std (20 Pa is about 2 mm of water)", (0.0, None)),
        Param("bias", 0.0, "Pa", "pressure bias"),
        Param("quantum", 0.0, "Pa", "pressure resolution (0: none)", (0.0, None)),
    )

    def __init__(self, rate=50.0, offset=0.0):
        self._sampling(rate, offset)

    def update(self, t, x, u, p, rng):
        true = p.p_atm + p.rho * p.g * u.depth  # eq. 25
        return {"pressure": _reading(true[None, :], p.bias, p.std, p.quantum, rng)}

    @staticmethod
    def output(t, x, u, p, y):
        y.pressure[0] = x.pressure[0]
        y.depth[0] = (x.pressure[0] - p.p_atm) / (p.rho * p.g)


@register
class OverheadCamera(Sampled):
    """Planar position from the overhead tracking camera at its frame rate.  Outside the tank's
    field of view (paper: 400 cm × 200 cm) the last reading is held and ``visible`` drops to 0."""

    summary = "Overhead camera: planar X, Y at the frame rate inside the tank (noisy, held)"
    uses_rng = True
    inputs = (Port("xy", 2, "m", "true inertial X, Y"),)
    outputs = (
        Port("xy", 2, "m", "measured X, Y"),
        Port("visible", 1, "1", "1 if the last frame saw the fish, else 0"),
    )
    discrete_states = (
        State("xy", 2, "m", "held X, Y reading"),
        State("visible", 1, "1", "held visibility flag"),
    )
    params = (
        Param("std", 0.01, "m", "tracking noise std per axis", (0.0, None)),
        Param("bias", [0.0, 0.0], "m", "X, Y bias (camera calibration error)"),
        Param("quantum", 4.0 / 1280, "m", "pixel size on the water (4 m over 1280 px)", (0.0, None)),
        Param("tank_min", [-2.0, -1.0], "m", "X, Y of the tank's near corner", (None, None)),
        Param("tank_max", [2.0, 1.0], "m", "X, Y of the tank's far corner", (None, None)),
    )

    def __init__(self, rate=25.0, offset=0.0):
        self._sampling(rate, offset)

    def update(self, t, x, u, p, rng):
        seen = np.all((u.xy >= p.tank_min) & (u.xy <= p.tank_max), axis=0)
        reading = _reading(u.xy, p.bias, p.std, p.quantum, rng)
        return {"xy": np.where(seen, reading, x.xy), "visible": seen[None, :].astype(float)}

    @staticmethod
    def output(t, x, u, p, y):
        y.xy[0] = x.xy[0]
        y.xy[1] = x.xy[1]
        y.visible[0] = x.visible[0]


# ------------------------------------------------------------------------------- Kalman filter
def cv_model(dt, accel_std):
    """Constant-velocity model of one axis: F and the discrete white-noise-acceleration Q
    (as filterpy's ``Q_discrete_white_noise(2, dt, var)``), batched over accel_std (N,)."""
    F = np.array([[1.0, dt], [0.0, 1.0]])
    G = np.array([[0.25 * dt**4, 0.5 * dt**3], [0.5 * dt**3, dt**2]])
    return F, G[None, :, :] * (accel_std**2)[:, None, None]


@register
class TrackKalman(Sampled):
    """Kalman filter on the camera track: planar position and velocity with a constant-velocity
    model (X and Y are independent axes, each with state [position, velocity]).  The first visible
    frame initialises it; frames with ``visible = 0`` only predict.  Run it at the camera's rate and
    offset, declared after the camera, so each frame is filtered the instant it arrives."""

    summary = "Kalman filter (constant velocity) on the camera's X, Y: position and velocity"
    inputs = (
        Port("xy", 2, "m", "camera reading X, Y"),
        Port("visible", 1, "1", "camera visibility flag"),
    )
    outputs = (
        Port("xy", 2, "m", "filtered X, Y"),
        Port("v", 2, "m/s", "filtered inertial velocity Vx, Vy"),
        Port("course", 1, "rad", "course over ground atan2(VY, VX): where the fish goes, not where it points"),
    )
    discrete_states = (
        State("s", 4, "1", "state [X, VX, Y, VY]"),
        State("P", 8, "1", "covariances of the X then Y axis, 2×2 row-major each"),
        State("ready", 1, "1", "1 once initialised by a visible frame"),
    )
    params = (
        Param("meas_std", 0.01, "m", "camera noise std assumed by the filter", (1e-9, None)),
        Param("accel_std", 0.02, "m/s^2", "process noise: std of the unmodelled acceleration", (1e-12, None)),
        Param("v0_std", 0.1, "m/s", "initial velocity uncertainty", (1e-9, None)),
    )

    def __init__(self, rate=25.0, offset=0.0):
        self._sampling(rate, offset)

    def update(self, t, x, u, p, rng):
        dt = self.sample[0]
        n = x.s.shape[1]
        s = x.s.T.reshape(n, 2, 2).copy()          # (N, axis, [pos, vel])
        P = x.P.T.reshape(n, 2, 2, 2).copy()       # (N, axis, 2, 2)
        F, Q = cv_model(dt, np.broadcast_to(p.accel_std, (n,)))
        r2 = np.broadcast_to(p.meas_std, (n,)) ** 2
        z = u.xy.T                                  # (N, axis)
        seen = np.broadcast_to(u.visible, (n,)) > 0.5
        ready = x.ready[0] > 0.5
        # predict (members not yet initialised keep their zero state)
        s = s @ F.T
        P = F @ P @ F.T + Q[:, None]
        # update with H = [1, 0]
        S = P[..., 0, 0] + r2[:, None]
        K = P[..., :, 0] / S[..., None]
        innov = z - s[..., 0]
        s_upd = s + K * innov[..., None]
        P_upd = P - K[..., :, None] * P[..., None, 0, :]
        s = np.where(seen[:, None, None], s_upd, s)
        P = np.where(seen[:, None, None, None], P_upd, P)
        # first visible frame: start at the measurement, at rest, with the initial uncertainty
        start = seen & ~ready
        s0 = np.stack([z, np.zeros_like(z)], axis=-1)
        P0 = np.zeros((n, 2, 2, 2))
        P0[..., 0, 0] = r2[:, None]
        P0[..., 1, 1] = np.broadcast_to(p.v0_std, (n,))[:, None] ** 2
        s = np.where(start[:, None, None], s0, s)
        P = np.where(start[:, None, None, None], P0, P)
        keep = ~(ready | seen)  # never seen: stay uninitialised
        s = np.where(keep[:, None, None], 0.0, s)
        return {"s": s.reshape(n, 4).T, "P": P.reshape(n, 8).T,
                "ready": (ready | seen)[None, :].astype(float)}

    @staticmethod
    def output(t, x, u, p, y):
        y.xy[0] = x.s[0]
        y.v[0] = x.s[1]
        y.xy[1] = x.s[2]
        y.v[1] = x.s[3]
        y.course[0] = np.arctan2(x.s[3], x.s[1])
