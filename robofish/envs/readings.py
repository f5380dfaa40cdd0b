"""What the tasks read of the plant after a period, as columns: one value per member of each
component (X, Y, Z, ...), so one task code serves both ways of computing it.

- :class:`BatchReadings`: N members, each column an (N,) numpy array (the vector env);
- :class:`OneReadings`: one member, each column a Python float (a single env: numpy on one-row
  arrays costs ~1 µs a call, the float arithmetic ~50 ns).

The two give the same bits: + - * / and sqrt are correctly rounded in IEEE arithmetic whether numpy
or Python computes them, in the same order here; the transcendental functions (sin, cos, atan2) of
:data:`ONE` are numpy's own where numpy may use SIMD versions that differ from libm (AVX-512's SVML)
and libm's otherwise (``tests/test_envs_speed.py`` compares them with numpy's on arrays).

Notation (Fossen's): ``xyz`` position [m] inertial, Z down; ``uvw`` body velocity [m/s]; ``pqr``
body angular velocity [rad/s]; ``rpy`` roll, pitch, yaw [rad]; ``rot`` the body -> inertial
rotation, ``rot[i][j]`` its entry (i, j) (eq. 23); ``leader_xyz``, ``leader_psi`` (its yaw) of a
leader fish.  The array views ``position``, ``euler``,
``V``, ``omega``, ``R``, ``leader_position``, ``leader_yaw`` ((N, ...) as before) serve the
renderers and callers outside the tasks.
"""
from __future__ import annotations

import math

import numpy as np


def _numpy_may_differ_from_libm() -> bool:
    """Whether numpy's float64 sin/cos/atan2 may dispatch to SIMD code (SVML, AVX-512) on this CPU."""
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features
    except ImportError:  # pragma: no cover - numpy < 2
        try:
            from numpy.core._multiarray_umath import __cpu_features__ as features
        except ImportError:
            return True
    return bool(features.get("AVX512_SKX", False) or features.get("AVX512F", False))


class BatchMaths:
    """Column maths on (N,) arrays."""

    sqrt, sin, cos, atan2, degrees, abs = np.sqrt, np.sin, np.cos, np.arctan2, np.degrees, np.abs

    @staticmethod
    def where(condition, a, b):
        return np.where(condition, a, b)

    @staticmethod
    def columns(v: np.ndarray) -> tuple:
        """A goal's (N, k) array as k columns."""
        return tuple(v[:, i] for i in range(v.shape[1]))

    @staticmethod
    def row_at(table: np.ndarray, index, offset: int) -> tuple:
        """Row ``index + offset`` (clipped to the last) of each member's (N, rows, k) table, as columns."""
        i = np.minimum(index.astype(np.int64) + offset, table.shape[1] - 1)
        return BatchMaths.columns(table[np.arange(len(i)), i])


def _numpy_scalar(f):
    return lambda *x: float(f(*x))


def _nan_beyond(f):
    """``f`` of a finite argument; NaN (numpy's answer) where libm's raises (sin(inf))."""
    return lambda x: f(x) if math.isfinite(x) else math.nan


class OneMaths:
    """Column maths on Python floats (the same bits as :class:`BatchMaths`)."""

    sqrt, abs = math.sqrt, abs
    if _numpy_may_differ_from_libm():   # pragma: no cover - AVX-512 machines
        sin, cos, atan2 = (staticmethod(_numpy_scalar(f)) for f in (np.sin, np.cos, np.arctan2))
    else:
        sin, cos, atan2 = staticmethod(_nan_beyond(math.sin)), staticmethod(_nan_beyond(math.cos)), math.atan2
    degrees = math.degrees          # x * (180 / pi), numpy's rad2deg

    @staticmethod
    def where(condition, a, b):
        return a if condition else b

    @staticmethod
    def columns(v) -> tuple:
        return v

    @staticmethod
    def row_at(table, index, offset: int) -> tuple:
        return table[min(int(index) + offset, len(table) - 1)]


BATCH, ONE = BatchMaths(), OneMaths()


def rotation_columns(q0, q1, q2, q3) -> tuple:
    """Body -> inertial rotation from the unit quaternion (scalar first), eq. 23: rows of columns."""
    return ((1 - 2 * (q2 * q2 + q3 * q3), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)),
            (2 * (q1 * q2 + q0 * q3), 1 - 2 * (q1 * q1 + q3 * q3), 2 * (q2 * q3 - q0 * q1)),
            (2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1 * q1 + q2 * q2)))


class _Columns:
    """The shared part: frames and lengths on columns."""

    m = BATCH

    def to_body(self, v) -> tuple:
        """Inertial vector (3 columns) in the body frame: R^T v."""
        x, y, z = v
        (a, b, c), (d, e, f), (g, h, i) = self.rot
        return (a * x + d * y + g * z, b * x + e * y + h * z, c * x + f * y + i * z)

    def norm(self, v):
        x, y, z = v
        return self.m.sqrt(x * x + y * y + z * z)

    def minus(self, a, b) -> tuple:
        return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


BODY_PORTS = ("position", "q", "euler", "V", "omega")


def one_member_signals(plant) -> list:
    """The signal columns :class:`OneReadings` reads (body ports, then the leader's), in its order."""
    keys = [f"{plant.body}.{port}" for port in BODY_PORTS]
    if plant.leader is not None:
        keys += [f"{plant.leader}.position", f"{plant.leader}.euler"]
    return [i for k in keys for i in range(*plant.layout.output_slice(k).indices(10 ** 9))]


class BatchReadings(_Columns):
    """Every member of ``plant`` (arrays, views of one copy of the body's signals)."""

    m = BATCH

    def __init__(self, plant):
        self.position, q, self.euler, self.V, self.omega = plant.body_outputs(BODY_PORTS)
        self.xyz, self.rpy, self.uvw, self.pqr = (BATCH.columns(a) for a in (self.position, self.euler, self.V, self.omega))
        self.rot = rotation_columns(*BATCH.columns(q))
        if plant.leader is not None:                        # the leader fish of a two-fish task
            self.leader_position = plant.output(f"{plant.leader}.position")
            self.leader_yaw = self.leader_psi = plant.output(f"{plant.leader}.euler")[:, 2]
            self.leader_xyz = BATCH.columns(self.leader_position)

    @property
    def R(self) -> np.ndarray:
        """(N, 3, 3) body -> inertial."""
        return np.stack([np.stack(row, axis=1) for row in self.rot], axis=1)


class OneReadings(_Columns):
    """Member 0 as Python floats, from ``values``: the body's ports (:data:`BODY_PORTS`, 16
    values), then the leader's position and euler angles (6) if ``leader``, as
    :func:`one_member_signals` lists them."""

    m = ONE

    def __init__(self, values: list, leader: bool = False):
        self.xyz, self.rpy, self.uvw, self.pqr = values[0:3], values[7:10], values[10:13], values[13:16]
        self.rot = rotation_columns(*values[3:7])
        if leader:
            self.leader_xyz, self.leader_psi = values[16:19], values[21]

    # the array views, made on demand (the tasks read the columns)
    position = property(lambda self: np.array([self.xyz]))
    euler = property(lambda self: np.array([self.rpy]))
    V = property(lambda self: np.array([self.uvw]))
    omega = property(lambda self: np.array([self.pqr]))
    R = property(lambda self: np.array([self.rot]))
    leader_position = property(lambda self: np.array([self.leader_xyz]))
    leader_yaw = property(lambda self: np.array([self.leader_psi]))
