"""Fin kinematics (eqs. 2-4, 8) and quasi-steady fin hydrodynamics (eqs. 5-7, 9-11).

One kinematics block and one hydrodynamics block per fin; the placement is in the parameters, so a
variant can move, remove or add a fin.  Body frame: x forward, y starboard, z down.
"""
import numpy as np

from ..framework import Block, Param, Port, clip, kernel_helper, register, where

_BODY_MOTION = (
    Port("zeta", 1, "rad", "fin angle ζ_i"),
    Port("zeta_dot", 1, "rad/s", "fin angular rate ζ̇_i"),
    Port("V", 3, "m/s", "body linear velocity (body frame)"),
    Port("omega", 3, "rad/s", "body angular velocity (body frame)"),
)
_FIN_GEOMETRY = (
    Port("r", 3, "m", "fin C.P. position l_i relative to the body C.M. (body frame)"),
    Port("v", 3, "m/s", "fin C.P. velocity v_i through the water (body frame)"),
    Port("n", 3, "1", "fin surface normal n_i (body frame)"),
)
_KINEMATICS_FEEDTHROUGH = {"r": ("zeta",), "v": ("zeta", "zeta_dot", "V", "omega"), "n": ("zeta",)}


@kernel_helper
def _fin_velocity(u, lx, ly, lz, vrx, vry, vrz, y):
    """Eq. 2: v_i = V + ω × l_i + v_r^i."""
    V, w = u.V, u.omega
    y.v[0] = V[0] + w[1] * lz - w[2] * ly + vrx
    y.v[1] = V[1] + w[2] * lx - w[0] * lz + vry
    y.v[2] = V[2] + w[0] * ly - w[1] * lx + vrz
    y.r[0] = lx
    y.r[1] = ly
    y.r[2] = lz


@register
class PectoralFin(Block):
    summary = "Pectoral fin kinematics, eqs. 2-4 and 8 (flaps about the body's lateral axis)"
    inputs = _BODY_MOTION
    outputs = _FIN_GEOMETRY
    feedthrough = _KINEMATICS_FEEDTHROUGH
    connectors = {"drive": ("zeta", "zeta_dot"), "motion": ("V", "omega"), "fin": ("r", "v", "n")}
    params = (
        Param("a", 0.06, "m", "fin-frame origin, x (a_l / a_r)"),
        Param("b", 0.05, "m", "fin-frame origin, |y| (b_l / b_r)", (0.0, None)),
        Param("c", 0.0, "m", "fin-frame origin, z (c_l / c_r)"),
        Param("side", 1.0, "1", "+1 right (starboard) fin, -1 left fin", (-1.0, 1.0), choices=(-1.0, 1.0)),
        Param("r_x", 0.03, "m", "C.P. offset along the fin chord", (0.0, None)),
        Param("r_y", 0.05, "m", "C.P. offset along the fin span", (0.0, None)),
        Param("z_sign", -1.0, "1", "sign of r_x sin ζ in eq. 3's z: -1 canonical (matches eqs. 4, 8), +1 as printed", (-1.0, 1.0),
              choices=(-1.0, 1.0)),
    )

    @staticmethod
    def output(t, x, u, p, y):
        s, c = np.sin(u.zeta), np.cos(u.zeta)
        lx = p.a - p.r_x * c  # (3)
        ly = p.side * (p.b + p.r_y)
        lz = p.c + p.z_sign * p.r_x * s
        zd = u.zeta_dot  # (4)
        _fin_velocity(u, lx, ly, lz, p.r_x * zd * s, 0.0 * zd, -p.r_x * zd * c, y)
        y.n[0] = s  # (8)
        y.n[1] = 0.0 * s
        y.n[2] = -c


