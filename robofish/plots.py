"""Figures of runs a researcher can read: depth drawn downward, closed loops shown as set-point vs.
measured vs. true with the controller's commands, waypoints on the trajectory, and a title that
says the assembly, the commands and the schedule.  Shared helpers (titles, depth axes, robust
limits, atomic saving) serve the scenario, sweep and identification figures too.

Figures are built on :class:`matplotlib.figure.Figure` directly (no pyplot state), so functions
return them for tests and callers save them with :func:`save_figure`.
"""
from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np

DEG_UNITS = {"deg": "°"}


# ----------------------------------------------------------------------------------- text
def _fmt(name: str, value: float, unit: str = "") -> str:
    u = DEG_UNITS.get(unit, f" {unit}" if unit and unit != "1" else "")
    return f"{name} = {value:g}{u}"


def command_text(commands: dict | None, inputs: dict | None = None, schedule=None) -> str:
    """'f = 1 Hz, P3 = 15° (other commands 0); schedule: t = 10 s: O3 = 30°'.

    ``inputs``: the diagram's system inputs (units, start values: an input not commanded shows
    its start value when that is not 0)."""
    inputs = inputs or {}
    values = {n: float(si.start) for n, si in inputs.items()}
    values.update({k: float(v) for k, v in (commands or {}).items()})
    unit = lambda k: inputs[k].unit if k in inputs else ""  # noqa: E731
    shown = [_fmt(k, v, unit(k)) for k, v in values.items() if v != 0 or k in (commands or {})]
    zero = [k for k, v in values.items() if v == 0 and k not in (commands or {})]
    text = ", ".join(shown) if shown else "all commands 0"
    if shown and zero:
        text += " (other commands 0)"
    if schedule:
        steps = [f"t = {t:g} s: " + ", ".join(_fmt(k, v, unit(k)) for k, v in cmds.items()) for t, cmds in schedule]
        text += "; schedule " + "; ".join(steps)
    return text


def figure_title(assembly: str, commands=None, inputs=None, schedule=None, what: str = "", width: int = 110) -> str:
    """The assembly and the commands (and schedule), wrapped to ``width`` characters."""
    head = f"{assembly}" + (f" — {what}" if what else "")
    return textwrap.fill(f"{head}: {command_text(commands, inputs, schedule)}", width)


# ----------------------------------------------------------------------------------- axes
def depth_axis(ax, axis: str = "y", label: str = "depth Z [m]") -> None:
    """Inertial Z is depth (down positive): draw it growing downward, so an ascent goes up."""
    if axis == "z":
        ax.set_zlabel(label)
        if not ax.zaxis_inverted():
            ax.invert_zaxis()
        return
    getattr(ax, f"set_{axis}label")(label)
    inverted = ax.yaxis_inverted() if axis == "y" else ax.xaxis_inverted()
    if not inverted:
        (ax.invert_yaxis if axis == "y" else ax.invert_xaxis)()


def _min_span(ax, axis: str, span: float) -> None:
    """Keep at least ``span`` of data range visible (millimetre wiggles do not fill a panel)."""
    get, put = (ax.get_ylim, ax.set_ylim) if axis == "y" else (ax.get_xlim, ax.set_xlim)
    a, b = get()
    if abs(b - a) < span:
        c, s = 0.5 * (a + b), math.copysign(span / 2, b - a)
        put(c - s, c + s)


# ----------------------------------------------------------------------------------- numbers
def informative(values) -> bool:
    """False when a metric is zero or constant everywhere (or has no finite value): nothing to plot."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return bool(len(v)) and float(np.ptp(v)) > 1e-12 * max(1.0, float(np.max(np.abs(v))))


def robust_range(values, k: float = 3.0):
    """(lo, hi, clipped): the data range, or Tukey's far-out fences (quartiles ∓ k·IQR) when values
    lie far beyond them, so one outlier does not flatten a colour map or a line plot."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if not len(v):
        return 0.0, 1.0, False
    lo, hi = float(v.min()), float(v.max())
    q1, q3 = np.percentile(v, [25, 75])
    iqr = q3 - q1
    if iqr <= 0:
        return lo, hi, False
    flo, fhi = max(lo, q1 - k * iqr), min(hi, q3 + k * iqr)
    # a side is clipped only when its far-out values would squeeze the rest into a third of the scale:
    # a diverged member is cut off, a tall but genuine peak (one curve's maximum) is drawn
    span = fhi - flo
    if hi - fhi <= 2 * span:
        fhi = hi
    if flo - lo <= 2 * span:
        flo = lo
    return flo, fhi, (flo > lo or fhi < hi)


# ----------------------------------------------------------------------------------- saving
def save_figure(fig, path, dpi: int = 100) -> None:
    """Write atomically (an existing file is replaced in one rename, never half-written)."""
    from .io import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=Path(path).suffix.lstrip(".") or "png")


def new_figure(figsize):
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout="constrained")  # room for the suptitle and colour bars


