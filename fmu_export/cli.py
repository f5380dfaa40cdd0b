"""``robofish export-fmu ASSEMBLY -o Fish.fmu``: an FMI co-simulation (or Model Exchange) FMU of any assembly.

    robofish export-fmu robofish --native -o Fish.fmu [--fmi 2|3]   # C, no Python in the host
    robofish export-fmu robofish --native --kind me -o Fish.fmu     # Model Exchange (the host integrates)
    robofish export-fmu robofish -o Fish.fmu [--fmi 2|3] [--name Fish] [--set hydro3.S=0.01]
    robofish export-fmu robofish --crosscheck xcheck/      # FMU + _in.csv, _ref.csv, _ref.opt
    robofish export-fmu --verify xcheck/                    # fmpy re-simulates and compares
    robofish export-fmu robofish-depth-hold --block depth -o Depth.fmu   # one block as its own FMU
"""
from __future__ import annotations

import re
import time
from pathlib import Path

from ..errors import RobofishError
from ..simulator import BACKENDS


def add_arguments(p):
    from .. import validate as V

    p.add_argument("assembly", nargs="?", help="assembly YAML file or shipped name (e.g. robofish)")
    p.add_argument("-o", "--out", metavar="FILE.fmu", type=V.output_file(".fmu"), help="FMU to write")
    p.add_argument("--native", action="store_true",
                   help="a native FMU: the diagram compiled to C (runs in any FMI host, no Python needed)")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=2, help="FMI version (2: default; 3)")
    p.add_argument("--kind", choices=("me", "cs", "both"), default="cs",
                   help="with --native: cs (co-simulation, default), me (Model Exchange: the host integrates the "
                        "continuous states; sampled blocks are time events) or both (one FMU with both interfaces)")
    p.add_argument("--name", help="model identifier (a C identifier; default from the assembly name)")
    p.add_argument("--set", nargs="*", action="extend", default=[], metavar="block.param=V", help="parameter values baked in as start values")
    p.add_argument("--backend", choices=BACKENDS, default=None,
                   help="the Python-backed FMU's simulator (not with --native): auto (default: C where the host has a C compiler, "
                        "else numba, else numpy, as everywhere), c, simd, numba (compiled) or numpy (no compile, ~5 s wall per simulated second)")
    p.add_argument("--dt", type=V.positive, default=1e-3, help="default internal step [s] (an FMU parameter, default 0.001)")
    p.add_argument("--stop-time", type=V.positive, default=10.0, help="DefaultExperiment stop time [s] (default 10)")
    p.add_argument("--step-size", type=V.positive, default=0.01, help="DefaultExperiment communication step [s] (default 0.01)")
    p.add_argument("--crosscheck", metavar="DIR", type=V.output_dir, help="write DIR/<Name>.fmu with a cross-check input, reference and options")
    p.add_argument("--verify", metavar="DIR", help="verify a cross-check bundle with fmpy (no export)")
    p.add_argument("--block", metavar="NAME", help="export only this block (its own ports, parameters and states; "
                                                   "a sampled block's FMU steps at its sample period)")


