"""``robofish scenario NAME|FILE``: one experiment of the paper's Section IV, from a YAML file.

A scenario file (``sims/scenarios/*.yaml``) holds the CPG commands (and an optional schedule), the
duration, the initial pose, the metrics to extract, the panels of the paper's figure, and the
paper's claims (values and signs) that the run is compared against::

    name: ascending
    figure: Fig. 9 (a)
    duration: 40
    commands: {f: 1.5, P1: 15, P2: 15, O1: -45, O2: -45}
    schedule: [{t: 20, O1: 0, O2: 0}]           # optional
    initial: {Z: 0.6, yaw: 0}                    # pose keys of robofish.pose (deg, m, m/s, deg/s)
    panels: [linear, attitude, xz]
    metrics: [Vx, Vz, pitch_mean]
    claims:
      - {text: "steady Vx", metric: Vx, paper: 0.122, measured: 0.133, rel_tol: 0.25}
      - {text: "pitch positive", metric: pitch_mean, above: 1.0}
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import RobofishError
from ..io import read_yaml
from .metrics import METRICS, summarize

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"
CSV_COLUMNS = ("X", "Y", "Z", "roll", "pitch", "yaw", "Vx", "Vy", "Vz", "wx", "wy", "wz",
               "zeta1", "zeta2", "zeta3")
PANELS = ("xy", "xz", "3d", "yaw", "attitude", "linear", "angular", "depth")
CLAIM_TESTS = ("paper", "above", "below", "abs_above", "abs_below")
_KEYS = {"name", "title", "figure", "description", "duration", "record_dt", "commands", "schedule",
         "initial", "panels", "metrics", "claims"}


class ScenarioError(RobofishError):
    """A scenario that does not exist or is malformed."""


@dataclass
class Scenario:
    name: str
    path: Path
    duration: float
    commands: dict
    title: str = ""
    figure: str = ""
    description: str = ""
    record_dt: float = 0.02
    schedule: list = field(default_factory=list)
    initial: dict = field(default_factory=dict)
    panels: list = field(default_factory=lambda: ["xy", "attitude", "linear", "angular"])
    metrics: list = field(default_factory=list)
    claims: list = field(default_factory=list)

    @property
    def f(self) -> float:
        return float(self.commands.get("f", 0.0))


# ------------------------------------------------------------------------------ loading
def list_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def find_scenario(name) -> Path:
    p = Path(name)
    if p.suffix in (".yaml", ".yml") or p.is_file():
        if not p.is_file():
            raise ScenarioError(f"{p}: no such scenario file")
        return p
    cand = SCENARIO_DIR / f"{name}.yaml"
    if not cand.is_file():
        raise ScenarioError(f"unknown scenario '{name}' (scenarios: {', '.join(list_scenarios())})")
    return cand


def load_scenario(name) -> Scenario:
    """Read and check a scenario; every error names the file and the key."""
    from ..pose import POSE_KEYS

    path = find_scenario(name)
    from .. import schema
    from ..validate import schedule_times

    data = read_yaml(path, ScenarioError, schema.SCENARIO, "scenario")

    def number(v, key):
        try:
            x = float(v)
        except (TypeError, ValueError):
            raise ScenarioError(f"{path}: {key} = {v!r} is not a number") from None
        if not math.isfinite(x):
            raise ScenarioError(f"{path}: {key} = {v!r} is not finite")
        return x

    def numbers(d, key):
        if d is None:
            return {}
        if not isinstance(d, dict):
            raise ScenarioError(f"{path}: '{key}' must be a mapping of NAME: value")
        return {str(k): number(v, f"{key}.{k}") for k, v in d.items()}

    duration = number(data["duration"], "duration")
    record_dt = number(data.get("record_dt", 0.02), "record_dt")
    if duration <= 0 or record_dt <= 0:
        raise ScenarioError(f"{path}: duration and record_dt must be positive")
    initial = numbers(data.get("initial"), "initial")
    bad = set(initial) - set(POSE_KEYS)
    if bad:
        raise ScenarioError(f"{path}: initial.{sorted(bad)[0]} is not a pose key (keys: {', '.join(POSE_KEYS)})")
    schedule = []
    for i, entry in enumerate(data.get("schedule") or []):
        if not isinstance(entry, dict) or "t" not in entry:
            raise ScenarioError(f"{path}: schedule entry {i + 1} needs a time 't' and commands")
        cmds = numbers({k: v for k, v in entry.items() if k != "t"}, f"schedule[{i + 1}]")
        schedule.append((number(entry["t"], f"schedule[{i + 1}].t"), cmds))
    schedule_times(schedule, duration, path, None, ScenarioError, getattr(data.get("schedule"), "lines", None))
    panels = list(data.get("panels") or Scenario.__dataclass_fields__["panels"].default_factory())
    for pn in panels:
        if pn not in PANELS:
            raise ScenarioError(f"{path}: unknown panel '{pn}' (panels: {', '.join(PANELS)})")
    metrics = list(data.get("metrics") or [])
    claims = list(data.get("claims") or [])
    for i, c in enumerate(claims):
        where = f"{path}: claims[{i + 1}]"
        if not isinstance(c, dict) or "metric" not in c or "text" not in c:
            raise ScenarioError(f"{where} needs 'text' and 'metric'")
        tests = [k for k in CLAIM_TESTS if k in c]
        if len(tests) != 1:
            raise ScenarioError(f"{where} needs exactly one of {', '.join(CLAIM_TESTS)}")
        for k in ("paper", "measured", "rel_tol", "above", "below", "abs_above", "abs_below"):
            if k in c:
                c[k] = number(c[k], f"claims[{i + 1}].{k}")
        if "paper" in c and "rel_tol" not in c:
            raise ScenarioError(f"{where}: a value claim needs rel_tol")
        if c["metric"] not in metrics:
            metrics.append(c["metric"])
    for m in metrics:
        if m not in METRICS:
            raise ScenarioError(f"{path}: unknown metric '{m}' (metrics: {', '.join(METRICS)})")
    return Scenario(name=str(data.get("name", path.stem)), path=path, duration=duration,
                    commands=numbers(data["commands"], "commands"), title=str(data.get("title", "")),
                    figure=str(data.get("figure", "")), description=str(data.get("description", "")).strip(),
                    record_dt=record_dt, schedule=schedule, initial=initial,
                    panels=panels, metrics=metrics, claims=claims)


def check_against(sc: Scenario, layout) -> None:
    """Commands and schedule against the assembly's inputs (before anything runs)."""
    from ..commands import check_commands

    check_commands(sc.commands, layout.diagram.inputs, 0.0, f"{sc.path}: commands: ")
    for t, cmds in sc.schedule:
        check_commands(cmds, layout.diagram.inputs, t, f"{sc.path}: schedule: ")
        if t > sc.duration:
            raise ScenarioError(f"{sc.path}: schedule time {t} s is after the end ({sc.duration} s)")


