"""``robofish simulate ASSEMBLY --out run.csv``: one run, written as CSV (and optionally a plot)."""
import sys
import time
from pathlib import Path

from .assembly import load_layout
from .commands import check_commands, load_schedule, parse_assignments
from .errors import SimulationError
from .io import write_csv
from .plots import plot_run
from .kernel_rules import check_kernel_rules
from .pose import apply_pose
from . import backends
from .simulator import INTEGRATORS, Simulator
from . import validate as V

from .run_csv import CSV_COLUMNS, run_columns  # noqa: F401  (the CSV lives below the CLI)
PLOT_CHANNELS = CSV_COLUMNS[:12]


#: what a backend builds before its first step (numpy builds nothing)
BUILDS = {"numba": "compiling the diagram with numba, or loading it from the cache (compiled once)",
          "c": "building the C model, or loading it from the cache (built once)",
          "simd": "building the vector C model, or loading it from the cache (built once)"}


def build_simulator(layout, *, announce: bool, **kw):
    """A Simulator whose backend has built its code before the run (numba compiles on the first call:
    one step, then a reset), so that a run's progress and wall time are the simulation's alone.
    ``announce``: say so on stderr when the build takes more than half a second.  Returns
    (simulator, build seconds, what was built or None)."""
    import threading

    t0 = time.perf_counter()
    label = BUILDS.get(backends.resolve(kw.get("backend", "auto"), kw.get("batch", 1)))
    note = threading.Timer(0.5, lambda: print(f"{label} ...", file=sys.stderr, flush=True))
    if announce and label:
        note.start()
    try:
        sim = Simulator(layout, **kw)
        if sim.backend == "numba":
            sim.simulate(sim.dt, record_dt=sim.dt)
            sim.reset()
    finally:
        note.cancel()
    return sim, time.perf_counter() - t0, label


def add_arguments(p):
    p.add_argument("assembly", help="assembly YAML file or shipped name (e.g. robofish)")
    p.add_argument("--cmd", nargs="*", action="extend", default=[], metavar="K=V",
                   help="commands: f [Hz], P1 P2 P3 O1 O2 O3 [deg] (e.g. f=1.0 P3=15)")
    p.add_argument("--schedule", metavar="FILE.yaml", type=V.input_file, help="commands over time: a list of {t: s, K: V, ...}")
    p.add_argument("--duration", type=V.positive, default=20.0, help="simulated time [s] (default 20)")
    p.add_argument("--dt", type=V.positive, default=1e-3, help="integration step [s] (default 0.001)")
    p.add_argument("--record-dt", type=V.positive, default=0.01, help="CSV row interval [s] (default 0.01)")
    p.add_argument("--integrator", choices=INTEGRATORS, default="rk4")
    p.add_argument("--backend", choices=backends.NAMES, type=backends.canonical, default="auto", help=backends.HELP)
    p.add_argument("--set", nargs="*", action="extend", default=[], metavar="block.param=V",
                   help='parameter values in the YAML syntax, e.g. "hydro3.S=60 cm^2" "body.mass[0]=3" (repeatable)')
    p.add_argument("--init", nargs="*", action="extend", default=[], metavar="K=V",
                   help="initial pose: X Y Z [m], roll pitch yaw [deg], Vx Vy Vz [m/s], wx wy wz [deg/s]")
    p.add_argument("--seed", type=V.integer(0, 2**63 - 1), default=0, help="seed of the sensors' random generators")
    p.add_argument("--out", required=True, type=V.output_file(), help="CSV file to write")
    p.add_argument("--plot", metavar="FILE.png", type=V.figure_file, help="also plot trajectory, attitude and speeds")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")


def run(args) -> int:
    from .io import all_or_nothing

    V.run_times(args.duration, args.dt, args.record_dt)
    if args.plot and Path(args.plot).resolve() == Path(args.out).resolve():
        raise V.UsageError(f"--plot {args.plot} is the same file as --out")
    cmds = parse_assignments(args.cmd)
    init = parse_assignments(args.init, "--init")
    V.finite_values(init, "--init")
    layout = load_layout(args.assembly, args.set)
    check_kernel_rules(layout)  # the rules every backend needs, named before anything else is checked
    check_commands(cmds, layout.diagram.inputs)
    from .plots import fish_prefixes, plot_school
    school = fish_prefixes(layout.channels) if args.plot else []   # several fish: overlaid
    missing = [c for c in PLOT_CHANNELS if c not in layout.channels] if args.plot and not school else []
    if missing:
        raise V.UsageError(f"--plot: assembly {layout.diagram.name} has no output channel '{missing[0]}' to plot")
    schedule = load_schedule(args.schedule, layout.diagram.inputs, args.duration, args.dt) if args.schedule else []
    V.commands_vs_schedule(cmds, schedule)
    progress = not args.quiet and (sys.stderr.isatty() or args.duration >= 30)
    sim, build, built = build_simulator(layout, announce=progress, dt=args.dt, integrator=args.integrator,
                                 backend=args.backend, seed=args.seed)
    apply_pose(sim, init)
    sim.set_inputs(**cmds)
    t0 = time.perf_counter()
    result = sim.simulate(args.duration, record_dt=args.record_dt, schedule=schedule, progress=progress)
    wall = time.perf_counter() - t0
    stopped = result.failures[0] if result.failures and result.failures[0].reason else None
    if not stopped:
        result.raise_for_failures()
    else:  # a requested stop: the rows up to it are written like a finished run's, then it ends like a divergence
        keep = result.t <= stopped.time + 1e-9
        write_csv(args.out, {k: v[keep] for k, v in run_columns(result).items()})
        raise SimulationError(f"{stopped}; wrote {args.out} up to t = {stopped.time:g} s"
                              + (" (no plot)" if args.plot else ""), time=stopped.time, block=stopped.block)
    with all_or_nothing():  # the CSV and the plot replace the old ones together, or neither does
        write_csv(args.out, run_columns(result))
        if args.plot:
            if school:
                plot_school(result, args.plot, school, f"{layout.diagram.name}: {len(school)} fish")
            else:
                plot_run(result, args.plot, layout=layout, assembly=layout.diagram.name, commands=cmds,
                         schedule=schedule)
    if not args.quiet:
        r = result.member(0)
        n = max(1, len(r["t"]) // 4)
        if {"X", "Y", "Z", "Vx"} <= set(result.names):
            final = (f"final X={r['X'][-1]:.3f} Y={r['Y'][-1]:.3f} Z={r['Z'][-1]:.3f} m, "
                     f"mean Vx over the last quarter {r['Vx'][-n:].mean():.4f} m/s")
        else:  # a diagram of one's own, without the fish's channels
            final = "final " + " ".join(f"{k}={v[-1]:.4g}" for k, v in list(r.items())[1:6])
        built = f" (+ {build:.1f} s {built.split(' (')[0]})" if built and build >= 0.5 else ""
        took = f"{wall * 1e3:.1f} ms" if wall < 0.1 else f"{wall:.2f} s"  # a short run on C takes a millisecond
        print(f"{layout.diagram.name}: {args.duration:g} s simulated in {took} wall{built}; {final}")
        print(f"wrote {args.out}" + (f" and {args.plot}" if args.plot else ""))
    return 0
