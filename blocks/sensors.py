"""Sampled sensors of the paper's robot (section IV.A): IMU, pressure/depth (eq. 25), overhead camera,
and the Kalman filter that smooths the camera track.

Every sensor samples at ``offset + k / rate`` (k >= 0) and holds its reading in between (zero-order
hold).  The sample instants are structure (``structure: {rate: 50, offset: 0}``) because the whole
batch shares one event schedule; noise, bias and quantisation are parameters, so they can differ per
batch member.  A reading is ``quantise(true + bias + std * N(0, 1), quantum)``; ``quantum = 0``
means no quantisation.  Noise is the counter-based ``rng.normal(k)`` of the update convention
(robofish.framework, robofish.noise): a pure function of (member seed, block, sample index, k), so a
saved and restored run, a batch member and a native FMU draw the same numbers.  Each quantity has a
fixed draw index k, listed in its block's docstring.

The updates are kernels (scalar component arithmetic, ``where``): the same source runs batched in
numpy and is traced into C.
"""
from __future__ import annotations

import numpy as np

from .quaternion import euler_from_q, gravity_in_body  # noqa: F401  (also read from here)
from ..framework import Block, Param, Port, State, register, where

DEG = np.pi / 180.0


def _reading(true, bias, std, quantum, z):
    """true + bias + std·z (z a standard normal draw), then rounded to a multiple of ``quantum``
    (0: not rounded; np.round rounds half to even)."""
    v = true + bias + std * z
    q = where(quantum > 0, quantum, 1.0)
    return where(quantum > 0, np.round(v / q) * q, v)