def pose_init(layout, pose: dict) -> dict:
    """Pose keys (m, deg, m/s, deg/s) -> {block.state: value} for run_batch's ``init``."""
    from ..pose import apply_pose, rigid_body_name
    from ..simulator import Simulator

    if not pose:
        return {}
    sim = Simulator(layout, batch=1, backend="numpy")
    apply_pose(sim, pose)
    body = rigid_body_name(layout)
    return {f"{body}.{s}": sim.state(f"{body}.{s}")[0] for s in ("position", "q", "V", "omega")}


# ------------------------------------------------------------------------------ running
@dataclass
class Run:
    scenario: Scenario
    label: str
    cols: dict            # channel -> 1-D array (member 0), with "t"
    metrics: dict
    claims: list
    wall: float
    failure: str = ""     # set when the run diverged (strict=False)
    assembly: str = ""    # the name of what ran (the label may be e.g. "printed")
    path: str = ""        # the assembly as given (a file or a shipped name), to read it again


def run_scenario(sc: Scenario, assembly="robofish", overrides=(), label=None, progress=False,
                 duration=None, strict=True) -> Run:
    """Run one scenario.  A diverging run raises SimulationError, or with ``strict=False`` comes back
    with NaN metrics, every claim not reproduced and ``failure`` saying where it diverged."""
    from ..assembly import load_layout
    from .runner import run_batch

    layout = load_layout(assembly, list(overrides))
    name = layout.diagram.name  # titles and the JSON say the assembly's name, not its file's
    check_against(sc, layout)
    t0 = time.perf_counter()
    res = run_batch(assembly, [dict(sc.commands)], duration or sc.duration, record_dt=sc.record_dt,
                    schedule=sc.schedule or None, init=pose_init(layout, sc.initial),
                    overrides=tuple(overrides), progress=progress)
    wall = time.perf_counter() - t0
    cols = res.member(0)
    if res.failures:
        if strict:
            res.raise_for_failures()
        metrics = {m: math.nan for m in (sc.metrics or METRICS)}
        return Run(sc, label or name, cols, metrics, evaluate_claims(sc.claims, metrics), wall,
                   failure=str(res.failures[0]), assembly=name, path=str(assembly))
    metrics = summarize(cols, sc.f, sc.metrics or None)
    return Run(sc, label or name, cols, metrics, evaluate_claims(sc.claims, metrics), wall,
               assembly=name, path=str(assembly))


