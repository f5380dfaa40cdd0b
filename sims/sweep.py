"""``robofish sweep``: a grid of commands or parameters run as one batch; a tidy CSV and plots.

    robofish sweep robofish f=0.5:1.5:0.1 P3=10:30:5 --metric Vx --out sweep-fwd
    robofish sweep robofish f=1 O3=15:40:5 P3=15 hydro3.c_L1=0.6,0.8,1.0 --out grid
    robofish sweep --preset fig8 --out fig8            # the paper's grids (fig7, fig8, fig9b)

An axis is ``KEY=lo:hi:step`` (inclusive), ``KEY=v1,v2,...`` or ``KEY=v`` (fixed).  KEY is a command
(f, P1..O3) or a ``block.param``; ``P1+P2=10:30:5`` drives several keys with the same value.
"""
from __future__ import annotations

import itertools
import math
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import RobofishError
from .metrics import METRICS, summarize
from .. import backends

CHANNELS = ["X", "Y", "Z", "roll", "pitch", "yaw", "Vx", "Vy", "Vz", "wz"]
DEFAULT_METRICS = ["Vx", "Vz", "turn_rate", "turn_radius", "climb_rate", "pitch_mean", "roll_mean"]


class SweepError(RobofishError):
    """A malformed axis, an empty grid or an unusable output directory."""


# --------------------------------------------------------------------------------- axes
#: the largest sweep the CLI starts (ten times the benchmark's large batch); more is a typo in a step
MAX_MEMBERS = 100_000


def parse_axis(item: str) -> tuple[str, list[float]]:
    """'f=0.5:1.5:0.1' -> ('f', [0.5, 0.6, ..., 1.5]); errors quote the item."""
    key, sep, spec = str(item).partition("=")
    key, spec = key.strip(), spec.strip()
    if not sep or not key or not spec:
        raise SweepError(f"axis '{item}': expected KEY=lo:hi:step, KEY=v1,v2,... or KEY=value")

    def num(s):
        try:
            v = float(s)
        except ValueError:
            raise SweepError(f"axis '{item}': '{s}' is not a number") from None
        if not math.isfinite(v):
            raise SweepError(f"axis '{item}': '{s}' is not finite")
        return v

    if ":" in spec:
        parts = spec.split(":")
        if len(parts) != 3:
            raise SweepError(f"axis '{item}': a range is lo:hi:step (inclusive), got {len(parts)} parts")
        lo, hi, step = (num(p) for p in parts)
        if step <= 0:
            raise SweepError(f"axis '{item}': step must be positive, got {step:g}")
        if hi < lo:
            raise SweepError(f"axis '{item}': the range has no points (hi {hi:g} < lo {lo:g})")
        n = int(math.floor((hi - lo) / step + 1e-9)) + 1
        if n > MAX_MEMBERS:
            raise SweepError(f"axis '{item}': {n:.3g} points (at most {MAX_MEMBERS}); use a coarser step")
        values = [round(lo + k * step, 10) for k in range(n)]
    else:
        values = [num(p) for p in spec.split(",") if p.strip()] if "," in spec else [num(spec)]
        if not values:
            raise SweepError(f"axis '{item}': no values")
    return key, values


@dataclass
class Part:
    """One grid of a sweep: varying axes, fixed values, the metrics to extract and trend claims."""

    name: str
    title: str
    axes: dict                   # key ('f', 'P1+P2', 'hydro3.c_L1') -> list of values
    fixed: dict = field(default_factory=dict)
    metrics: list = field(default_factory=lambda: list(DEFAULT_METRICS))
    claims: list = field(default_factory=list)
    x: str | None = None         # the axis plots put on x (default: the first varying one)

    def grid(self) -> list[dict]:
        """Rows of axis values (keys as given, e.g. 'P1+P2'), the last axis varying fastest."""
        keys = list(self.axes)
        return [dict(zip(keys, combo)) for combo in itertools.product(*(self.axes[k] for k in keys))]

    def members(self) -> list[dict]:
        out = []
        for row in self.grid():
            m = dict(self.fixed)
            for k, v in row.items():
                for sub in k.split("+"):
                    m[sub] = v
            out.append(m)
        return out


