"""``robofish linearize ASSEMBLY --cmd f=1 P3=15 --at 5 --out lin.json``: simulate to T with the
commands held, then write A, B, C, D there (exact derivatives of the traced graph) with the names,
units and operating point; sampled (discrete) states are held fixed at their values at T."""
from __future__ import annotations

import numpy as np

from . import validate as V


def add_arguments(p):
    p.add_argument("assembly", help="assembly YAML file or shipped name (e.g. robofish)")
    p.add_argument("--cmd", nargs="*", action="extend", default=[], metavar="K=V",
                   help="commands held from t = 0, in the inputs' units (e.g. f=1.0 P3=15)")
    p.add_argument("--at", type=V.finite, required=True, metavar="T",
                   help="time [s] to linearise at (the run is simulated from t = 0 to T first)")
    p.add_argument("--set", nargs="*", action="extend", default=[], metavar="block.param=V",
                   help='parameter values in the YAML syntax, e.g. "hydro3.S=60 cm^2" (repeatable)')
    p.add_argument("--dt", type=V.positive, default=1e-3, help="integration step to T [s] (default 0.001)")
    p.add_argument("--seed", type=V.integer(0, 2**63 - 1), default=0, help="seed of the sensors' random generators")
    p.add_argument("--out", type=V.output_file(".json", ".npz"),
                   help="write A, B, C, D, the names, units and operating point (.json or .npz)")
    p.add_argument("--quiet", action="store_true", help="no summary")


def run(args) -> int:
    from .assembly import load_layout
    from .commands import check_commands, parse_assignments
    from .io import all_or_nothing
    from .linearize import linearize

    if args.at < 0:
        raise V.UsageError(f"--at {args.at:g}: the time must be >= 0 s")
    cmds = parse_assignments(args.cmd)
    layout = load_layout(args.assembly, args.set)
    check_commands(cmds, layout.diagram.inputs)
    lin = linearize(layout, args.at, u=cmds, dt=args.dt, seed=args.seed)
    if args.out:
        with all_or_nothing():
            lin.save(args.out)
    if not args.quiet:
        ev = lin.eigenvalues()
        slowest = ev[np.argsort(-ev.real)][:6]
        print(f"{layout.diagram.name} at t = {lin.t:g} s: A {lin.A.shape[0]}x{lin.A.shape[1]}, "
              f"B {lin.B.shape[0]}x{lin.B.shape[1]}, C {lin.C.shape[0]}x{lin.C.shape[1]}, "
              f"D {lin.D.shape[0]}x{lin.D.shape[1]} ({len(lin.held)} sampled state elements held)")
        print("eigenvalues of A with the largest real parts [1/s]: "
              + ", ".join(f"{z.real:.4g}{z.imag:+.4g}j" for z in slowest))
        if args.out:
            print(f"wrote {args.out}")
    return 0
