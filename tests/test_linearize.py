"""Linearisation (robofish.linearize, Model.linearize, ``robofish linearize``): A, B, C, D against
central finite differences of the simulator's own right-hand side and outputs (the numpy glue, not
the traced graph), the names and units, the held sampled states, the files and the errors."""
from __future__ import annotations

import json

import numpy as np
import pytest

import robofish
from robofish.assembly import load_layout
from robofish.cli import main
from robofish.linearize import linearize

SWIM = {"f": 1.0, "P3": 15.0}


def glue_f(layout, t, x, u):
    """[ẋ of the continuous states; the output channels] from the numpy glue the simulator runs,
    for a batch of points (columns of x and u; u in the declared units, diagram order)."""
    outputs, rhs = layout.glue()
    n = x.shape[1]
    y = np.zeros((layout.y_size, n))
    for k, name in enumerate(layout.diagram.inputs):
        y[layout.input_index[name]] = u[k] * layout.input_scale[name]
    par = np.tile(layout.default_params()[:, None], (1, n))
    dx = np.zeros_like(x)
    rhs(t, x, y, par, dx)
    outputs(t, x, y, par)
    cont = [off + i for off, size in layout.continuous for i in range(size)]
    chans = np.array([y[col] * sc for col, sc in layout.channels.values()])
    return np.vstack([dx[cont], chans]), cont


def fd_matrices(layout, lin, h=1e-6):
    """(A, B, C, D) by central differences of :func:`glue_f`, each column stepped by h · max(|v|, 1)."""
    _, cont = glue_f(layout, lin.t, lin_x_full(layout, lin)[:, None], lin.u[:, None])
    x0, u0 = lin_x_full(layout, lin), lin.u
    ns, ni = len(cont), len(u0)
    steps = np.r_[h * np.maximum(np.abs(x0[cont]), 1.0), h * np.maximum(np.abs(u0), 1.0)]
    X = np.tile(x0[:, None], (1, 2 * (ns + ni)))
    U = np.tile(u0[:, None], (1, 2 * (ns + ni)))
    for j in range(ns + ni):
        for side, c in ((1, 2 * j), (-1, 2 * j + 1)):
            if j < ns:
                X[cont[j], c] += side * steps[j]
            else:
                U[j - ns, c] += side * steps[j]
    F, _ = glue_f(layout, lin.t, X, U)
    J = (F[:, 0::2] - F[:, 1::2]) / (2 * steps)
    return J[:ns, :ns], J[:ns, ns:], J[ns:, :ns], J[ns:, ns:], steps


def lin_x_full(layout, lin):
    """The whole state vector of the operating point (continuous values and the held ones)."""
    x = np.zeros(layout.x_size)
    names = {}
    for (b, s), off in layout.state_offset.items():
        decl = layout.state_decl(f"{b}.{s}")[1]
        for i in range(decl.size):
            names[f"{b}.{s}" + ("" if decl.size == 1 else f"[{i}]")] = off + i
    for n, v in list(zip(lin.states, lin.x)) + list(lin.held.items()):
        x[names[n]] = v
    return x


#: a 3D manoeuvre: no velocity component stays exactly 0 (at a planar swim V_z = 0 sits on the kink
#: of the strike moment's |V_z|, where A holds the derivative of the branch taken, not the average)
MANOEUVRE = {"f": 1.2, "P1": 20.0, "P2": 10.0, "P3": 25.0, "O1": -30.0, "O2": 20.0, "O3": 10.0}


@pytest.mark.parametrize("assembly, cmd, t", [("robofish", MANOEUVRE, 1.5),
                                              ("robofish-depth-hold", {"f": 1.2, "P1": 30, "P2": 20, "P3": 20,
                                                                       "O3": 10}, 1.2)])
def test_matrices_match_finite_differences_of_the_simulator(assembly, cmd, t):
    L = load_layout(assembly)
    lin = linearize(L, t, u=cmd)
    fd = fd_matrices(L, lin)
    steps = fd[-1]
    ns = len(lin.states)
    for name, M, F in zip("ABCD", (lin.A, lin.B, lin.C, lin.D), fd[:4]):
        cols = steps[:ns] if name in "AC" else steps[ns:]
        # the change each column makes over its step, relative to the row's largest
        change, fd_change = M * cols, F * cols
        row = np.maximum(np.abs(np.hstack([lin.A * steps[:ns], lin.B * steps[ns:]]) if name in "AB"
                                else np.hstack([lin.C * steps[:ns], lin.D * steps[ns:]])).max(axis=1, keepdims=True),
                         1e-300)
        err = np.abs(change - fd_change) / row
        i, j = np.unravel_index(np.argmax(err), err.shape)
        assert err.max() <= 1e-6, f"{name}[{i}, {j}]: {M[i, j]!r} vs central difference {F[i, j]!r}"
    # the operating point is the run's: ẋ and y at it are the glue's
    F0, _ = glue_f(L, lin.t, lin_x_full(L, lin)[:, None], lin.u[:, None])
    np.testing.assert_allclose(np.r_[lin.xdot, lin.y], F0[:, 0], rtol=1e-12, atol=1e-12)