# --------------------------------------------------------------------------------- presets
def _rng(lo, hi, step):
    return parse_axis(f"x={lo}:{hi}:{step}")[1]


def preset(name: str, quick: bool = False) -> list[Part]:
    """The paper's grids (Section IV C-E).  ``quick``: coarse grids for tests and --quick reports."""
    freq = _rng(0.5, 1.5, 0.5 if quick else 0.1)
    amp = _rng(10, 30, 10 if quick else 5)
    if name == "fig7":
        return [
            Part("forward", "Fig. 7 (a, b): tail-driven forward speed", {"f": freq, "P3": amp}, {}, ["Vx"], [
                dict(text="forward speed increases with the beat frequency", metric="Vx", along="f", trend="increasing"),
                dict(text="forward speed increases with the tail amplitude", metric="Vx", along="P3", trend="increasing"),
            ]),
            Part("backward", "Fig. 7 (c, d): pectoral-driven backward speed (zero offsets)",
                 {"f": freq, "P1+P2": amp}, {}, ["Vx"], [
                dict(text="pectorals with zero offsets swim backward (Vx < 0 over the grid)", metric="Vx", sign="negative"),
                dict(text="backward speed |Vx| increases with the beat frequency", metric="Vx", along="f",
                     trend="increasing", abs=True),
                dict(text="backward speed |Vx| increases with the pectoral amplitude", metric="Vx", along="P1+P2",
                     trend="increasing", abs=True),
                dict(text="backward speeds are comparable to the tail-driven forward speeds (mean ratio 0.5..2)",
                     metric="Vx", ratio_to=("forward", "Vx"), range=(0.5, 2.0)),
            ]),
        ]
    if name == "fig8":
        offs = _rng(15, 40, 12.5 if quick else 5)
        return [Part("turning", "Fig. 8: turning with a tail offset (P3 = 15 deg)", {"f": freq, "O3": offs},
                     {"P3": 15.0}, ["turn_rate", "turn_radius", "path_speed"], [
            dict(text="turning rate increases with the beat frequency", metric="turn_rate", along="f", trend="increasing", abs=True),
            dict(text="turning rate increases with the tail offset", metric="turn_rate", along="O3", trend="increasing", abs=True),
            dict(text="turning radius is about constant with the beat frequency (variation < 20 %)",
                 metric="turn_radius", along="f", trend="constant"),
            dict(text="turning radius changes monotonically with the offset (the paper says both 'decreases' "
                      "and 'increases')", metric="turn_radius", along="O3", trend="monotonic"),
        ])]
    if name == "fig9b":
        offs = _rng(10, 90, 40 if quick else 10)
        return [Part("pitching", "Fig. 9 (b): Vx, Vz vs pectoral offset (P1 = P2 = 15 deg)",
                     {"f": [1.5, 2.0], "O1+O2": offs}, {"P1": 15.0, "P2": 15.0}, ["Vx", "Vz", "pitch_mean"], [
            dict(text="Vx decreases with the pectoral offset", metric="Vx", along="O1+O2", trend="decreasing"),
            dict(text="Vz increases with the pectoral offset (the text says V_y; Fig. 9b plots V_z)",
                 metric="Vz", along="O1+O2", trend="increasing"),
        ], x="O1+O2")]
    raise SweepError(f"unknown preset '{name}' (presets: {', '.join(PRESETS)})")


PRESETS = ("fig7", "fig8", "fig9b")
DURATION = {False: 40.0, True: 15.0}   # full and quick: long enough for the tail-driven speeds to settle


# --------------------------------------------------------------------------------- running
@dataclass
class PartResult:
    part: Part
    rows: list        # grid rows (axis values)
    table: dict       # column -> array: axis columns, metric columns, t_steady, failed
    skipped: list = field(default_factory=list)   # metrics not plotted: zero or constant everywhere
    units: dict = field(default_factory=dict)     # axis key -> unit ('P1+P2' -> 'deg', 'hydro3.c_L1' -> '1')


