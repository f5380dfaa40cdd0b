"""Motion metrics of Section IV, as pure functions of recorded arrays (time in s, angles in deg).

A fin-driven fish oscillates at the beat frequency, so "the speed" means a cycle average over a
steady window: whole beat periods at the end of the run, after the transient has died out.
Every function takes plain 1-D arrays (one member) and is tested on synthetic trajectories.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import least_squares

#: used as the averaging period when no fin beats (f = 0)
DEFAULT_PERIOD = 1.0


def beat_period(f: float) -> float:
    return 1.0 / f if f and f > 0 else DEFAULT_PERIOD


def _samples_per(t: np.ndarray, period: float) -> int:
    dt = float(np.median(np.diff(t)))
    return max(1, int(round(period / dt)))


def _antiderivative(t, y):
    """Integral of the cubic spline through the samples: interpolating it between samples is
    accurate to O(dt^4), so averages over a period that is not a whole number of samples do not
    ripple (a linear interpolation left ~0.2 deg/s of ripple on a 40 deg/s yaw-rate wiggle)."""
    from scipy.interpolate import CubicSpline

    return CubicSpline(np.asarray(t, dtype=float), np.asarray(y, dtype=float)).antiderivative()


def moving_average(t, y, period: float) -> np.ndarray:
    """Trailing average over exactly one period (NaN until a whole period is available); the
    period need not be a multiple of the sample interval."""
    t = np.asarray(t, dtype=float)
    I = _antiderivative(t, y)
    out = np.full(t.shape, np.nan)
    ok = t - period >= t[0] - 1e-9
    out[ok] = (I(t[ok]) - I(np.maximum(t[ok] - period, t[0]))) / period
    return out


def _mean_between(t, y, t0: float, t1: float) -> float:
    I = _antiderivative(t, y)
    return float((I(t1) - I(t0)) / (t1 - t0))


def steady_start(t, signals, period: float, rel_tol: float = 0.05, abs_tol=1e-4) -> float:
    """Earliest time after which every signal's cycle average stays within tolerance of its final
    cycle average: |ma - final| <= max(rel_tol*|final|, abs_tol).  ``abs_tol`` may be a list (one per
    signal).  Returns NaN when fewer than two whole periods at the end are steady."""
    t = np.asarray(t, dtype=float)
    signals = [np.asarray(s, dtype=float) for s in (signals if isinstance(signals, (list, tuple)) else [signals])]
    tols = np.broadcast_to(np.asarray(abs_tol, dtype=float), (len(signals),))
    start = t[0]
    for s, atol in zip(signals, tols):
        ma = moving_average(t, s, period)
        final = ma[-1]
        if not np.isfinite(final):
            return math.nan
        bad = ~(np.abs(ma - final) <= max(rel_tol * abs(final), atol))  # NaN counts as not settled
        last_bad = np.nonzero(bad)[0]
        i = last_bad[-1] + 1 if len(last_bad) else 0
        start = max(start, t[min(i, len(t) - 1)])
    if t[-1] - start < 2 * period - 1e-9:
        return math.nan
    return float(start)


def window(t, period: float, t_start: float | None = None, min_cycles: int = 2) -> slice:
    """Index slice of whole periods ending at the last sample, starting at or after ``t_start``
    (default: the last half of the run), at least ``min_cycles`` periods when the run allows."""
    t = np.asarray(t, dtype=float)
    if t_start is None or not np.isfinite(t_start):
        t_start = t[0] + 0.5 * (t[-1] - t[0])
    span = t[-1] - max(t_start, t[0])
    cycles = max(int(math.floor(span / period + 1e-9)), min_cycles)
    cycles = min(cycles, max(1, int(math.floor((t[-1] - t[0]) / period + 1e-9))))
    n = _samples_per(t, period)
    i0 = max(0, len(t) - 1 - cycles * n)
    return slice(i0, len(t))


def cycle_mean(t, y, period: float, t_start: float | None = None) -> float:
    """Mean of ``y`` over the whole periods of the steady window (exact period lengths)."""
    t = np.asarray(t, dtype=float)
    w = window(t, period, t_start)
    cycles = max(1, round((t[-1] - t[w][0]) / period))
    cycles = min(cycles, int(math.floor((t[-1] - t[0]) / period + 1e-9))) or 1
    return _mean_between(t, y, max(t[0], t[-1] - cycles * period), t[-1])


def oscillation_amplitude(t, y, period: float, t_start: float | None = None) -> float:
    """Half the peak-to-peak of ``y`` per period, averaged over the periods of the window, after
    removing a linear trend (so a turning yaw still gives its wiggle).  A sine A sin(.) gives A."""
    w = window(t, period, t_start)
    tt, yy = np.asarray(t, dtype=float)[w], np.asarray(y, dtype=float)[w]
    yy = yy - np.polyval(np.polyfit(tt, yy, 1), tt)
    n = _samples_per(t, period)
    amps = [0.5 * (np.ptp(yy[k:k + n + 1])) for k in range(0, len(yy) - n, n)]
    return float(np.mean(amps)) if amps else 0.5 * float(np.ptp(yy))


def slope(t, y, period: float, t_start: float | None = None) -> float:
    """Least-squares rate of change of ``y`` over the steady window (units of y per second)."""
    w = window(t, period, t_start)
    return float(np.polyfit(np.asarray(t, dtype=float)[w], np.asarray(y, dtype=float)[w], 1)[0])


def turning_rate(t, yaw_deg, period: float, t_start: float | None = None) -> float:
    """Mean yaw rate [deg/s] from the unwrapped heading, positive = yaw to starboard (Z down)."""
    yaw = np.degrees(np.unwrap(np.radians(np.asarray(yaw_deg, dtype=float))))
    return slope(t, yaw, period, t_start)


def climb_rate(t, Z, period: float, t_start: float | None = None) -> float:
    """Rate of rising [m/s] (Z points down, so climbing is -dZ/dt)."""
    return -slope(t, Z, period, t_start)


def inertial_velocity(t, X, Y, Z, period: float, t_start: float | None = None) -> np.ndarray:
    """Displacement over the whole periods of the window divided by their duration, (3,) in m/s."""
    w = window(t, period, t_start)
    t = np.asarray(t, dtype=float)[w]
    p = np.column_stack([np.asarray(a, dtype=float)[w] for a in (X, Y, Z)])
    return (p[-1] - p[0]) / (t[-1] - t[0])


def path_speed(t, X, Y, period: float, t_start: float | None = None) -> float:
    """Horizontal speed along the cycle-averaged path [m/s] (removes the lateral wiggle, keeps
    the curvature of a turn)."""
    mx, my = moving_average(t, X, period), moving_average(t, Y, period)
    w = window(t, period, t_start)
    mx, my, tt = mx[w], my[w], np.asarray(t, dtype=float)[w]
    ok = np.isfinite(mx)
    mx, my, tt = mx[ok], my[ok], tt[ok]
    if len(tt) < 2:
        return math.nan
    return float(np.sum(np.hypot(np.diff(mx), np.diff(my))) / (tt[-1] - tt[0]))


def fit_circle(x, y) -> tuple[float, float, float, float]:
    """Circle through points (x, y): algebraic Kasa fit refined by geometric least squares.

    Returns (xc, yc, radius, rms residual).  A straight path gives a very large radius."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    x0, y0 = x.mean(), y.mean()  # centre the data: the Kasa system is then well conditioned
    u, v = x - x0, y - y0
    A = np.column_stack([u, v, np.ones_like(u)])
    (a, b, c), *_ = np.linalg.lstsq(A, u * u + v * v, rcond=None)
    uc, vc = a / 2, b / 2
    r2 = c + uc * uc + vc * vc
    if not np.isfinite(r2) or r2 <= 0 or math.sqrt(r2) > 1e6 * (np.ptp(u) + np.ptp(v) + 1e-12):
        return math.nan, math.nan, math.inf, math.nan

    def resid(p):
        return np.hypot(u - p[0], v - p[1]) - p[2]

    sol = least_squares(resid, [uc, vc, math.sqrt(r2)], method="lm")
    uc, vc, r = sol.x
    if abs(r) > 1e3 * (np.ptp(u) + np.ptp(v)):  # a straight line within round-off
        return math.nan, math.nan, math.inf, math.nan
    return float(uc + x0), float(vc + y0), float(abs(r)), float(np.sqrt(np.mean(sol.fun ** 2)))