# ----------------------------------------------------------------------------------- one run
def _inputs_series(t, name: str, inputs: dict, commands: dict | None, schedule) -> np.ndarray:
    """A system input over time: its start value, the command, then each schedule change."""
    v = np.full(len(t), float(inputs[name].start) if name in inputs else np.nan)
    if commands and name in commands:
        v[:] = float(commands[name])
    for ts, cmds in sorted(schedule or [], key=lambda e: e[0]):
        if name in cmds:
            v[t >= ts - 1e-9] = float(cmds[name])
    return v


def _series(sig, cols, t, inputs, commands, schedule):
    if sig is None:
        return None
    if sig.input is not None:
        return _inputs_series(t, sig.input, inputs, commands, schedule)
    return sig.series(cols)


def run_figure(result, layout=None, *, assembly: str | None = None, commands: dict | None = None,
               schedule=None, member: int = 0, title: str | None = None):
    """The figure of one run (member ``member``): top and side views (waypoints drawn), attitude,
    velocities, fin angles; for a closed loop one panel per controller (set-point, measured, true)
    and one of the controllers' commands."""
    from .loops import control_loops, waypoints

    cols = result.member(member) if hasattr(result, "member") else dict(result)
    t = np.asarray(cols["t"])
    diagram = layout.diagram if layout is not None else None
    inputs = diagram.inputs if diagram is not None else {}
    loops = control_loops(diagram) if diagram is not None else []
    wps = waypoints(layout) if layout is not None else []
    zetas = sorted(k for k in cols if k.startswith("zeta"))
    panels = ["top", "side", "attitude", "linear", "angular"] + (["fins"] if zetas else [])
    panels += [("loop", lp) for lp in loops] + (["commands"] if loops else [])
    nrow = math.ceil(len(panels) / 2)
    fig = new_figure((11, 3.1 * nrow + 0.8))
    axs = fig.subplots(nrow, 2, squeeze=False).ravel()
    for ax in axs[len(panels):]:
        ax.set_visible(False)
    unit_of = getattr(result, "units", {}) or {}
    for ax, pn in zip(axs, panels):
        ax.grid(alpha=0.3)
        if pn == "top":
            ax.plot(cols["X"], cols["Y"], lw=1.2, label="path")
            ax.plot(cols["X"][:1], cols["Y"][:1], "ko", ms=4, label="start")
            if "kf_X" in cols and "kf_Y" in cols:
                ax.plot(cols["kf_X"], cols["kf_Y"], lw=0.8, color="0.5", label="Kalman track")
            for w in wps:
                ax.plot(w.points[:, 0], w.points[:, 1], "rX", ms=8, label=f"waypoints ({w.block})")
                for k, (x, y, z) in enumerate(w.points):
                    if w.radius > 0:
                        ax.add_patch(_circle((x, y), w.radius))
                    ax.annotate(f"{k}: Z {z:.2f} m", (x, y), textcoords="offset points", xytext=(5, 5), fontsize=7)
            ax.set(xlabel="X [m]", ylabel="Y [m] (starboard)", title="trajectory, top view (seen from above)")
            ax.set_aspect("equal", adjustable="datalim")
            ax.invert_yaxis()   # seen from above with X to the right, starboard (+Y) is down the page
            ax.legend(fontsize=7)
        elif pn == "side":
            ax.plot(cols["X"], cols["Z"], lw=1.2, label="path")
            ax.plot(cols["X"][:1], cols["Z"][:1], "ko", ms=4, label="start")
            for w in wps:
                ax.plot(w.points[:, 0], w.points[:, 2], "rX", ms=8, label="waypoints")
            ax.set(xlabel="X [m]", title="trajectory, side view (up is up)")
            _min_span(ax, "y", 0.05)
            depth_axis(ax)
            ax.legend(fontsize=7)
        elif pn in ("attitude", "linear", "angular", "fins"):
            keys = {"attitude": ("roll", "pitch", "yaw"), "linear": ("Vx", "Vy", "Vz"),
                    "angular": ("wx", "wy", "wz"), "fins": zetas}[pn]
            for k in keys:
                if k in cols:
                    ax.plot(t, cols[k], lw=1, label=k)
            ax.set(xlabel="t [s]", title={"attitude": "attitude (pitch + nose up)",
                                          "linear": "linear velocity (body frame)",
                                          "angular": "angular velocity (body frame)", "fins": "fin angles ζ"}[pn],
                   ylabel={"attitude": "[deg]", "linear": "[m/s]", "angular": "[deg/s]", "fins": "[deg]"}[pn])
            ax.legend(fontsize=7, ncol=len(keys))
        elif pn == "commands":
            _commands_panel(ax, loops, cols, t)
        else:
            _loop_panel(ax, pn[1], cols, t, inputs, commands, schedule, unit_of)
    for ax in axs[:2]:
        ax.xaxis.set_major_locator(_ticks())
    fig.suptitle(title or figure_title(assembly or (diagram.name if diagram else "run"), commands, inputs, schedule),
                 fontsize=10)
    return fig


def _ticks():
    from matplotlib.ticker import MaxNLocator

    return MaxNLocator(7)