def run_parts(parts: list[Part], assembly="robofish", overrides=(), duration=40.0, record_dt=0.05,
              progress=True, scheduler=None, backend="auto") -> list[PartResult]:
    """Every member of every part in ONE batch; metrics per member."""
    from .runner import run_batch

    members, spans = [], []
    for p in parts:
        ms = p.members()
        if not ms:
            raise SweepError(f"sweep '{p.name}': the grid has no points")
        spans.append((len(members), len(members) + len(ms)))
        members.extend(ms)
    n = len(members)
    prefixes = sorted({m.rpartition(".")[0] for p in parts for m in p.metrics})  # "" or fish2, fish1, ...
    channels = [f"{q}.{c}" if q else c for q in prefixes for c in CHANNELS]
    res = run_batch(assembly, members, duration, record_dt=record_dt, channels=channels,
                    overrides=tuple(overrides), progress=progress, chunk_size=max(16, math.ceil(n / 20)),
                    scheduler=scheduler, backend=backend)
    failed = {f.member for f in res.failures}
    out = []
    for p, (a, b) in zip(parts, spans):
        rows = p.grid()
        table = {k: np.array([r[k] for r in rows], dtype=float) for k in p.axes}
        for m in p.metrics + ["t_steady"]:
            table[m] = np.full(len(rows), np.nan)
        table["failed"] = np.zeros(len(rows))
        for i in range(a, b):
            j = i - a
            if i in failed:
                table["failed"][j] = 1
                continue
            s = _summarize(res.member(i), members[i], p.metrics)
            for m in p.metrics + ["t_steady"]:
                table[m][j] = s[m]
        out.append(PartResult(p, rows, table, units=axis_units(assembly, overrides, p.axes)))
    return out


def axis_units(assembly, overrides, keys) -> dict:
    """Each axis key's unit from the assembly: a command's input unit, a parameter's declared unit."""
    from .runner import cached_layout

    layout = cached_layout(assembly, tuple(overrides))
    out = {}
    for key in keys:
        first = key.split("+")[0]
        if first in layout.diagram.inputs:
            out[key] = layout.diagram.inputs[first].unit
        else:
            out[key] = layout.param_decl(first.partition("[")[0])[1].unit
    return out


def _summarize(cols: dict, member: dict, metrics: list) -> dict:
    """The metrics of one member; ``fish2.Vx`` is the metric Vx of component fish2's channels
    (``fish2.X``, ...) and its beat frequency ``fish2.f`` (several fish in one assembly)."""
    groups: dict = {}
    for m in metrics:
        prefix, _, base = m.rpartition(".")
        groups.setdefault(prefix, []).append(base)
    out: dict = {}
    for prefix, names in groups.items():
        sub = cols if not prefix else {"t": cols["t"], **{k[len(prefix) + 1:]: v for k, v in cols.items()
                                                          if k.startswith(prefix + ".")}}
        s = summarize(sub, member.get(f"{prefix}.f" if prefix else "f", 0.0), names)
        out.setdefault("t_steady", s["t_steady"])
        out.update({(f"{prefix}.{k}" if prefix else k): v for k, v in s.items() if k != "t_steady"})
    return out


# --------------------------------------------------------------------------------- claims
def _slices(pr: PartResult, along: str):
    """Index arrays of grid rows that differ only in ``along``."""
    others = [k for k in pr.part.axes if k != along and len(pr.part.axes[k]) > 1]
    groups = {}
    for i, r in enumerate(pr.rows):
        groups.setdefault(tuple(r[k] for k in others), []).append(i)
    return [np.array(g) for g in groups.values()]


