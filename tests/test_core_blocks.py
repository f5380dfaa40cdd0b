"""Each block against hand-computed values (batched numpy path, one and several members)."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robofish.blocks.body import BodyHydrodynamics, GravityBuoyancy
from robofish.blocks.cpg import CPG
from robofish.blocks.fins import CaudalFin, FinHydrodynamics, PectoralFin
from robofish.blocks.math import WrenchSum
from robofish.blocks.rigid_body import RigidBody


def call(block, kind="output", x=None, u=None, p=None, N=1, t=0.0):
    """Run one kernel on a batch of N identical members; return the outputs as {name: (size, N)}."""
    X, U, P, Y, DX = block.tuple_types()
    def col(v, scalar=False):
        a = np.asarray(v, dtype=float)
        return np.full(N, float(a)) if scalar else np.repeat(a.reshape(-1, 1), N, axis=1)
    states = tuple(block.states) + tuple(block.discrete_states)
    xs = X(*[col((x or {}).get(s.name, s.start_vector())) for s in states]) if states else X(0.0)
    us = U(*[col(u[q.name], q.scalar) for q in block.inputs]) if block.inputs else U(0.0)
    pv = {q.name: (p or {}).get(q.name, q.default) for q in block.params}
    ps = P(*[col(pv[q.name], q.scalar) for q in block.params]) if block.params else P(0.0)
    if kind == "output":
        out = {q.name: np.zeros((q.size, N)) for q in block.outputs}
        type(block).output(t, xs, us, ps, Y(*out.values()))
    else:
        out = {s.name: np.zeros((s.size, N)) for s in block.states}
        type(block).derivative(t, xs, us, ps, DX(*out.values()))
    return {k: v[:, 0] if N == 1 else v for k, v in out.items()}


def test_spec_notes_hand_check_caudal_fin():
    """docs/model.md: V = (0.1,0,0), ω = 0, ζ3 = 0, v_r = (0,0.2,0) -> F = (-0.1842,-0.6818,0), M_z = 0.1636."""
    kin = call(CaudalFin(), u=dict(zeta=0.0, zeta_dot=0.2 / 0.14, V=[0.1, 0, 0], omega=[0, 0, 0]))
    np.testing.assert_allclose(kin["v"], [0.1, 0.2, 0.0], atol=1e-15)
    np.testing.assert_allclose(kin["r"], [-0.24, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(kin["n"], [0.0, 1.0, 0.0], atol=1e-15)
    hyd = call(FinHydrodynamics(), u=kin, p=dict(S=0.00875, c_L1=0.8))
    np.testing.assert_allclose(hyd["F"], [-0.1842, -0.6818, 0.0], atol=5e-5)
    assert hyd["M"][2] == pytest.approx(0.1636, abs=5e-5)
    assert hyd["alpha"][0] == pytest.approx(np.arcsin(2 / np.sqrt(5)))


def test_fin_hydrodynamics_by_hand_pectoral_branch():
    """Eqs. 5-10 by hand for a flow with n·v̂ < 0 (the '+n' branch of eq. 9)."""
    v = np.array([-0.05, 0.0, 0.12])
    n = np.array([np.sin(0.3), 0.0, -np.cos(0.3)])
    e = v / np.linalg.norm(v)
    a = abs(np.arcsin(n @ e))
    assert n @ e < 0
    q = 0.5 * 1000 * (v @ v) * 0.0056
    w = e * np.sin(a) + n
    F = q * (0.5 * a - 0.2 * a * a) * w / np.sqrt(w @ w + 1e-6) - q * (0.1 + 2.5 * a * a) * e
    r = np.array([0.03, -0.1, -0.0089])
    out = call(FinHydrodynamics(), u=dict(v=v, n=n, r=r))
    np.testing.assert_allclose(out["F"], F, rtol=1e-12)
    np.testing.assert_allclose(out["M"], np.cross(r, F), rtol=1e-12)


def test_fin_at_rest_makes_no_force():
    out = call(FinHydrodynamics(), u=dict(v=[0, 0, 0], n=[0, 0, -1], r=[0.03, 0.1, 0]))
    assert np.all(out["F"] == 0) and np.all(out["M"] == 0)


def test_pectoral_kinematics_eqs_3_4_8():
    z, zd = 0.4, 1.3
    V, w = np.array([0.1, -0.02, 0.03]), np.array([0.2, -0.1, 0.3])
    out = call(PectoralFin(), u=dict(zeta=z, zeta_dot=zd, V=V, omega=w), p=dict(side=-1.0))
    l = np.array([0.06 - 0.03 * np.cos(z), -(0.05 + 0.05), 0.0 - 0.03 * np.sin(z)])  # eq. 3, canonical sign
    vr = np.array([0.03 * zd * np.sin(z), 0.0, -0.03 * zd * np.cos(z)])  # eq. 4
    np.testing.assert_allclose(out["r"], l, rtol=1e-14)
    np.testing.assert_allclose(out["v"], V + np.cross(w, l) + vr, rtol=1e-14)  # eq. 2
    np.testing.assert_allclose(out["n"], [np.sin(z), 0, -np.cos(z)], rtol=1e-14)  # eq. 8
    # eq. 4 is the time derivative of eq. 3 (canonical sign): finite difference check
    h = 1e-6
    lp = call(PectoralFin(), u=dict(zeta=z + h * zd, zeta_dot=zd, V=V, omega=w), p=dict(side=-1.0))["r"]
    np.testing.assert_allclose((lp - out["r"]) / h, vr, atol=1e-7)
    literal = call(PectoralFin(), u=dict(zeta=z, zeta_dot=zd, V=V, omega=w), p=dict(side=-1.0, z_sign=1.0))
    assert literal["r"][2] == pytest.approx(+0.03 * np.sin(z))


def test_cpg_eq1_and_exact_zeta_dot():
    cpg = CPG(n=3)
    x = dict(p=[0.1, 0.2, 0.3], o=[0.0, -0.1, 0.05], tau=[0.3, 1.0, 2.0])
    u = dict(f=1.5, P=[0.2, 0.2, 0.25], O=[0.1, 0.0, -0.1])
    d = call(cpg, "derivative", x=x, u=u)
    np.testing.assert_allclose(d["p"], 3.0 * (np.array(u["P"]) - x["p"]))
    np.testing.assert_allclose(d["o"], 3.0 * (np.array(u["O"]) - x["o"]))
    np.testing.assert_allclose(d["tau"], [2 * np.pi * 1.5] * 3)
    y = call(cpg, x=x, u=u)
    p, o, tau = (np.array(x[k]) for k in ("p", "o", "tau"))
    np.testing.assert_allclose(y["zeta"], o + p * np.sin(tau))
    zd = d["o"] + d["p"] * np.sin(tau) + p * d["tau"] * np.cos(tau)
    np.testing.assert_allclose(y["zeta_dot"], zd)
    # coupling term of eq. 1c
    mu = np.zeros(9); mu[1] = 0.5
    phi = np.zeros(9); phi[1] = 0.2
    dc = call(cpg, "derivative", x=x, u=u, p=dict(mu=mu, phi=phi))
    assert dc["tau"][0] == pytest.approx(2 * np.pi * 1.5 + 0.5 * (1.0 - 0.3 - 0.2))


def test_body_hydrodynamics_eqs_14_15_16():
    V, w = np.array([0.1, 0.0, 0.0]), np.array([0.1, -0.2, 0.3])
    out = call(BodyHydrodynamics(), u=dict(V=V, omega=w))
    assert out["F"][0] == pytest.approx(-0.5 * 1000 * 0.672 * 0.030 * 0.01)  # eq. 14
    np.testing.assert_allclose(out["M"], -np.array([0.015, 0.010, 0.020]) * w, atol=1e-15)  # planar V: no M_v
    V = np.array([0.1, 0.05, -0.02])
    out = call(BodyHydrodynamics(), u=dict(V=V, omega=[0, 0, 0]))
    sp = np.linalg.norm(V)
    A = np.array([0.03, 0.05, 0.05])
    np.testing.assert_allclose(out["F"], -0.5 * 1000 * 0.672 * (A @ V**2) * V / sp)
    eps = 0.01
    r = lambda a, b: a * abs(b) / (b * b + eps * eps)  # regularised a/|b|
    q = 0.5 * 1000 * sp**2
    Mv = q * np.array([0.025 * (r(V[1], V[2]) * A[1] - r(V[2], V[1]) * A[2]),
                       0.050 * (r(V[2], V[0]) * A[2] - r(V[0], V[2]) * A[0]),
                       0.050 * (r(V[0], V[1]) * A[0] - r(V[1], V[0]) * A[1])])
    np.testing.assert_allclose(out["M"], Mv, rtol=1e-12)
    off = call(BodyHydrodynamics(), u=dict(V=V, omega=[0, 0, 0]), p=dict(strike_model=0.0))
    assert np.all(off["M"] == 0)
    lit = call(BodyHydrodynamics(), u=dict(V=V, omega=[0, 0, 0]), p=dict(strike_model=2.0))
    assert lit["M"][2] == pytest.approx(q * 0.05 * (V[0] / np.hypot(V[1], eps) * A[0] - V[1] / np.hypot(V[0], eps) * A[1]))


def test_gravity_buoyancy_restoring_moment_eq13():
    roll = 0.3
    q = Rotation.from_euler("x", roll).as_quat()  # x, y, z, w
    out = call(GravityBuoyancy(), u=dict(q=[q[3], q[0], q[1], q[2]]))
    np.testing.assert_allclose(out["F"], 0.0, atol=1e-15)  # neutrally buoyant
    assert out["M"][0] == pytest.approx(-3.093 * 9.8 * 0.005 * np.sin(roll))  # restoring
    assert abs(out["M"][1]) < 1e-15 and abs(out["M"][2]) < 1e-15


def test_rigid_body_eqs_17_to_24():
    rb = RigidBody()
    rot = Rotation.from_euler("ZYX", [30, 10, -20], degrees=True)  # yaw, pitch, roll
    x, y_, z, w_ = rot.as_quat()
    state = dict(position=[1, 2, 3], q=[w_, x, y_, z], V=[0.2, 0.1, -0.05], omega=[0.1, 0.2, -0.3])
    out = call(rb, x=state, u=dict(F=[0, 0, 0], M=[0, 0, 0]))
    np.testing.assert_allclose(np.degrees(out["euler"]), [-20, 10, 30], atol=1e-12)  # pitch nose-up +
    F, M = np.array([0.5, -0.2, 0.1]), np.array([0.01, 0.02, -0.03])
    d = call(rb, "derivative", x=state, u=dict(F=F, M=M))
    m, J = np.array([2.517, 6.257, 6.257]), np.array([0.021, 0.102, 0.102])
    V, w = np.array(state["V"]), np.array(state["omega"])
    np.testing.assert_allclose(d["V"], (F - np.cross(w, m * V)) / m, rtol=1e-13)
    np.testing.assert_allclose(d["omega"], (M - np.cross(w, J * w)) / J, rtol=1e-13)
    np.testing.assert_allclose(d["position"], rot.as_matrix() @ V, rtol=1e-13)  # eq. 19, C(q) = R
    q0, q1, q2, q3 = state["q"]
    Om = 0.5 * np.array([[0, -w[0], -w[1], -w[2]], [w[0], 0, w[2], -w[1]],
                         [w[1], -w[2], 0, w[0]], [w[2], w[1], -w[0], 0]])
    np.testing.assert_allclose(d["q"], Om @ np.array(state["q"]), rtol=1e-13)  # eq. 24


def test_wrench_sum_and_batch_axis():
    ws = WrenchSum(terms=["a", "b", "c"])
    rng = np.random.default_rng(1)
    vals = {p.name: rng.normal(size=3) for p in ws.inputs}
    out = call(ws, u=vals, N=4)
    np.testing.assert_allclose(out["F"][:, 0], vals["F_a"] + vals["F_b"] + vals["F_c"])
    np.testing.assert_allclose(out["M"][:, 3], vals["M_a"] + vals["M_b"] + vals["M_c"])
    with pytest.raises(ValueError):
        WrenchSum(terms=["a", "a"])


def test_fmu_pose_starts_are_the_models_own_euler_angles():
    """The FMUs' pose start values (fmu_export.interface.pose_of_state) are eqs. (20)-(22) of the
    rigid body's own output, and agree with scipy's Z-Y-X angles away from gimbal lock."""
    from robofish.assembly import load_layout
    from robofish.fmu_export.interface import pose_of_state
    layout = load_layout("robofish")
    rot = Rotation.from_euler("ZYX", [-35, 12, 25], degrees=True)  # yaw, pitch, roll
    x_, y_, z_, w_ = rot.as_quat()
    x = layout.initial_state().copy()
    q_at = layout.state_offset[("body", "q")]
    x[q_at:q_at + 4] = [w_, x_, y_, z_]
    pose = pose_of_state(layout, x)
    assert (pose["roll"], pose["pitch"], pose["yaw"]) == pytest.approx((25, 12, -35), abs=1e-12)
    out = call(RigidBody(), x=dict(q=[w_, x_, y_, z_]), u=dict(F=[0, 0, 0], M=[0, 0, 0]))
    np.testing.assert_allclose([pose["roll"], pose["pitch"], pose["yaw"]], np.degrees(out["euler"]), rtol=0, atol=1e-13)