def wrap_angle(angle):
    """Angle into [-π, π)."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def _cross(a, b):
    """a × b of two 3-vectors given by components."""
    return a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]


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
    roll 1°, pitch 1°, yaw 2°, angular rate 0.5°/s — the default noise standard deviations).
    Draws: attitude k = 0..2, rate 3..5, specific force 6..8."""

    summary = "IMU: attitude, angular rate, specific force (sampled, noisy, held)"
    uses_rng = True
    inputs = (
        Port("q", 4, "1", "attitude quaternion (body to inertial)"),
        Port("omega", 3, "rad/s", "body angular velocity"),
        Port("V", 3, "m/s", "body linear velocity"),
        Port("F", 3, "N", "total force on the body (body frame), e.g. body.F (what feeds it)"),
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

    def update(self, t, x, u, p, xn, rng):
        q, w, V, F, m = u.q, u.omega, u.V, u.F, p.mass
        roll, pitch, yaw = euler_from_q(q)
        xn.attitude[0] = wrap_angle(_reading(roll, p.attitude_bias[0], p.attitude_std[0], p.attitude_quantum, rng.normal(0)))
        xn.attitude[1] = _reading(pitch, p.attitude_bias[1], p.attitude_std[1], p.attitude_quantum, rng.normal(1))
        xn.attitude[2] = wrap_angle(_reading(yaw, p.attitude_bias[2], p.attitude_std[2], p.attitude_quantum, rng.normal(2)))
        # eq. 18 solved for V̇, plus the transport term: the kinematic acceleration in body axes
        w_mV = _cross(w, (m[0] * V[0], m[1] * V[1], m[2] * V[2]))
        w_V = _cross(w, V)
        g_body = gravity_in_body(q, p.g)
        for i in range(3):
            specific = (F[i] - w_mV[i]) / m[i] + w_V[i] - g_body[i]
            xn.rate[i] = _reading(w[i], p.rate_bias[i], p.rate_std[i], p.rate_quantum, rng.normal(3 + i))
            xn.accel[i] = _reading(specific, p.accel_bias[i], p.accel_std[i], p.accel_quantum, rng.normal(6 + i))

    @staticmethod
    def output(t, x, u, p, y):
        for i in range(3):
            y.attitude[i] = x.attitude[i]
            y.rate[i] = x.rate[i]
            y.accel[i] = x.accel[i]


@register
class PressureSensor(Sampled):
    """Hydrostatic pressure p = p_atm + ρ g h (eq. 25) and the depth it implies.  Draw: k = 0."""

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

    def update(self, t, x, u, p, xn, rng):
        true = p.p_atm + p.rho * p.g * u.depth  # eq. 25
        xn.pressure[0] = _reading(true, p.bias, p.std, p.quantum, rng.normal(0))

    @staticmethod
    def output(t, x, u, p, y):
        y.pressure[0] = x.pressure[0]
        y.depth[0] = (x.pressure[0] - p.p_atm) / (p.rho * p.g)


@register
class OverheadCamera(Sampled):
    """Planar position from the overhead tracking camera at its frame rate.  Outside the tank's
    field of view (paper: 400 cm × 200 cm) the last reading is held and ``visible`` drops to 0.
    Draws: X k = 0, Y k = 1."""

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

    def update(self, t, x, u, p, xn, rng):
        seen = ((u.xy[0] >= p.tank_min[0]) & (u.xy[0] <= p.tank_max[0])
                & (u.xy[1] >= p.tank_min[1]) & (u.xy[1] <= p.tank_max[1]))
        for i in range(2):
            reading = _reading(u.xy[i], p.bias[i], p.std, p.quantum, rng.normal(i))
            xn.xy[i] = where(seen, reading, x.xy[i])
        xn.visible[0] = where(seen, 1.0, 0.0)

    @staticmethod
    def output(t, x, u, p, y):
        y.xy[0] = x.xy[0]
        y.xy[1] = x.xy[1]
        y.visible[0] = x.visible[0]


# ------------------------------------------------------------------------------- Kalman filter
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

    def update(self, t, x, u, p, xn, rng):
        dt = self.sample[0]
        # discrete white-noise acceleration Q = σ² [[dt⁴/4, dt³/2], [dt³/2, dt²]]
        # (filterpy's Q_discrete_white_noise(2, dt, σ²))
        var = p.accel_std * p.accel_std
        q00, q01, q11 = 0.25 * dt**4 * var, 0.5 * dt**3 * var, dt**2 * var
        r2 = p.meas_std * p.meas_std
        seen = u.visible > 0.5
        ready = x.ready[0] > 0.5
        start = seen & (x.ready[0] <= 0.5)             # first visible frame
        unseen = (x.ready[0] <= 0.5) & (u.visible <= 0.5)  # never seen yet: stay at zero
        for a in range(2):  # X then Y: independent axes, state [position, velocity]
            i, j = 2 * a, 4 * a
            pos, vel = x.s[i], x.s[i + 1]
            P00, P01, P10, P11 = x.P[j], x.P[j + 1], x.P[j + 2], x.P[j + 3]
            # predict: s = F s, P = F P Fᵀ + Q with F = [[1, dt], [0, 1]]
            pos = pos + dt * vel
            P00, P01, P10, P11 = (P00 + dt * P10 + dt * (P01 + dt * P11) + q00, P01 + dt * P11 + q01,
                                  P10 + dt * P11 + q01, P11 + q11)
            # correct with H = [1, 0]: S = P00 + R, K = P[:, 0] / S, P -= K P[0, :]
            S = P00 + r2
            K0, K1 = P00 / S, P10 / S
            innov = u.xy[a] - pos
            # the first visible frame starts at the measurement, at rest, with the initial uncertainty
            xn.s[i] = where(start, u.xy[a], where(seen, pos + K0 * innov, where(unseen, 0.0, pos)))
            xn.s[i + 1] = where(start, 0.0, where(seen, vel + K1 * innov, where(unseen, 0.0, vel)))
            xn.P[j] = where(start, r2, where(seen, P00 - K0 * P00, P00))
            xn.P[j + 1] = where(start, 0.0, where(seen, P01 - K0 * P01, P01))
            xn.P[j + 2] = where(start, 0.0, where(seen, P10 - K1 * P00, P10))
            xn.P[j + 3] = where(start, p.v0_std * p.v0_std, where(seen, P11 - K1 * P01, P11))
        xn.ready[0] = where(ready | seen, 1.0, 0.0)


    @staticmethod
    def output(t, x, u, p, y):
        y.xy[0] = x.s[0]
        y.v[0] = x.s[1]
        y.xy[1] = x.s[2]
        y.v[1] = x.s[3]
        y.course[0] = np.arctan2(x.s[3], x.s[1])