def evaluate_trends(results: list[PartResult]) -> list[dict]:
    """Each trend claim of each part with the model's value and a verdict.

    increasing / decreasing / monotonic: median over the grid slices of Spearman's rank correlation
    between the axis and the metric, |rho| >= 0.8 with the stated sign.  constant: median relative
    variation (max - min) / |mean| along the axis <= 20 %.  sign: every member has that sign.
    ratio_to: mean |metric| over mean |other part's metric| within the stated range."""
    from scipy.stats import spearmanr

    by_name = {r.part.name: r for r in results}
    rows = []
    for pr in results:
        for c in pr.part.claims:
            y = pr.table[c["metric"]]
            y = np.abs(y) if c.get("abs") else y
            ok, value = False, math.nan
            if "trend" in c:
                x = pr.table[c["along"]]
                if c["trend"] == "constant":
                    var = []
                    for s in _slices(pr, c["along"]):
                        ys = y[s][np.isfinite(y[s])]
                        if len(ys) > 1 and np.mean(np.abs(ys)) > 0:
                            var.append(np.ptp(ys) / abs(np.mean(ys)))
                    value = float(np.median(var)) if var else math.nan
                    ok, shown = value <= 0.2, f"variation {100 * value:.0f} %"
                else:
                    rhos = []
                    for s in _slices(pr, c["along"]):
                        good = np.isfinite(y[s])
                        if good.sum() > 2 and np.ptp(y[s][good]) > 0:
                            rhos.append(spearmanr(x[s][good], y[s][good])[0])
                    value = float(np.median(rhos)) if rhos else math.nan
                    want = {"increasing": value >= 0.8, "decreasing": value <= -0.8,
                            "monotonic": abs(value) >= 0.8}
                    ok, shown = want[c["trend"]], f"rho = {value:+.2f}"
                target = {"increasing": "rho >= +0.8", "decreasing": "rho <= -0.8", "monotonic": "|rho| >= 0.8",
                          "constant": "variation <= 20 %"}[c["trend"]]
            elif "sign" in c:
                value = float(np.nanmax(y) if c["sign"] == "negative" else np.nanmin(y))
                ok = value < 0 if c["sign"] == "negative" else value > 0
                shown = f"{'max' if c['sign'] == 'negative' else 'min'} {value:.3g} {METRICS[c['metric']][0]}"
                target = "< 0 everywhere" if c["sign"] == "negative" else "> 0 everywhere"
            else:
                other, om = c["ratio_to"]
                if other not in by_name:
                    continue
                value = float(np.nanmean(np.abs(y)) / np.nanmean(np.abs(by_name[other].table[om])))
                lo, hi = c["range"]
                ok, shown, target = lo <= value <= hi, f"ratio {value:.3g}", f"{lo:g} .. {hi:g}"
            ok = bool(ok) and math.isfinite(value)
            rows.append({"figure": pr.part.title.split(":")[0], "claim": c["text"], "metric": c["metric"],
                         "target": target, "model": value, "shown": shown,
                         "verdict": "reproduced" if ok else "not reproduced"})
    return rows


# --------------------------------------------------------------------------------- output
def table_csv(pr: PartResult) -> dict:
    """Tidy columns: one row per member; axis keys as given, e.g. 'P1+P2'."""
    return {k: pr.table[k] for k in list(pr.part.axes) + pr.part.metrics + ["t_steady", "failed"]}


def axis_label(key: str, units: dict | None = None) -> str:
    """'P1+P2' -> 'P1 = P2 [deg]', 'f' -> 'f [Hz]', 'hydro3.c_L1' -> 'hydro3.c_L1 [1]' (units from
    :func:`axis_units`; without them the fish's commands' units)."""
    unit = (units or {}).get(key) or {"f": "Hz"}.get(key.split("+")[0], "deg" if key[:1] in "PO" and "." not in key else "")
    return key.replace("+", " = ") + (f" [{unit}]" if unit else "")


def _categorical(ax, axis: str, values) -> None:
    """Grid values as categories: one cell per listed value, each labelled (at most ~12 labels)."""
    idx = np.arange(len(values))
    step = max(1, math.ceil(len(values) / 12))
    ticks, labels = idx[::step], [f"{v:g}" for v in list(values)[::step]]
    (ax.set_xticks if axis == "x" else ax.set_yticks)(ticks, labels)