@register
class CaudalFin(Block):
    summary = "Caudal fin kinematics, eqs. 2-4 and 8 (flaps about the body's vertical axis)"
    inputs = _BODY_MOTION
    outputs = _FIN_GEOMETRY
    feedthrough = _KINEMATICS_FEEDTHROUGH
    connectors = {"drive": ("zeta", "zeta_dot"), "motion": ("V", "omega"), "fin": ("r", "v", "n")}
    params = (
        Param("a", 0.10, "m", "fin-frame origin is at x = -a (a_c, the table's a_t)"),
        Param("b", 0.0, "m", "fin-frame origin, y (b_c)"),
        Param("c", 0.0, "m", "fin-frame origin, z (c_c)"),
        Param("r_c", 0.14, "m", "C.P. distance from the fin-frame origin (the table's r_z)", (0.0, None)),
    )

    @staticmethod
    def output(t, x, u, p, y):
        s, c = np.sin(u.zeta), np.cos(u.zeta)
        lx = -(p.a + p.r_c * c)  # (3)
        ly = p.b + p.r_c * s
        lz = p.c + 0.0 * s
        zd = u.zeta_dot  # (4)
        _fin_velocity(u, lx, ly, lz, p.r_c * zd * s, p.r_c * zd * c, 0.0 * zd, y)
        y.n[0] = s  # (8)
        y.n[1] = c
        y.n[2] = 0.0 * s


@register
class FinHydrodynamics(Block):
    summary = "Quasi-steady fin lift and drag with the 3D angle of attack, eqs. 5-7 and 9-11"
    inputs = _FIN_GEOMETRY
    connectors = {"fin": ("r", "v", "n"), "wrench": ("F", "M")}
    outputs = (
        Port("F", 3, "N", "fin lift + drag (body frame)"),
        Port("M", 3, "N*m", "moment of the fin force about the body C.M. (eq. 11)"),
        Port("alpha", 1, "rad", "angle of attack α_i (eq. 10)"),
    )
    params = (
        Param("rho", 1000.0, "kg/m^3", "water density ρ", (0.0, None)),
        Param("S", 0.0056, "m^2", "fin area S_i", (0.0, None)),
        Param("c_L1", 0.5, "1", "lift coefficient of α"),
        Param("c_L2", -0.2, "1", "lift coefficient of α²"),
        Param("c_D0", 0.1, "1", "drag coefficient, constant"),
        Param("c_D1", 0.0, "1", "drag coefficient of α"),
        Param("c_D2", 2.5, "1", "drag coefficient of α²"),
        Param("delta", 1e-3, "1", "regularisation of the lift direction's norm (eq. 9 at 0/0)", (0.0, None)),
        Param("v_min", 1e-12, "m/s", "below this fin speed the fin makes no force", (0.0, None)),
    )

    @staticmethod
    def output(t, x, u, p, y):
        vx, vy, vz = u.v[0], u.v[1], u.v[2]
        nx, ny, nz = u.n[0], u.n[1], u.n[2]
        speed = np.sqrt(vx * vx + vy * vy + vz * vz)
        moving = speed > p.v_min
        inv = where(moving, 1.0, 0.0) / where(moving, speed, 1.0)
        ex, ey, ez = vx * inv, vy * inv, vz * inv  # v̂_i
        n_dot_v = nx * ex + ny * ey + nz * ez
        cos_nv = clip(n_dot_v, -1.0, 1.0)  # n·v̂ as the cosine of the angle between n and the flow
        alpha = np.abs(np.arcsin(cos_nv))  # (10)
        sin_alpha = np.abs(cos_nv)  # sin α of (9): sin |asin c| = |c| exactly, without two roundings
        q = 0.5 * p.rho * speed * speed * p.S
        lift = q * (p.c_L1 * alpha + p.c_L2 * alpha * alpha)  # (5)
        drag = q * (p.c_D0 + p.c_D1 * alpha + p.c_D2 * alpha * alpha)  # (6)
        sign = where(n_dot_v > 0.0, -1.0, 1.0)  # (9): v̂ sin α - n if n·v̂ > 0, else + n
        wx, wy, wz = ex * sin_alpha + sign * nx, ey * sin_alpha + sign * ny, ez * sin_alpha + sign * nz
        lift_per_w = where(moving, lift, 0.0) / np.sqrt(wx * wx + wy * wy + wz * wz + p.delta * p.delta)
        drag = where(moving, drag, 0.0)
        Fx = lift_per_w * wx - drag * ex  # (7) + (9)
        Fy = lift_per_w * wy - drag * ey
        Fz = lift_per_w * wz - drag * ez
        rx, ry, rz = u.r[0], u.r[1], u.r[2]
        y.F[0], y.F[1], y.F[2] = Fx, Fy, Fz
        y.M[0] = ry * Fz - rz * Fy  # (11)
        y.M[1] = rz * Fx - rx * Fz
        y.M[2] = rx * Fy - ry * Fx
        y.alpha[0] = alpha
