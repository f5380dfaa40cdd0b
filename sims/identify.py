"""Parameter identification (paper Section IV-A): fit a parameter group to motion data.

    robofish identify --group caudal --run fwd.csv f=1 P3=15 --method both --out fit.json --plot fit.png
    robofish identify --manifest runs.yaml --params hull.C_w[2] hull.C_v[2] --bounds hull.C_w[2]=0:0.5

Data are CSVs as ``robofish simulate`` writes them (a ``t`` column plus any subset of its channels),
one per run, each with the commands that produced it; or, for calibration against numbers stated in
a paper, a run with ``targets`` (a channel's mean over a time window, or with ``kind: rate`` its
change per second, e.g. Z -> climb rate) instead of a CSV.  Residuals are
(model - data) / sigma with sigma the sensor accuracy of each channel, so the cost is a chi-square and
the parameter covariance is cov = s² (JᵀJ)⁻¹ with s² = cost / (m - p).

Methods: least squares (``scipy.optimize.least_squares``, trust-region reflective, bounded) with the
exact Jacobian from forward sensitivities integrated in C (``gradient``, the default where they can
be generated), the same with a batched finite-difference Jacobian (``lsq``), the paper's
exhaustive grid (every combination, batched; step 0.1 for fin coefficients and 0.05 for moment
coefficients as in the paper, or coarser), and ``both`` (the grid refined by ``lsq``).  Every fit
reports standard errors, correlations and the parameters the data do not determine.

This module is the command line and the public names; the parts live beside it, one idea each:
``identify_params`` (what is fitted: groups, Table II bounds), ``identify_data`` (CSV runs, manifests,
targets), ``identify_problem`` (the residuals), ``identify_methods`` (grid, least squares, covariance),
``identify_gradient`` (residuals with their exact Jacobian, the gradient fit), ``identify_stats``
(standard errors, identifiability), ``identify_report`` (the JSON, the table, the figure) and
``identify_bench`` (gradient against lsq).
"""
from __future__ import annotations

import json
from pathlib import Path

from .identify_data import (ANGLES, SIGMA, Run, check_schedule, data_record_dt,  # noqa: F401
                            load_csv_run, load_manifest, parse_run_args)
from .identify_methods import (check_grid_size, default_method, grid_search,  # noqa: F401
                               identify, least_squares_fit, uncertainty)
from .identify_params import (GROUPS, PAPER_STEP, TABLE_II, FitParam,  # noqa: F401
                                           IdentifyError, parse_params, parse_ranges, parse_steps)
from .identify_problem import Problem  # noqa: F401
from .identify_report import format_report, plot_fit, report_dict  # noqa: F401