def turning_radius(t, X, Y, yaw_deg, period: float, t_start: float | None = None,
                   min_arc_deg: float = 60.0) -> float:
    """Radius [m] of a steady turn.  When the steady window sweeps at least ``min_arc_deg`` of
    heading: the circle fitted to the cycle-averaged horizontal path (the wiggle removed).  A shorter
    arc cannot pin a circle down (the fit follows the wiggle), so then the kinematic radius of a
    steady turn, path speed / |turning rate|; inf for a straight swim."""
    rate = turning_rate(t, yaw_deg, period, t_start)
    w = window(t, period, t_start)
    tt = np.asarray(t, dtype=float)[w]
    if abs(rate) * (tt[-1] - tt[0]) >= min_arc_deg:
        mx, my = moving_average(t, X, period)[w], moving_average(t, Y, period)[w]
        ok = np.isfinite(mx)
        return fit_circle(mx[ok], my[ok])[2]
    if rate == 0:
        return math.inf
    return path_speed(t, X, Y, period, t_start) / abs(math.radians(rate))


def lateral_oscillation(t, X, Y, period: float, t_start: float | None = None) -> float:
    """Amplitude [m] of the sideways wiggle of the path about its cycle-averaged path, measured
    perpendicular to the direction of travel (the "lateral oscillation" of fish swimming)."""
    t = np.asarray(t, dtype=float)
    X, Y = np.asarray(X, dtype=float), np.asarray(Y, dtype=float)
    n = _samples_per(t, period)
    # centred moving average: the mean path at each instant
    k = np.ones(n + 1) / (n + 1)
    mx, my = np.convolve(X, k, "same"), np.convolve(Y, k, "same")
    w = window(t, period, t_start)
    h = n // 2 + 1
    idx = np.arange(len(t))[w]
    idx = idx[(idx >= h) & (idx < len(t) - h)]
    if len(idx) < 3:
        return math.nan
    dx, dy = np.gradient(mx)[idx], np.gradient(my)[idx]
    norm = np.hypot(dx, dy)
    norm[norm == 0] = 1.0
    side = ((X[idx] - mx[idx]) * -dy + (Y[idx] - my[idx]) * dx) / norm
    return oscillation_amplitude(t[idx], side, period, t[idx][0])