def evaluate_claims(claims, metrics: dict) -> list[dict]:
    """Each claim with the model's value and a verdict 'reproduced' / 'not reproduced'."""
    rows = []
    for c in claims:
        v = metrics.get(c["metric"], math.nan)
        if "paper" in c:
            ok = abs(v - c["paper"]) <= c["rel_tol"] * abs(c["paper"])
            target = f"{c['paper']:g} ± {100 * c['rel_tol']:.0f} %"
        elif "above" in c:
            ok, target = v > c["above"], f"> {c['above']:g}"
        elif "below" in c:
            ok, target = v < c["below"], f"< {c['below']:g}"
        elif "abs_above" in c:
            ok, target = abs(v) > c["abs_above"], f"|x| > {c['abs_above']:g}"
        else:
            ok, target = abs(v) < c["abs_below"], f"|x| < {c['abs_below']:g}"
        ok = bool(ok) and math.isfinite(v)
        rows.append({"claim": c["text"], "metric": c["metric"], "unit": METRICS[c["metric"]][0],
                     "target": target, "measured": c.get("measured"), "model": v,
                     "verdict": "reproduced" if ok else "not reproduced"})
    return rows


# ------------------------------------------------------------------------------ figures
def scenario_figure(runs: list[Run], title: str = ""):
    """The panels of the paper's figure; several runs (e.g. printed vs calibrated) overlaid.  The
    title says the figure, the assembly (labels) and the commands and schedule."""
    from ..plots import depth_axis, figure_title, new_figure

    sc = runs[0].scenario
    n = len(sc.panels)
    ncol = 2 if n > 1 else 1
    nrow = math.ceil(n / ncol)
    fig = new_figure((5.6 * ncol, 3.9 * nrow + 0.6))
    styles = ["-", "--", ":", "-."]
    for k, pn in enumerate(sc.panels):
        ax = fig.add_subplot(nrow, ncol, k + 1, projection="3d" if pn == "3d" else None)
        for j, r in enumerate(runs):
            c, ls, lab = r.cols, styles[j % 4], r.label
            if pn == "xy":
                ax.plot(c["X"], c["Y"], ls, label=lab)
                ax.plot(c["X"][:1], c["Y"][:1], "ko", ms=4)
                ax.set(xlabel="X [m]", ylabel="Y [m] (starboard)", title="trajectory (top view, seen from above)")
                ax.axis("equal")
            elif pn == "xz":
                ax.plot(c["X"], c["Z"], ls, label=lab)
                ax.plot(c["X"][:1], c["Z"][:1], "ko", ms=4)
                ax.set(xlabel="X [m]", title="trajectory (side view, up is up)")
            elif pn == "3d":
                ax.plot(c["X"], c["Y"], c["Z"], ls, label=lab)
                ax.set(xlabel="X [m]", ylabel="Y [m]", title="3D trajectory (up is up)")
            elif pn == "depth":
                ax.plot(c["t"], c["Z"], ls, label=lab)
                ax.set(xlabel="t [s]", title="depth (up is up)")
            elif pn == "yaw":
                ax.plot(c["t"], c["yaw"], ls, label=lab)
                ax.set(xlabel="t [s]", ylabel="yaw [deg]", title="yaw angle (inertial)")
            else:
                keys = {"attitude": ("roll", "pitch", "yaw"), "linear": ("Vx", "Vy", "Vz"),
                        "angular": ("wx", "wy", "wz")}[pn]
                for i, key in enumerate(keys):
                    ax.plot(c["t"], c[key], ls, color=f"C{i}", label=f"{key} ({lab})" if len(runs) > 1 else key)
                ax.set(xlabel="t [s]", title={"attitude": "attitude (pitch + nose up)", "linear": "linear velocity (body)",
                                              "angular": "angular velocity (body)"}[pn],
                       ylabel={"attitude": "[deg]", "linear": "[m/s]", "angular": "[deg/s]"}[pn])
        if pn == "xy":
            ax.invert_yaxis()  # seen from above, starboard (+Y) is down the page
        elif pn in ("xz", "depth"):
            depth_axis(ax)
        elif pn == "3d":
            depth_axis(ax, "z")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    what = f"{sc.figure}: {sc.title}" if sc.figure or sc.title else sc.name
    heads = ", ".join(dict.fromkeys(r.label if r.label in (r.assembly, "") else f"{r.assembly or '?'} ({r.label})"
                                    for r in runs))
    fig.suptitle(title or figure_title(heads, sc.commands, _inputs_of(runs[0].path or runs[0].assembly), sc.schedule, what, 95),
                 fontsize=10)
    return fig


