"""6-DOF rigid body with added mass (eqs. 17-18) and quaternion kinematics (eqs. 19-24)."""
from .quaternion import euler_from_q
from ..framework import Block, Param, Port, State, register


@register
class RigidBody(Block):
    summary = "Newton-Euler rigid body with added mass, eqs. 17-24 (quaternion attitude, z down)"
    roles = ("body",)
    inputs = (
        Port("F", 3, "N", "total external force at the C.M. (body frame)"),
        Port("M", 3, "N*m", "total external moment about the C.M. (body frame)"),
    )
    outputs = (
        Port("position", 3, "m", "inertial position X, Y, Z (Z down)"),
        Port("q", 4, "1", "attitude quaternion q0..q3, body to inertial"),
        Port("euler", 3, "rad", "roll φ, pitch θ (nose up +), yaw ψ; Z-Y-X"),
        Port("V", 3, "m/s", "body linear velocity Vx, Vy, Vz"),
        Port("omega", 3, "rad/s", "body angular velocity ωx, ωy, ωz"),
    )
    connectors = {"wrench": ("F", "M"), "motion": ("V", "omega")}
    feedthrough = {}  # every output is a function of the state
    states = (
        State("position", 3, "m", "inertial position"),
        State("q", 4, "1", "attitude quaternion (scalar first)", start=[1.0, 0.0, 0.0, 0.0], unit_norm=True),
        State("V", 3, "m/s", "body linear velocity"),
        State("omega", 3, "rad/s", "body angular velocity"),
    )
    params = (
        Param("mass", [2.517, 6.257, 6.257], "kg", "m_xx, m_yy, m_zz incl. added mass", (1e-9, None)),
        Param("inertia", [0.021, 0.102, 0.102], "kg*m^2", "J_xx, J_yy, J_zz incl. added inertia", (1e-12, None)),
    )

    @staticmethod
    def output(t, x, u, p, y):
        for i in range(3):
            y.position[i] = x.position[i]
            y.V[i] = x.V[i]
            y.omega[i] = x.omega[i]
        for i in range(4):
            y.q[i] = x.q[i]
        y.euler[0], y.euler[1], y.euler[2] = euler_from_q(x.q)  # (20)-(22)

    @staticmethod
    def derivative(t, x, u, p, dx):
        Vx, Vy, Vz = x.V[0], x.V[1], x.V[2]
        wx, wy, wz = x.omega[0], x.omega[1], x.omega[2]
        mx, my, mz = p.mass[0], p.mass[1], p.mass[2]
        Jx, Jy, Jz = p.inertia[0], p.inertia[1], p.inertia[2]
        # (18): V̇ = (F - ω × m̃V)/m̃,  ω̇ = (M - ω × Jω)/J
        dx.V[0] = (u.F[0] - (wy * mz * Vz - wz * my * Vy)) / mx
        dx.V[1] = (u.F[1] - (wz * mx * Vx - wx * mz * Vz)) / my
        dx.V[2] = (u.F[2] - (wx * my * Vy - wy * mx * Vx)) / mz
        dx.omega[0] = (u.M[0] - (wy * Jz * wz - wz * Jy * wy)) / Jx
        dx.omega[1] = (u.M[1] - (wz * Jx * wx - wx * Jz * wz)) / Jy
        dx.omega[2] = (u.M[2] - (wx * Jy * wy - wy * Jx * wx)) / Jz
        q0, q1, q2, q3 = x.q[0], x.q[1], x.q[2], x.q[3]
        # (19) with C(q) of (23)
        dx.position[0] = (q0*q0 + q1*q1 - q2*q2 - q3*q3) * Vx + 2*(q1*q2 - q0*q3) * Vy + 2*(q1*q3 + q0*q2) * Vz
        dx.position[1] = 2*(q1*q2 + q0*q3) * Vx + (q0*q0 - q1*q1 + q2*q2 - q3*q3) * Vy + 2*(q2*q3 - q0*q1) * Vz
        dx.position[2] = 2*(q1*q3 - q0*q2) * Vx + 2*(q0*q1 + q2*q3) * Vy + (q0*q0 - q1*q1 - q2*q2 + q3*q3) * Vz
        # (24)
        dx.q[0] = 0.5 * (-wx * q1 - wy * q2 - wz * q3)
        dx.q[1] = 0.5 * (wx * q0 + wz * q2 - wy * q3)
        dx.q[2] = 0.5 * (wy * q0 - wz * q1 + wx * q3)
        dx.q[3] = 0.5 * (wz * q0 + wy * q1 - wx * q2)