def run(args) -> int:
    from .builder import build_fmu, model_identifier
    from . import crosscheck

    from ..validate import UsageError, run_times

    if args.verify and (args.assembly or args.out or args.crosscheck):
        raise UsageError("--verify checks an existing bundle: give it alone (no ASSEMBLY, -o or --crosscheck)")
    if args.verify:
        t0 = time.perf_counter()
        report = crosscheck.verify(args.verify)
        worst = max(report.items(), key=lambda kv: kv[1][1])
        print(f"{args.verify}: all {len(report)} signals inside fmpy's reference band "
              f"(largest |FMU - reference| = {worst[1][1]:.3g} in {worst[0]}; {time.perf_counter() - t0:.1f} s)")
        return 0
    if not args.assembly:
        raise RobofishError("export-fmu: give an ASSEMBLY (or --verify DIR)")
    if args.step_size > args.stop_time:
        raise UsageError(f"--step-size {args.step_size:g} s is longer than --stop-time {args.stop_time:g} s")
    if args.dt > args.step_size:
        raise UsageError(f"--dt {args.dt:g} s is longer than the communication step --step-size {args.step_size:g} s")
    run_times(args.stop_time, args.dt, names=("--stop-time", "--dt", ""))
    if args.name is not None and not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", args.name):
        raise UsageError(f"--name {args.name!r}: a model identifier is a C identifier (letters, digits, _)")
    if not args.out and not args.crosscheck:
        raise RobofishError("export-fmu: give -o FILE.fmu or --crosscheck DIR")
    if args.kind != "cs" and not args.native:
        raise UsageError(f"--kind {args.kind} needs --native: the Python-backed FMU (pythonfmu) is co-simulation only")
    if args.kind != "cs" and args.crosscheck:
        raise UsageError(f"--kind {args.kind}: --crosscheck bundles are made for co-simulation FMUs (drop --kind or --crosscheck)")
    if args.native and args.backend is not None:
        raise UsageError(f"--backend {args.backend} does not apply to --native (a native FMU is the diagram in C; "
                         f"--backend chooses the Python-backed FMU's simulator): drop one of them")
    args.backend = args.backend or "auto"
    from ..assembly import load_layout

    layout = load_layout(args.assembly, args.set)
    if args.block:
        return _export_block(args, layout)
    name = args.name or model_identifier(layout.diagram.name)
    out = Path(args.out) if args.out else Path(args.crosscheck) / f"{name}.fmu"
    if args.crosscheck:
        if args.fmi != 2:
            raise RobofishError("--crosscheck: bundles are made for FMI 2 FMUs")
        Path(args.crosscheck).mkdir(parents=True, exist_ok=True)
        if out.parent.resolve() != Path(args.crosscheck).resolve() or out.stem != name:
            raise RobofishError(f"--crosscheck: the FMU goes to {Path(args.crosscheck) / (name + '.fmu')}; drop -o")
    t0 = time.perf_counter()
    if args.native:
        from .native.builder import build_native_fmu

        build_native_fmu(layout, out, fmi=args.fmi, name=name, dt=args.dt, stop_time=args.stop_time,
                         step_size=args.step_size, kind=args.kind)
        kind = "native C"
    else:
        build_fmu(args.assembly, out, fmi=args.fmi, name=name, overrides=args.set, backend=args.backend,
                  dt=args.dt, stop_time=args.stop_time, step_size=args.step_size)
        kind = f"Python, backend {args.backend}"
    face = {"cs": "co-simulation", "me": "Model Exchange", "both": "Model Exchange and co-simulation"}[args.kind]
    print(f"wrote {out} (FMI {args.fmi}.0 {face}, model {name}, {kind}; {out.stat().st_size / 1024:.0f} KB, "
          f"{time.perf_counter() - t0:.1f} s)")
    if args.crosscheck:
        info = crosscheck.write_bundle(out, Path(args.crosscheck), layout, stop_time=args.stop_time,
                                       step_size=args.step_size, dt=args.dt)
        print(f"wrote {name}_in.csv ({len(info['inputs'])} inputs), {name}_ref.csv ({len(info['outputs'])} signals), "
              f"{name}_ref.opt in {args.crosscheck}; verify with: robofish export-fmu --verify {args.crosscheck}")
    return 0


def _export_block(args, layout) -> int:
    from .block_export import export_block

    if not args.out or args.crosscheck:
        raise RobofishError("export-fmu --block: give -o FILE.fmu (no --crosscheck)")
    if args.kind != "cs":
        raise RobofishError(f"export-fmu --block {args.block} --kind {args.kind}: a block's own FMU is co-simulation only "
                            "(it steps at its sample period); drop --kind")
    t0 = time.perf_counter()
    out = export_block(args.assembly, args.block, args.out, fmi=args.fmi, name=args.name, overrides=args.set,
                       backend=args.backend, dt=args.dt, stop_time=args.stop_time, layout=layout, native=args.native)
    b = layout.blocks[args.block]
    print(f"wrote {out} (block {args.block} ({type(b).__name__}) as {'native C ' if args.native else ''}FMI {args.fmi}.0 co-simulation"
          + (f", steps at its sample period {b.sample[0]:g} s" if b.sample else "")
          + f"; {time.perf_counter() - t0:.1f} s)")
    return 0