def add_arguments(p):
    from .. import validate as V

    p.add_argument("--assembly", default="robofish", help="assembly YAML or shipped name (default robofish)")
    p.add_argument("--run", nargs="+", action="append", metavar="ARG",
                   help="a data CSV and its commands, e.g. --run fwd.csv f=1 P3=15 (repeatable)")
    p.add_argument("--manifest", metavar="FILE.yaml", type=V.input_file, help="runs (csv + commands, or stated targets)")
    p.add_argument("--group", choices=sorted(GROUPS), help="one of the paper's five parameter groups")
    p.add_argument("--params", nargs="+", default=[], metavar="KEY",
                   help="parameters to fit: block.param, block.param[i], tied with '+'")
    p.add_argument("--bounds", nargs="+", default=[], metavar="NAME=LO:HI", help="override Table II bounds")
    p.add_argument("--channels", nargs="+", metavar="NAME", help="CSV columns to fit (default: all known)")
    p.add_argument("--sigma", nargs="+", default=[], metavar="NAME=S", help="channel accuracies (residual scale)")
    p.add_argument("--method", choices=("gradient", "lsq", "grid", "both"), default="auto",
                   help="gradient (least squares with exact forward sensitivities in C; the default where "
                   "they can be generated), lsq (least squares, finite-difference Jacobian), grid (the "
                   "paper's exhaustive search) or both (grid, then lsq)")
    p.add_argument("--grid-step", nargs="+", default=[], metavar="STEP",
                   help="grid step for all parameters, or NAME=STEP (default: the paper's 0.1 / 0.05)")
    p.add_argument("--max-grid", type=V.integer(1, 10**7), default=20000, help="refuse grids larger than this (default 20000)")
    p.add_argument("--starts", type=V.integer(1, 1000), default=None,
                   help="least-squares starts (default 3; 1 with --method gradient)")
    p.add_argument("--explore", type=V.integer(0, 100_000), default=0, metavar="K",
                   help="pick the random starts as the best of K random points (one batch)")
    p.add_argument("--seed", type=V.integer(0, 2**63 - 1), default=0, help="seed of the random starts")
    p.add_argument("--set", nargs="*", action="extend", default=[], metavar="block.param=V", help="fixed parameter overrides")
    p.add_argument("--dt", type=V.positive, default=1e-3)
    p.add_argument("--record-dt", type=V.positive, default=None,
                   help="model sampling before interpolation [s] (default: the data's own sampling where "
                   "it lies on the --dt grid, else 0.02)")
    p.add_argument("--out", metavar="FIT.json", type=V.output_file(), help="write the fit as JSON")
    p.add_argument("--plot", metavar="FIT.png", type=V.figure_file, help="plot data vs model at the start and at the fit")
    p.add_argument("--scheduler", help="run the batches on dask: 'local' (a LocalCluster here) or tcp://host:port "
                   "(default: in-process, both cores)")
    p.add_argument("--quiet", action="store_true")


def run(args) -> int:
    from ..commands import parse_assignments
    from .runner import cached_layout
    from ..io import all_or_nothing, atomic_path
    from ..validate import UsageError, finite_values, run_times

    if args.out and args.plot and Path(args.out).resolve() == Path(args.plot).resolve():
        raise UsageError(f"--plot {args.plot} is the same file as --out")
    if bool(args.group) == bool(args.params):
        raise IdentifyError("give exactly one of --group (pectoral, caudal, roll, pitch, yaw) or --params")
    layout = cached_layout(args.assembly, args.set)  # the one Problem and every batch use
    runs = parse_run_args(args.run, layout, args.channels)
    if args.manifest:
        runs += load_manifest(args.manifest, layout)
    default_step, steps = parse_steps(args.grid_step)
    params = parse_params(GROUPS[args.group] if args.group else args.params, layout,
                          parse_ranges(args.bounds), steps, default_step)
    if not runs:
        raise UsageError("no data: give --run DATA.csv NAME=VALUE ... or --manifest FILE.yaml")
    if args.method in ("grid", "both"):
        check_grid_size(params, args.max_grid)
    sigma = parse_assignments(args.sigma, "--sigma")
    finite_values(sigma, "--sigma")
    for k, v in sigma.items():
        if not v > 0:
            raise UsageError(f"--sigma {k}={v:g}: an accuracy must be > 0")
    if args.record_dt is None:  # the model sampled where the data are: no interpolation error
        args.record_dt = data_record_dt(runs, args.dt)
    for run_ in runs:
        check_schedule(run_.schedule, run_.duration, f"run {run_.name}")
        run_times(run_.duration, args.dt, args.record_dt, names=(f"run {run_.name}'s duration", "--dt", "--record-dt"))
    problem = Problem(args.assembly, runs, params, overrides=args.set, dt=args.dt, record_dt=args.record_dt,
                      sigma=sigma, scheduler=args.scheduler)
    method = default_method(problem) if args.method == "auto" else args.method
    starts = args.starts if args.starts is not None else 1 if method == "gradient" else 3
    report = identify(problem, method, starts, args.seed, args.max_grid, progress=not args.quiet,
                      explore=args.explore)
    with all_or_nothing():  # the JSON and the plot replace the old ones together, or neither does
        if args.out:
            with atomic_path(args.out) as tmp:
                tmp.write_text(json.dumps(report, indent=1), encoding="utf-8")
        if args.plot:
            plot_fit(problem, report, args.plot)
    if not args.quiet:
        print(format_report(report))
        for path in (args.out, args.plot):
            if path:
                print(f"wrote {path}")
    return 0