def _inputs_of(assembly) -> dict:
    """The system inputs (units) of an assembly, for titles; {} if it cannot be read here."""
    from ..assembly import load_assembly

    try:
        return load_assembly(assembly).inputs if assembly else {}
    except RobofishError:
        return {}


def plot_scenario(runs: list[Run], path, title: str = "") -> None:
    from ..plots import save_figure

    save_figure(scenario_figure(runs, title), path)


def write_run(run: Run, out_dir: Path) -> list[Path]:
    """CSV, figure and metrics JSON of one run into ``out_dir`` (each file written atomically)."""
    from ..io import atomic_path, write_csv

    name = run.scenario.name
    csv_path, png_path, json_path = (out_dir / f"{name}{ext}" for ext in (".csv", ".png", ".json"))
    cols = {"t": run.cols["t"]}
    cols.update({k: run.cols[k] for k in CSV_COLUMNS if k in run.cols})
    write_csv(csv_path, cols)
    plot_scenario([run], png_path)
    with atomic_path(json_path) as tmp:
        tmp.write_text(json.dumps({"scenario": name, "assembly": run.label, "commands": run.scenario.commands,
                                   "metrics": run.metrics, "claims": run.claims}, indent=2,
                                  default=float) + "\n", encoding="utf-8")
    return [csv_path, png_path, json_path]


# ------------------------------------------------------------------------------ CLI
def add_arguments(p):
    from .. import validate as V

    p.add_argument("scenario", nargs="?", help=f"scenario name or YAML file (shipped: {', '.join(list_scenarios())})")
    p.add_argument("--assembly", default="robofish", help="assembly YAML or shipped name (default robofish)")
    p.add_argument("--set", nargs="*", action="extend", default=[], metavar="block.param=V", help="parameter overrides")
    p.add_argument("--duration", type=V.positive, help="override the scenario's duration [s]")
    p.add_argument("--out", default="scenario-out", type=V.output_dir, help="output directory (default scenario-out)")
    p.add_argument("--list", action="store_true", help="list the shipped scenarios and exit")
    p.add_argument("--quiet", action="store_true", help="no progress or summary")


def run(args) -> int:
    if args.list or not args.scenario:
        for name in list_scenarios():
            sc = load_scenario(name)
            print(f"{name:12s} {sc.figure:14s} {sc.title}")
        return 0
    from ..io import all_or_nothing
    from ..validate import run_times, schedule_times

    sc = load_scenario(args.scenario)
    out = Path(args.out)
    if args.duration is not None:
        schedule_times(sc.schedule, args.duration, f"{sc.path} (with --duration {args.duration:g})", None, ScenarioError)
    run_times(args.duration or sc.duration, 1e-3, sc.record_dt,
              names=("--duration" if args.duration else f"{sc.path}: duration", "dt", "record_dt"))
    r = run_scenario(sc, args.assembly, args.set, progress=not args.quiet, duration=args.duration)
    with all_or_nothing():  # CSV, figure and JSON replace the old ones together, or none does
        out.mkdir(parents=True, exist_ok=True)
        files = write_run(r, out)
    if not args.quiet:
        print(f"{sc.name} ({sc.figure}): {args.duration or sc.duration:g} s simulated in {r.wall:.2f} s wall")
        for k, v in r.metrics.items():
            print(f"  {k:12s} {v:12.5g} {METRICS[k][0]:6s} {METRICS[k][1]}")
        for c in r.claims:
            print(f"  [{c['verdict']}] {c['claim']}: model {c['model']:.4g} {c['unit']}, target {c['target']}")
        print("wrote " + ", ".join(str(f) for f in files))
    return 0
