"""Forces on the body: drag, rotational damping and waterjet strike (eqs. 14-16), gravity and
buoyancy (eqs. 12-13)."""
import numpy as np

from .quaternion import gravity_in_body
from ..framework import Block, Param, Port, kernel_helper, register, where

STRIKE_OFF, STRIKE_REGULARISED, STRIKE_LITERAL = 0.0, 1.0, 2.0


@kernel_helper
def _over_abs(a, b, mode, eps):
    """Eq. 16's a/|b|: 0 (off), a|b|/(b² + ε²) (regularised, canonical) or a/sqrt(b² + ε²) (literal)."""
    regularised = a * np.abs(b) / (b * b + eps * eps)
    literal = a / np.sqrt(b * b + eps * eps)
    return where(mode == STRIKE_OFF, 0.0 * a, where(mode == STRIKE_REGULARISED, regularised, literal))


@register
class BodyHydrodynamics(Block):
    summary = "Body drag (eq. 14), rotational damping (eq. 15) and waterjet strike moment (eq. 16)"
    inputs = (
        Port("V", 3, "m/s", "body linear velocity (body frame)"),
        Port("omega", 3, "rad/s", "body angular velocity (body frame)"),
    )
    outputs = (
        Port("F", 3, "N", "body drag F_D"),
        Port("M", 3, "N*m", "body moment M_b = M_w + M_v"),
    )
    connectors = {"motion": ("V", "omega"), "wrench": ("F", "M")}
    params = (
        Param("rho", 1000.0, "kg/m^3", "water density ρ", (0.0, None)),
        Param("C_D", 0.672, "1", "body drag coefficient", (0.0, None)),
        Param("A", [0.030, 0.050, 0.050], "m^2", "max cross-sections S_xx, S_yy, S_zz", (0.0, None)),
        Param("C_w", [0.015, 0.010, 0.020], "N*m*s", "rotational damping C_wx, C_wy, C_wz", (0.0, None)),
        Param("C_v", [0.025, 0.050, 0.050], "m", "strike moment coefficients C_vx, C_vy, C_vz", (0.0, None)),
        Param("strike_model", STRIKE_REGULARISED, "1",
              "eq. 16: 0 off, 1 a|b|/(b²+ε²) (canonical), 2 a/sqrt(b²+ε²)", (0.0, 2.0),
              choices=(STRIKE_OFF, STRIKE_REGULARISED, STRIKE_LITERAL)),
        Param("eps", 0.01, "m/s", "eq. 16 regularisation speed ε", (0.0, None)),
        Param("v_min", 1e-12, "m/s", "below this speed the body has no drag", (0.0, None)),
    )

    @staticmethod
    def output(t, x, u, p, y):
        Vx, Vy, Vz = u.V[0], u.V[1], u.V[2]
        Sxx, Syy, Szz = p.A[0], p.A[1], p.A[2]
        V2 = Vx * Vx + Vy * Vy + Vz * Vz
        speed = np.sqrt(V2)
        moving = speed > p.v_min
        # (14) with S = V̂ᵀAV̂:  F_D = -½ρ C_D (VᵀAV) V/|V|
        k = where(moving, -0.5 * p.rho * p.C_D * (Sxx * Vx * Vx + Syy * Vy * Vy + Szz * Vz * Vz), 0.0)
        k = k / where(moving, speed, 1.0)
        y.F[0], y.F[1], y.F[2] = k * Vx, k * Vy, k * Vz
        m, e = p.strike_model, p.eps
        q = 0.5 * p.rho * V2
        w = u.omega
        # (15) M_w = -C_w ω   plus   (16) M_v
        y.M[0] = -p.C_w[0] * w[0] + q * p.C_v[0] * (_over_abs(Vy, Vz, m, e) * Syy - _over_abs(Vz, Vy, m, e) * Szz)
        y.M[1] = -p.C_w[1] * w[1] + q * p.C_v[1] * (_over_abs(Vz, Vx, m, e) * Szz - _over_abs(Vx, Vz, m, e) * Sxx)
        y.M[2] = -p.C_w[2] * w[2] + q * p.C_v[2] * (_over_abs(Vx, Vy, m, e) * Sxx - _over_abs(Vy, Vx, m, e) * Syy)


@register
class GravityBuoyancy(Block):
    summary = "Gravity and buoyancy, eqs. 12-13 (C.B. offset r_b from the C.M.)"
    inputs = (Port("q", 4, "1", "attitude quaternion (scalar first), body to inertial"),)
    outputs = (
        Port("F", 3, "N", "F_g + F_b (body frame)"),
        Port("M", 3, "N*m", "restoring moment M_g (eq. 13)"),
    )
    connectors = {"wrench": ("F", "M")}
    params = (
        Param("m", 3.093, "kg", "dry mass m", (0.0, None)),
        Param("g", 9.8, "m/s^2", "gravitational acceleration", (0.0, None)),
        Param("r_b", [0.0, 0.0, -0.005], "m", "C.M. to C.B. vector r_b (h_b in z; negative: C.B. above)"),
        Param("buoyancy", 1.0, "1", "buoyancy / weight (1: neutrally buoyant, as the paper)", (0.0, None)),
    )

    @staticmethod
    def output(t, x, u, p, y):
        gx, gy, gz = gravity_in_body(u.q, p.g)  # Rᵀg (eq. 23; equal to eq. 12)
        net = p.m * (1.0 - p.buoyancy)  # F_g + F_b = m Rᵀg - B m Rᵀg
        y.F[0], y.F[1], y.F[2] = net * gx, net * gy, net * gz
        Fb = p.buoyancy * p.m  # (13): M_g = r_b × F_b = B m Rᵀg × r_b
        rx, ry, rz = p.r_b[0], p.r_b[1], p.r_b[2]
        y.M[0] = Fb * (gy * rz - gz * ry)
        y.M[1] = Fb * (gz * rx - gx * rz)
        y.M[2] = Fb * (gx * ry - gy * rx)
