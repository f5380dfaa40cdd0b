"""``robofish view [ASSEMBLY] [--port 8080] [--replay run.csv]``: the live 3D viewer in the browser."""
import os
import signal
import sys
import threading
import time

from ..errors import RobofishError


def add_arguments(p):
    from .. import validate as V

    p.add_argument("assembly", nargs="?", default="robofish",
                   help="assembly YAML file or shipped name (default robofish); in replay mode it gives the geometry")
    p.add_argument("--port", type=V.integer(0, 65535), default=8080, help="HTTP port (default 8080; the next free one if taken)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1, this machine only; 0.0.0.0 to share on the network)")
    p.add_argument("--replay", metavar="RUN.csv", type=V.input_file, help="replay a CSV written by `robofish simulate` instead of simulating")
    p.add_argument("--set", nargs="*", action="extend", default=[], metavar="block.param=V", help="parameter overrides")
    p.add_argument("--cmd", nargs="*", action="extend", default=[], metavar="K=V", help="initial commands, e.g. f=1 P3=15")
    p.add_argument("--fps", type=V.in_range(1, 120), default=30.0, help="pose updates per second (default 30)")
    p.add_argument("--dt", type=V.in_range(1e-6, 0.1), default=1e-3, help="integration step [s] (default 0.001)")
    p.add_argument("--forces", action="store_true", help="start with the force arrows shown")
    p.add_argument("--axes", action="store_true", help="start with the body axes shown")
    p.add_argument("--paused", action="store_true", help="start paused")
    p.add_argument("--stats", action="store_true", help="print frame rate and CPU load every 5 s")


def run(args) -> int:
    from ..assembly import load_layout
    from ..commands import check_commands, parse_assignments
    from .app import ViewerApp

    if args.replay and not os.path.isfile(args.replay):
        raise RobofishError(f"--replay {args.replay}: no such file")
    if not 1 <= args.fps <= 120:
        raise RobofishError(f"--fps {args.fps:g}: choose 1 to 120 updates per second")
    if not 0 <= args.port <= 65535:
        raise RobofishError(f"--port {args.port}: not a TCP port")
    cmds = parse_assignments(args.cmd)
    if cmds and args.replay:
        raise RobofishError("--cmd does not apply to --replay (a replay shows recorded commands)")
    layout = load_layout(args.assembly, args.set)
    check_commands(cmds, layout.diagram.inputs)
    print("robofish view: preparing the simulation (the first run of an assembly compiles it, ~20 s)...",
          file=sys.stderr)
    app = ViewerApp(layout, host=args.host, port=args.port, replay=args.replay, fps=args.fps, dt=args.dt,
                    forces=args.forces, axes=args.axes, commands=cmds)
    if args.paused:
        app.set_playing(False)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    app.start()
    print(f"robofish view: open {app.url} in a browser (Ctrl-C to stop)", file=sys.stderr)
    try:
        cpu0, wall0, frames0 = time.process_time(), time.perf_counter(), app.frames_published
        while not stop.wait(5.0 if args.stats else 0.5):
            if args.stats:
                cpu, wall, frames = time.process_time(), time.perf_counter(), app.frames_published
                print(f"robofish view: {(frames - frames0) / (wall - wall0):.1f} frames/s, "
                      f"CPU {100 * (cpu - cpu0) / (wall - wall0):.0f} % of one core, "
                      f"{len(app.server.get_clients())} client(s), t = {app.frame.t:.1f} s", file=sys.stderr)
                cpu0, wall0, frames0 = cpu, wall, frames
    finally:
        app.stop()
    print("robofish view: stopped", file=sys.stderr)
    return 0
