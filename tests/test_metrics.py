"""Metrics on synthetic trajectories whose answers are known in closed form."""
import math

import numpy as np
import pytest

from robofish.sims import metrics as M

F = 1.25                      # beat frequency [Hz]
P = 1 / F
T = np.arange(0, 40 + 1e-9, 0.01)


def straight_swim(V=0.05, tau=3.0, wiggle=0.01, surge_amp=0.004):
    """Accelerating forward swim along +X with a lateral wiggle and a surge oscillation."""
    w = 2 * np.pi * F
    Vx = V * (1 - np.exp(-T / tau)) + surge_amp * np.sin(w * T)
    X = V * (T - tau * (1 - np.exp(-T / tau))) - surge_amp / w * (np.cos(w * T) - 1)
    Y = wiggle * np.sin(w * T)
    return dict(t=T, X=X, Y=Y, Z=np.zeros_like(T), Vx=Vx, Vy=np.zeros_like(T), Vz=np.zeros_like(T),
                roll=np.zeros_like(T), pitch=2.0 + 1.5 * np.sin(w * T), yaw=3.0 * np.cos(w * T),
                wz=np.zeros_like(T))


def circle_swim(R=0.6, omega_deg=6.0, wiggle=0.005, climb=0.01):
    """Steady turn of radius R at omega deg/s to starboard (X north, Y east), rising at ``climb``."""
    om = np.radians(omega_deg)
    heading = om * T
    r = R + wiggle * np.sin(2 * np.pi * F * T)
    X, Y = r * np.sin(heading), R - r * np.cos(heading)
    U = R * om
    return dict(t=T, X=X, Y=Y, Z=0.5 - climb * T, Vx=np.full_like(T, U), Vy=np.zeros_like(T),
                Vz=np.zeros_like(T), roll=np.full_like(T, -4.0), pitch=np.zeros_like(T),
                yaw=np.degrees(np.angle(np.exp(1j * heading))) + 2 * np.sin(2 * np.pi * F * T),
                wz=np.full_like(T, omega_deg))


def test_moving_average_of_a_sine_over_its_period_is_its_offset():
    y = 0.3 + np.sin(2 * np.pi * F * T)
    ma = M.moving_average(T, y, P)
    assert np.all(np.isnan(ma[:80]))
    assert np.allclose(ma[80:], 0.3, atol=1e-12)


def test_period_need_not_be_a_multiple_of_the_sample_interval():
    t = np.arange(0, 30 + 1e-9, 0.05)                  # 1.5 Hz: 13.33 samples per beat
    y = 7.0 + 16.0 * np.sin(2 * np.pi * 1.5 * t + 0.3)
    ma = M.moving_average(t, y, 1 / 1.5)
    assert np.nanmax(np.abs(ma - 7.0)) < 2e-3 * 7.0
    assert M.steady_start(t, y, 1 / 1.5) <= 1.0
    assert M.cycle_mean(t, y, 1 / 1.5) == pytest.approx(7.0, rel=2e-3)


def test_steady_start_of_a_first_order_rise():
    # |V e^{-t/tau}| <= 5 % of V from t = tau ln 20; the trailing average lags by <= one period
    tau = 3.0
    c = straight_swim(tau=tau)
    ts = M.steady_start(T, c["Vx"], P, rel_tol=0.05, abs_tol=0)
    assert tau * math.log(20) <= ts <= tau * math.log(20) + P + 0.02


def test_steady_start_is_nan_while_still_accelerating():
    v = 0.05 * (1 - np.exp(-T / 30.0))
    assert math.isnan(M.steady_start(T, v, P, rel_tol=0.01, abs_tol=0))


def test_cycle_means_and_amplitudes_of_a_straight_swim():
    c = straight_swim()
    s = M.summarize(c, F)
    # the window starts once within 5 %, so the rest of the transient biases the mean a little
    assert s["Vx"] == pytest.approx(0.05, rel=5e-3)
    assert s["VX_in"] == pytest.approx(0.05, rel=5e-3)
    assert s["VY_in"] == pytest.approx(0.0, abs=1e-6)
    assert s["Vx_amp"] == pytest.approx(0.004, rel=0.02)
    assert s["pitch_mean"] == pytest.approx(2.0, abs=1e-3)
    assert s["pitch_amp"] == pytest.approx(1.5, rel=0.01)
    assert s["yaw_amp"] == pytest.approx(3.0, rel=0.01)
    assert s["lateral_amp"] == pytest.approx(0.01, rel=0.05)
    assert s["turn_rate"] == pytest.approx(0.0, abs=0.05)
    assert s["turn_radius"] > 50          # straight: speed / ~0 rate
    assert s["path_speed"] == pytest.approx(0.05, rel=0.01)


def test_turning_rate_radius_and_climb_of_a_helix():
    c = circle_swim(R=0.6, omega_deg=6.0, climb=0.01)
    s = M.summarize(c, F)
    assert s["turn_rate"] == pytest.approx(6.0, rel=0.01)
    assert s["turn_radius"] == pytest.approx(0.6, rel=0.01)
    assert s["climb_rate"] == pytest.approx(0.01, rel=1e-6)
    assert s["VZ_in"] == pytest.approx(-0.01, rel=1e-6)
    assert s["roll_mean"] == pytest.approx(-4.0)
    assert s["path_speed"] == pytest.approx(0.6 * math.radians(6.0), rel=0.02)
    assert s["yaw_amp"] == pytest.approx(2.0, rel=0.02)   # wiggle about the unwrapped heading


def test_turning_radius_of_a_short_arc_falls_back_to_speed_over_rate():
    c = circle_swim(R=2.0, omega_deg=1.0)              # 20 deg of heading in the 20 s window
    r = M.turning_radius(T, c["X"], c["Y"], c["yaw"], P)
    assert r == pytest.approx(2.0, rel=0.02)
    assert M.turning_radius(T, T, 0 * T, 0 * T, P) == math.inf


def test_turning_rate_sign_and_wrap():
    yaw = np.degrees(np.angle(np.exp(-1j * np.radians(20.0) * T)))   # -20 deg/s, wrapping often
    assert M.turning_rate(T, yaw, P) == pytest.approx(-20.0, rel=1e-6)


def test_circle_fit_recovers_centre_and_radius_from_a_noisy_partial_arc():
    rng = np.random.default_rng(1)
    a = np.linspace(0.2, 1.4, 200)                                  # about 70 degrees of arc
    x = 2.0 + 0.8 * np.cos(a) + rng.normal(0, 0.002, a.size)
    y = -1.0 + 0.8 * np.sin(a) + rng.normal(0, 0.002, a.size)
    xc, yc, r, rms = M.fit_circle(x, y)
    assert (xc, yc, r) == pytest.approx((2.0, -1.0, 0.8), abs=0.01)
    assert rms == pytest.approx(0.002, rel=0.3)


def test_circle_fit_of_a_line_is_infinite():
    x = np.linspace(0, 1, 50)
    assert M.fit_circle(x, 2 * x)[2] == math.inf


def test_unknown_metric_is_a_clear_error():
    from robofish.errors import RobofishError
    with pytest.raises(RobofishError, match="unknown metric 'speed'"):
        M.summarize(straight_swim(), F, names=["speed"])