def test_names_units_and_held_sampled_states():
    lin = robofish.load("robofish-depth-hold").linearize(0.5, u={"f": 1.0})
    assert lin.states[:3] == ["cpg.p[0]", "cpg.p[1]", "cpg.p[2]"] and "body.V[0]" in lin.states
    assert lin.units["body.V[0]"] == "m/s" and lin.units["der(body.V[0])"] == "m/s/s"
    assert lin.inputs == list(robofish.load("robofish-depth-hold").inputs)
    assert lin.units["f"] == "Hz" and lin.units["depth_ref"] == "m" and lin.units["Z"] == "m"
    assert lin.A.shape == (len(lin.states),) * 2 and lin.D.shape == (len(lin.outputs), len(lin.inputs))
    # the autopilot is sampled: its command is held, so the set-point does not act between hits
    assert "depth.out" in lin.held and not lin.B[:, lin.inputs.index("depth_ref")].any()
    # the beat frequency drives the oscillator phase directly (dτ/dt = 2π f)
    tau0 = lin.states.index("cpg.tau[0]")
    assert lin.B[tau0, lin.inputs.index("f")] == pytest.approx(2 * np.pi)


def test_jacobian_sparsity_covers_the_matrices():
    model = robofish.load("robofish")
    S = model.jacobian_sparsity()
    lin = model.linearize(0.7, u=SWIM)
    assert S["states"] == lin.states and S["inputs"] == lin.inputs and S["outputs"] == lin.outputs
    for k, M in zip("ABCD", (lin.A, lin.B, lin.C, lin.D)):
        assert S[k].shape == M.shape and not M[~S[k]].any()
    # position does not drive the dynamics; the tail's amplitude does not drive the pectorals' oscillators
    X = lin.states.index("body.position[0]")
    assert not S["A"][:, X].any()
    P3 = lin.inputs.index("P3")
    driven = {lin.states[i] for i in np.nonzero(S["B"][:, P3])[0]}
    assert "cpg.p[2]" in driven and not driven & {f"cpg.{s}[{i}]" for s in ("p", "o", "tau") for i in (0, 1)}


def test_given_state_skips_the_run():
    from robofish.linearize import derivatives

    model = robofish.load("robofish")
    L = model.layout
    x0 = L.initial_state()
    lin = model.linearize(3.0, x=x0, u=SWIM)
    cont = [v.index for v in derivatives(L).knowns[:len(lin.states)]]
    assert lin.t == 3.0 and np.array_equal(lin.x, x0[cont])
    # at rest (V = 0, ω = 0) every entry is finite, and the drag is quadratic: no linear damping
    assert np.all(np.isfinite(lin.A))
    V = [lin.states.index(f"body.V[{i}]") for i in range(3)]
    assert not lin.A[np.ix_(V, V)].any()