# --------------------------------------------------------------------- all metrics of one run
#: metric name -> (unit, description); the names scenario files and sweeps use
METRICS = {
    "Vx": ("m/s", "cycle-averaged body surge speed"),
    "Vy": ("m/s", "cycle-averaged body sway speed"),
    "Vz": ("m/s", "cycle-averaged body heave speed (down positive)"),
    "U": ("m/s", "cycle-averaged body speed |V|"),
    "VX_in": ("m/s", "inertial X velocity (displacement / time)"),
    "VY_in": ("m/s", "inertial Y velocity"),
    "VZ_in": ("m/s", "inertial Z velocity (down positive)"),
    "path_speed": ("m/s", "horizontal speed along the cycle-averaged path"),
    "turn_rate": ("deg/s", "mean yaw rate"),
    "turn_radius": ("m", "turn radius: circle fit of the path (arc >= 60 deg), else speed / rate"),
    "climb_rate": ("m/s", "rate of rising (-dZ/dt)"),
    "roll_mean": ("deg", "cycle-averaged roll"),
    "pitch_mean": ("deg", "cycle-averaged pitch (nose up positive)"),
    "yaw_mean": ("deg", "cycle-averaged yaw"),
    "roll_amp": ("deg", "roll oscillation amplitude"),
    "pitch_amp": ("deg", "pitch oscillation amplitude"),
    "yaw_amp": ("deg", "yaw oscillation amplitude (trend removed)"),
    "Vx_amp": ("m/s", "surge speed oscillation amplitude"),
    "lateral_amp": ("m", "lateral oscillation of the path"),
    "depth_change": ("m", "Z at the end minus Z at the start (down positive)"),
    "t_steady": ("s", "time from which the cycle-averaged speeds are steady (NaN: never)"),
}