def _commands_panel(ax, loops, cols, t):
    """Every controller output; a second unit gets the right-hand axis (O in deg, f in Hz)."""
    by_unit = {}
    for lp in loops:
        for c in lp.commands:
            y = c.series(cols)
            if y is not None:
                by_unit.setdefault(c.unit, []).append((c, y))
    handles = []
    for k, (unit, series) in enumerate(list(by_unit.items())[:2]):  # a third unit would need a third axis
        target = ax if k == 0 else ax.twinx()
        target.set_ylabel(f"[{unit}]")
        for c, y in series:
            handles += target.plot(t, y, lw=1, color=f"C{len(handles)}", label=f"{c.channels[0]} [{unit}] ({c.label})")
    ax.set(xlabel="t [s]", title="controller commands")
    ax.legend(handles=handles, fontsize=7)


def _circle(xy, r):
    from matplotlib.patches import Circle

    return Circle(xy, r, fill=False, ls="--", color="r", lw=0.8)


def _loop_panel(ax, lp, cols, t, inputs, commands, schedule, unit_of):
    """Set-point vs. measured vs. true of one controller."""
    sp = _series(lp.setpoint, cols, t, inputs, commands, schedule)
    ms = _series(lp.measured, cols, t, inputs, commands, schedule)
    tr = _series(lp.true, cols, t, inputs, commands, schedule)
    vec = len(lp.measured.channels) > 1
    if ms is not None:
        ax.plot(t, ms, ".", ms=1.5, color="0.55", label=f"measured: {'|' if vec else ''}{lp.measured.label}{'|' if vec else ''}")
    if tr is not None:
        ax.plot(t, tr, lw=1.2, color="C0", label=f"true: {lp.true.channels[0] if lp.true.channels else lp.true.label}")
    if sp is not None:
        ax.plot(t, sp, "--", lw=1.2, color="k", label=f"set-point: {lp.setpoint.label}")
    missing = [n for n, s in (("set-point", sp), ("measured", ms)) if s is None]
    unit = lp.measured.unit
    ax.set(xlabel="t [s]", ylabel=f"{lp.quantity} [{unit}]",
           title=f"{lp.kind} '{lp.controller}': set-point, measured, true"
           + (f" ({', '.join(missing)} not recorded)" if missing else ""))
    if lp.quantity == "depth" or (lp.true is not None and lp.true.channels == ["Z"]):
        depth_axis(ax, label=f"depth [{unit}]")
    ax.legend(fontsize=7)


def plot_run(result, path, title: str = "", *, layout=None, assembly=None, commands=None, schedule=None,
             member: int = 0) -> None:
    """Save :func:`run_figure` of ``member`` to ``path`` (atomically)."""
    fig = run_figure(result, layout, assembly=assembly, commands=commands, schedule=schedule, member=member,
                     title=title or None)
    save_figure(fig, path, dpi=100)


# ------------------------------------------------------------------------ several fish (issue 19)
def fish_prefixes(channels) -> list[str]:
    """The components that carry a fish's channels (``fish1.X`` ... ``fish1.yaw``): ["fish1", ...]."""
    names = set(channels)
    heads = sorted({n.rsplit(".", 1)[0] for n in names if "." in n})
    return [h for h in heads if all(f"{h}.{c}" in names for c in ("X", "Y", "Z", "yaw", "Vx"))]


def plot_school(result, path, prefixes, title: str = "") -> None:
    """Several fish overlaid: top and side views, heading and forward speed, one colour per fish
    (each fish feels only itself: there is no hydrodynamic coupling between them)."""
    cols = result.member(0) if hasattr(result, "member") else dict(result)
    t = np.asarray(cols["t"])
    fig = new_figure((12, 8))
    axes = fig.subplots(2, 2)
    for p in prefixes:
        X, Y, Z = cols[f"{p}.X"], cols[f"{p}.Y"], cols[f"{p}.Z"]
        line, = axes[0, 0].plot(X, Y, label=p)
        axes[0, 0].plot(X[:1], Y[:1], "o", color=line.get_color())
        axes[0, 1].plot(X, Z, color=line.get_color(), label=p)
        axes[1, 0].plot(t, cols[f"{p}.yaw"], color=line.get_color(), label=p)
        axes[1, 1].plot(t, cols[f"{p}.Vx"], color=line.get_color(), label=p)
    axes[0, 0].set(xlabel="X [m]", ylabel="Y [m]", title="top view (o: start)")
    axes[0, 0].set_aspect("equal", adjustable="datalim")
    axes[0, 1].set(xlabel="X [m]", title="side view")
    depth_axis(axes[0, 1])
    axes[1, 0].set(xlabel="t [s]", ylabel="yaw [deg]", title="heading")
    axes[1, 1].set(xlabel="t [s]", ylabel="Vx [m/s]", title="forward speed (body frame)")
    for ax in axes.flat:
        ax.legend(fontsize=7)
    fig.suptitle(title or f"{len(prefixes)} fish")
    save_figure(fig, path, dpi=100)