def test_cli_writes_json_and_npz(tmp_path, capsys):
    out = tmp_path / "lin.json"
    assert main(["linearize", "robofish", "--cmd", "f=1", "P3=15", "--at", "0.4", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "eigenvalues" in printed and f"wrote {out}" in printed
    d = json.loads(out.read_text(encoding="utf-8"))
    assert d["t"] == 0.4 and "held fixed" in d["note"]
    A, B = np.array(d["A"]), np.array(d["B"])
    assert A.shape == (len(d["states"]),) * 2 and B.shape == (len(d["states"]), len(d["inputs"]))
    assert d["operating_point"]["u"]["f"] == 1.0 and d["units"]["X"] == "m"
    lin = robofish.load("robofish").linearize(0.4, u=SWIM)
    np.testing.assert_allclose(A, lin.A, rtol=1e-12, atol=1e-12)
    npz = tmp_path / "lin.npz"
    assert main(["linearize", "robofish", "--cmd", "f=1", "P3=15", "--at", "0.4", "--out", str(npz), "--quiet"]) == 0
    z = np.load(npz)
    np.testing.assert_allclose(z["A"], lin.A, rtol=1e-12, atol=1e-12)
    assert list(z["states"]) == lin.states and list(z["output_units"])[0] == "m"


@pytest.mark.parametrize("argv, message", [
    (["--at", "-1"], "--at -1: the time must be >= 0 s"),
    (["--at", "1", "--cmd", "g=2"], "unknown command 'g'"),
    (["--at", "1", "--cmd", "f=9"], "f = 9 Hz at t = 0 s is outside [0, 5] Hz"),
    (["--at", "1", "--out", "lin.txt"], "--out lin.txt: the file name must end in .json or .npz"),
    (["--at", "nan"], "--at"),
])
def test_cli_errors_are_one_line(tmp_path, capsys, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    keep = tmp_path / "lin.json"
    keep.write_text("old", encoding="utf-8")
    assert main(["linearize", "robofish", "--out", str(keep), *argv] if "--out" not in argv
                else ["linearize", "robofish", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("robofish: error:") and message in err and "\n" not in err
    assert keep.read_text(encoding="utf-8") == "old"


@pytest.mark.slow
def test_sampled_loop_map_matches_finite_differences_of_the_simulator():
    """M of robofish.linearize_sampled against central differences of the simulator's own hybrid run
    over one hyperperiod (RK4 between hits, the sampled updates at them, in their order), about a
    resting fish whose loop has settled (f = 0, noise-free sensors: an equilibrium, where the
    frozen-time map is the exact derivative).  Quaternion components (renormalised after each step)
    and the camera (quantised to pixels: no derivative) are left out; the tolerance leaves room for
    the central differences' own O(h) where a reading is quadratic in the state (the IMU's force)."""
    import dataclasses

    from robofish.linearize_sampled import sampled_loop
    from robofish.simulator import Simulator

    quiet = ["imu.attitude_std=[0, 0, 0]", "imu.rate_std=[0, 0, 0]", "imu.accel_std=[0, 0, 0]", "pressure.std=0",
             "camera.std=0"]
    L = load_layout("robofish-depth-hold", quiet)
    cmd, t0 = {"f": 0.0}, 10.0
    loop = sampled_loop(L, t0, u=cmd)
    assert loop.period == pytest.approx(0.2) and {b for _, b in loop.events} == set(L.discrete_blocks)
    one = Simulator(L)
    one.set_inputs(**cmd)
    one.advance_to(t0)
    s = one.get_state()
    nx = L.x_size
    x0 = s.X[0]
    h = 1e-6 * np.where(x0 != 0, np.abs(x0), 1.0)
    X = np.tile(x0, (2 * nx, 1))
    X[2 * np.arange(nx), np.arange(nx)] += h
    X[2 * np.arange(nx) + 1, np.arange(nx)] -= h
    rows = lambda a: np.repeat(a[:1], 2 * nx, axis=0)  # noqa: E731 - every member the same (seeds too)
    batch = Simulator(L, batch=2 * nx)
    batch.set_state(dataclasses.replace(s, X=X, U=rows(s.U), PAR=rows(s.PAR), failed=rows(s.failed),
                                        fail_time=rows(s.fail_time), seeds=rows(s.seeds),
                                        external={k: v * 2 * nx for k, v in s.external.items()}))
    batch.advance_to(t0 + loop.period)
    M_fd = ((batch.X[0::2] - batch.X[1::2]) / (2 * h[:, None])).T
    skip = {L.state_offset[("body", "q")] + i for i in range(4)} | {L.state_offset[("camera", "xy")] + i for i in range(2)}
    keep = [i for i in range(nx) if i not in skip]
    M, F = loop.M[np.ix_(keep, keep)], M_fd[np.ix_(keep, keep)]
    err = np.abs(M - F) / np.maximum(np.abs(M).max(axis=1, keepdims=True), 1.0)
    i, j = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() <= 1e-4, f"M[{loop.states[keep[i]]}, {loop.states[keep[j]]}] = {M[i, j]!r}, simulated {F[i, j]!r}"
    # the autopilot acts in the map: the depth reading reaches the pectoral offset command
    assert loop.M[L.state_offset[("depth", "out")], L.state_offset[("body", "position")] + 2] != 0


@pytest.mark.slow
def test_the_depth_autopilot_closes_the_loop():
    """Held, the autopilot leaves depth neutral (Z takes part only in eigenvalue 0 of A, multiplier
    1); acting, it pulls every mode Z takes part in inside the unit circle; with its gains at 0 the
    depth multiplier is back at 1.  (docs/derivatives.md's worked example, at a shorter swim.)"""
    import importlib.util
    from pathlib import Path

    from robofish.linearize_sampled import sampled_loop

    spec = importlib.util.spec_from_file_location("example", Path(__file__).parents[1] / "docs" / "derivatives-example.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    model = robofish.load("robofish-depth-hold")
    t = 3.0
    lin = model.linearize(t, u=example.SWIM)
    lam, share = example.depth_modes(lin.A, lin.states, 1)[0]
    assert abs(lam) < 1e-9 and share > 0.99
    loop = sampled_loop(model.layout, t, u=example.SWIM)
    modes = example.depth_modes(loop.M, loop.states)
    assert sum(s for _, s in modes) > 0.9 and all(abs(lam) < 0.95 for lam, _ in modes)
    off = sampled_loop(model.with_params({"depth.kp": 0, "depth.ki": 0, "depth.kd": 0}).layout, t, u=example.SWIM)
    lam, share = example.depth_modes(off.M, off.states, 1)[0]
    assert abs(lam - 1) < 1e-9 and share > 0.99