def part_figure(prs, metric: str, labels=None, assembly: str | None = None):
    """Line plots of ``metric`` against the first varying axis (one line per value of the second);
    several results (e.g. printed vs calibrated parameters) side by side; a heat map when one
    result has two varying axes.  Outliers beyond Tukey's far-out fences do not set the scale:
    they are drawn as triangles at the edge (lines) or saturate the colour map (heat map), and
    the clipped range is said in the title or the colour bar."""
    from ..plots import command_text, new_figure, robust_range

    prs = prs if isinstance(prs, list) else [prs]
    labels = labels or [""] * len(prs)
    part = prs[0].part
    vary = [k for k in part.axes if len(part.axes[k]) > 1]
    if part.x in vary:
        vary.remove(part.x)
        vary.insert(0, part.x)
    unit = METRICS[metric.rpartition(".")[2]][0]
    heat = len(prs) == 1 and len(vary) == 2
    ncol = len(prs) + (1 if heat else 0)
    fig = new_figure((5.2 * ncol, 4.3))
    axs = fig.subplots(1, ncol, squeeze=False)
    units = prs[0].units
    for j, pr in enumerate(prs):
        ax = axs[0, j]
        y = pr.table[metric]
        lo, hi, clipped = robust_range(y)  # each result its own scale: printed and calibrated differ 50x
        if not vary:
            ax.bar([0], y)
        else:
            x_key = vary[0]
            for s in _slices(pr, x_key):
                rest = {k: pr.rows[s[0]][k] for k in vary[1:]}
                lab = ", ".join(f"{k.replace('+', '=')}={v:g}" for k, v in rest.items())
                line, = ax.plot(pr.table[x_key][s], np.clip(y[s], lo, hi) if clipped else y[s], "o-", ms=3, label=lab)
                if clipped:
                    for edge, out, mk in ((hi, y[s] > hi, "^"), (lo, y[s] < lo, "v")):
                        if out.any():
                            ax.plot(pr.table[x_key][s][out], np.full(out.sum(), edge), mk, ms=7, color=line.get_color())
            ax.set_xlabel(axis_label(x_key, units))
            if len(vary) > 1:
                ax.legend(fontsize=7, ncol=2)
        if clipped:
            pad = 0.05 * (hi - lo)
            ax.set_ylim(lo - pad, hi + pad)
        ax.set_ylabel(f"{metric} [{unit}]")
        note = ""
        if clipped:
            n_out = int(np.sum((y < lo) | (y > hi)))
            note = f"\n{n_out} outlier(s) at the edge (▲▼); all values {np.nanmin(y):.3g} .. {np.nanmax(y):.3g}"
        ax.set_title(f"{labels[j]} {metric}".strip() + note, fontsize=9)
        ax.grid(alpha=0.3)
    if heat:
        pr, ax = prs[0], axs[0, -1]
        lo, hi, clipped = robust_range(pr.table[metric])
        ka, kb = [k for k in part.axes if len(part.axes[k]) > 1]    # grid order: kb varies fastest
        z = pr.table[metric].reshape(len(part.axes[ka]), len(part.axes[kb]))
        xk, yk = (kb, ka) if part.x == kb else (ka, kb)
        # categorical axes: one cell per grid value, labelled with it (a list need not be evenly spaced)
        im = ax.pcolormesh(np.arange(len(part.axes[xk])), np.arange(len(part.axes[yk])), z if xk == kb else z.T,
                           shading="nearest", cmap="viridis", vmin=lo, vmax=hi)
        _categorical(ax, "x", part.axes[xk])
        _categorical(ax, "y", part.axes[yk])
        bar = f"{metric} [{unit}]"
        if clipped:
            bar += f"\ncolours clipped to {lo:.3g} .. {hi:.3g} (data {np.nanmin(z):.3g} .. {np.nanmax(z):.3g})"
        fig.colorbar(im, ax=ax, label=bar, extend="both" if clipped else "neither")
        ax.set(xlabel=axis_label(xk, units), ylabel=axis_label(yk, units), title=f"{metric} (heat map)")
    heads = ", ".join(a for a in ([assembly] if isinstance(assembly, str) else (assembly or [])) if a)
    fixed = command_text(part.fixed) if part.fixed else "no fixed commands"
    fig.suptitle(f"{part.title}\n{heads + ': ' if heads else ''}{fixed}; varying "
                 + ", ".join(axis_label(k, units) for k in vary), fontsize=10)
    return fig