def summarize(cols: dict, f: float, names=None) -> dict:
    """Every metric (or those in ``names``) of one run; ``cols`` maps channel names to 1-D arrays
    (t, X, Y, Z, roll, pitch, yaw, Vx, Vy, Vz, wz) as recorded; ``f`` is the beat frequency [Hz]."""
    t = np.asarray(cols["t"], dtype=float)
    P = beat_period(f)
    U = np.sqrt(cols["Vx"] ** 2 + cols["Vy"] ** 2 + cols["Vz"] ** 2)
    ts = steady_start(t, [U, cols["wz"]], P, abs_tol=[2e-4, 0.05])
    out = {"t_steady": ts}
    get = {
        "Vx": lambda: cycle_mean(t, cols["Vx"], P, ts),
        "Vy": lambda: cycle_mean(t, cols["Vy"], P, ts),
        "Vz": lambda: cycle_mean(t, cols["Vz"], P, ts),
        "U": lambda: cycle_mean(t, U, P, ts),
        "VX_in": lambda: inertial_velocity(t, cols["X"], cols["Y"], cols["Z"], P, ts)[0],
        "VY_in": lambda: inertial_velocity(t, cols["X"], cols["Y"], cols["Z"], P, ts)[1],
        "VZ_in": lambda: inertial_velocity(t, cols["X"], cols["Y"], cols["Z"], P, ts)[2],
        "path_speed": lambda: path_speed(t, cols["X"], cols["Y"], P, ts),
        "turn_rate": lambda: turning_rate(t, cols["yaw"], P, ts),
        "turn_radius": lambda: turning_radius(t, cols["X"], cols["Y"], cols["yaw"], P, ts),
        "climb_rate": lambda: climb_rate(t, cols["Z"], P, ts),
        "roll_mean": lambda: cycle_mean(t, cols["roll"], P, ts),
        "pitch_mean": lambda: cycle_mean(t, cols["pitch"], P, ts),
        "yaw_mean": lambda: cycle_mean(t, cols["yaw"], P, ts),
        "roll_amp": lambda: oscillation_amplitude(t, cols["roll"], P, ts),
        "pitch_amp": lambda: oscillation_amplitude(t, cols["pitch"], P, ts),
        "yaw_amp": lambda: oscillation_amplitude(t, np.degrees(np.unwrap(np.radians(cols["yaw"]))), P, ts),
        "Vx_amp": lambda: oscillation_amplitude(t, cols["Vx"], P, ts),
        "lateral_amp": lambda: lateral_oscillation(t, cols["X"], cols["Y"], P, ts),
        "depth_change": lambda: float(cols["Z"][-1] - cols["Z"][0]),
    }
    for name in (names or METRICS):
        if name == "t_steady":
            continue
        if name not in get:
            from ..errors import RobofishError
            raise RobofishError(f"unknown metric '{name}' (metrics: {', '.join(METRICS)})")
        with np.errstate(all="ignore"):
            out[name] = float(get[name]())
    return out if names is None else {k: out[k] for k in names if k in out} | {"t_steady": ts}