def plot_part(prs, metric: str, path, labels=None, assembly=None) -> None:
    from ..plots import save_figure

    save_figure(part_figure(prs, metric, labels, assembly), path)


def plotted_metrics(prs) -> tuple[list, list]:
    """(metrics worth a figure, metrics zero or constant at every grid point of every result)."""
    from ..plots import informative

    prs = prs if isinstance(prs, list) else [prs]
    keep = [m for m in prs[0].part.metrics if any(informative(pr.table[m]) for pr in prs)]
    return keep, [m for m in prs[0].part.metrics if m not in keep]


@dataclass
class _Staging:
    """Write into a hidden sibling directory, move it into place at the end (nothing half-written)."""

    out: Path
    marker: str

    def __enter__(self) -> Path:
        parent = self.out.parent if str(self.out.parent) else Path(".")
        if not parent.is_dir():
            raise SweepError(f"{self.out}: cannot write, directory '{parent}' does not exist")
        if self.out.exists() and (not self.out.is_dir() or
                                  (any(self.out.iterdir()) and not (self.out / self.marker).exists())):
            raise SweepError(f"{self.out}: exists and is not an earlier output (no {self.marker}); "
                             "choose another --out")
        if not os.access(parent, os.W_OK):
            raise SweepError(f"{self.out}: cannot write (permission denied)")
        self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.", dir=parent))
        return self.tmp

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return False
        old = None
        if self.out.exists():
            old = self.out.with_name(f".{self.out.name}.old-{os.getpid()}")
            os.replace(self.out, old)
        os.replace(self.tmp, self.out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return False


def staging(out, marker: str) -> _Staging:
    return _Staging(Path(out), marker)


def write_part(pr: PartResult, out_dir: Path, assembly: str | None = None) -> list[Path]:
    """The part's tidy CSV and one figure per metric that varies (``pr.skipped``: those that do not)."""
    from ..io import write_csv

    files = [out_dir / f"{pr.part.name}.csv"]
    write_csv(files[0], table_csv(pr))
    keep, pr.skipped = plotted_metrics(pr)
    for m in keep:
        files.append(out_dir / f"{pr.part.name}-{m}.png")
        plot_part(pr, m, files[-1], assembly=assembly)
    return files


# --------------------------------------------------------------------------------- CLI
def add_arguments(p):
    from .. import validate as V

    p.add_argument("items", nargs="*", metavar="[ASSEMBLY] KEY=lo:hi:step",
                   help="assembly (default robofish), then axes: KEY=lo:hi:step (inclusive), KEY=v1,v2 or "
                        "KEY=v; KEY is a command (f, P1..O3), a block.param, or keys joined by '+'")
    p.add_argument("--preset", choices=PRESETS, help="the paper's grids: fig7, fig8 or fig9b")
    p.add_argument("--quick", action="store_true", help="with --preset: coarse grid, 15 s runs")
    p.add_argument("--set", nargs="*", action="extend", default=[], metavar="block.param=V", help="parameter overrides")
    p.add_argument("--metric", nargs="*", metavar="NAME", help=f"metrics (default: {' '.join(DEFAULT_METRICS)}); "
                   f"any of {', '.join(METRICS)}")
    p.add_argument("--duration", type=V.positive, help="simulated time per member [s] (default 40, quick 15)")
    p.add_argument("--scheduler", help="run on dask: 'local' (a LocalCluster here) or tcp://host:port "
                   "(default: in-process, both cores; identical results)")
    p.add_argument("--backend", choices=backends.NAMES, type=backends.canonical, default="auto", help=backends.HELP)
    p.add_argument("--out", required=True, type=V.output_dir, help="output directory (tidy CSV and plots)")
    p.add_argument("--quiet", action="store_true")


def run(args) -> int:
    items = list(args.items)
    assembly = items.pop(0) if items and "=" not in items[0] else "robofish"
    if args.preset:
        if any(i for i in items):
            raise SweepError("--preset takes no axes (its grid is the paper's); use --set for parameters")
        parts = preset(args.preset, args.quick)
        if args.metric:
            for p in parts:
                p.metrics = list(args.metric)
                p.claims = [c for c in p.claims if c["metric"] in p.metrics]
    else:
        if not items:
            raise SweepError("no axes: give e.g. f=0.5:1.5:0.1 P3=10:30:5 (or --preset fig7)")
        axes, fixed = {}, {}
        for it in items:
            k, vals = parse_axis(it)
            if k in axes or k in fixed:
                raise SweepError(f"axis '{it}': {k} is given twice")
            if len(vals) > 1:
                axes[k] = vals
            else:
                fixed.update({sub: vals[0] for sub in k.split("+")})
        if not axes:
            axes = {k: [v] for k, v in fixed.items()}
            fixed = {}
        parts = [Part("sweep", "sweep " + " ".join(items), axes, fixed, list(args.metric or DEFAULT_METRICS))]
    total = sum(math.prod(len(v) for v in p.axes.values()) for p in parts)
    if total > MAX_MEMBERS:
        raise SweepError(f"the grid has {total} members (at most {MAX_MEMBERS}); use coarser steps or fewer axes")
    for p in parts:
        for m in p.metrics:
            if m.rpartition(".")[2] not in METRICS:  # fish2.Vx: the metric of one fish of several
                raise SweepError(f"--metric: unknown metric '{m}' (metrics: {', '.join(METRICS)})")
    duration = args.duration or DURATION[bool(args.quick)]
    from ..validate import run_times
    run_times(duration, 1e-3, 0.05)
    # check keys and values on one member before anything runs (a clear error, nothing written)
    from .runner import run_batch  # noqa: F401  (import errors surface here)
    n = sum(len(p.members()) for p in parts)
    with staging(args.out, "sweep.csv") as tmp:
        t0 = time.perf_counter()
        results = run_parts(parts, assembly, args.set, duration, progress=not args.quiet,
                            scheduler=args.scheduler, backend=args.backend)
        wall = time.perf_counter() - t0
        files = []
        for pr in results:
            files += write_part(pr, tmp, assembly)
        claims = evaluate_trends(results)
        # sweep.csv: every part in one tidy table (marks the directory as a sweep output)
        from ..io import write_csv
        keys = []
        for pr in results:
            for k in table_csv(pr):
                if k not in keys:
                    keys.append(k)
        cols = {"part": [], **{k: [] for k in keys}}
        for i, pr in enumerate(results):
            t = table_csv(pr)
            m = len(pr.rows)
            cols["part"] += [i] * m
            for k in keys:
                cols[k] += list(t[k]) if k in t else [math.nan] * m
        write_csv(tmp / "sweep.csv", cols)
        if claims:
            lines = [f"[{c['verdict']}] {c['figure']}: {c['claim']}: {c['shown']} (target {c['target']})"
                     for c in claims]
            (tmp / "claims.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")
    if not args.quiet:
        print(f"{n} members x {duration:g} s in one batch: {wall:.1f} s wall "
              f"({n * duration / wall:.0f} fish-s per wall-s)")
        for pr in results:
            ok = np.isfinite(pr.table["t_steady"]).mean()
            nf = int(pr.table["failed"].sum())
            print(f"  {pr.part.name}: {len(pr.rows)} points, {100 * ok:.0f} % reached a steady state"
                  + (f", {nf} diverged (metrics NaN)" if nf else "")
                  + (f"; not plotted (zero or constant everywhere): {', '.join(pr.skipped)}" if pr.skipped else ""))
        for c in claims:
            print(f"  [{c['verdict']}] {c['figure']}: {c['claim']}: {c['shown']} (target {c['target']})")
        names = list(dict.fromkeys(["sweep.csv"] + [f.name for f in files]))  # a one-part sweep's table is sweep.csv
        print(f"wrote {Path(args.out)}{os.sep} ({', '.join(names)})")  # Path: 'sw/' prints as sw/, not sw//
    return 0
