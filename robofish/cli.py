"""``robofish`` command line.  Each subcommand lives in its own module exposing
``add_arguments(parser)`` and ``run(args) -> int``; modules are imported only when used."""
from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings

from .errors import RobofishError
from .validate import Parser

DESCRIPTION = ("robofish simulates a fin-actuated robotic fish in 3D (the paper's model as composable "
               "blocks) and exports it as FMI co-simulation units; each command below has its own --help.")

#: name -> (module relative to this package, one-line help)
SUBCOMMANDS = {
    "simulate": (".cli_simulate", "simulate an assembly and write a CSV (and a plot)"),
    "graph": (".cli_graph", "print the blocks, connections and evaluation order"),
    "params": (".cli_params", "list every parameter: value, unit, bounds, where it was set"),
    "scenario": (".sims.scenarios", "run one of the paper's experiments (Section IV)"),
    "sweep": (".sims.sweep", "sweep commands or parameters over a grid, as one batch"),
    "identify": (".sims.identify", "fit model parameters to motion data (CSV)"),
    "report": (".sims.report", "rerun the paper's experiments and write report/index.html"),
    "linearize": (".cli_linearize", "linearise about a run at time T: A, B, C, D from exact derivatives"),
    "bench": (".sims.bench", "benchmark robofish against a plain numpy implementation"),
    "export-fmu": (".fmu_export.cli", "export an assembly as an FMI co-simulation FMU"),
    "export-ssp": (".fmu_export.ssp", "export an assembly as an SSP system of FMUs (ecos, fmpy)"),
    "view": (".web_viewer.cli", "live 3D viewer in the browser (viser)"),
}


def _load(spec: str):
    mod, _, attr = spec.partition(":")
    m = importlib.import_module(mod, __package__)
    return getattr(m, attr) if attr else m


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("robofish")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "(not installed)"


class _Version(argparse.Action):
    """--version, looked up only when asked (importlib.metadata costs ~50 ms, a third of --help)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help="show program's version number and exit"):
        super().__init__(option_strings, dest, nargs=0, default=default, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"robofish {_version()}")
        parser.exit()


def build_parser(argv=None) -> Parser:
    parser = Parser(prog="robofish", description=DESCRIPTION)
    parser.add_argument("--version", action=_Version)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = None
    if argv:
        wanted = next((a for a in argv if not a.startswith("-")), None)
    for name, (spec, help_) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        if name == wanted:  # import only the module that will run
            try:
                mod = _load(spec)
            except ImportError as e:
                raise RobofishError(f"'robofish {name}' needs an optional part that is not installed: {e}") from None
            mod.add_arguments(p)
            p.set_defaults(_run=mod.run)
    return parser


def main(argv=None) -> int:
    # robofish does no large linear algebra, and OpenBLAS's thread pool spins ~0.1 s of another core
    # after numpy is imported: one thread unless the user asked for more
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    with warnings.catch_warnings():
        warnings.showwarning = _warning_line
        return _guarded(argv)


def _warning_line(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning as one line, like the errors (not Python's file, line number and source)."""
    print(f"robofish: warning: {message}", file=sys.stderr if file is None else file)


def _guarded(argv) -> int:
    try:
        rc = _main(sys.argv[1:] if argv is None else list(argv))
        sys.stdout.flush()  # a closed pipe shows here, inside the handler, not at interpreter exit
        return rc
    except SystemExit as e:  # --help, --version and usage errors print and exit through argparse
        try:
            sys.stdout.flush()
        except BrokenPipeError:
            _silence_stdout()
        raise e
    except BrokenPipeError:  # the reader left (`robofish params robofish | head`): stop quietly
        _silence_stdout()
        return 141  # 128 + SIGPIPE, what a shell tool killed by the closed pipe reports


def _main(argv: list) -> int:
    try:
        parser = build_parser(argv)
        args = parser.parse_args(argv)
        if not getattr(args, "_run", None):
            parser.print_help()
            return 0 if not argv else 2
        return int(args._run(args) or 0)
    except RobofishError as e:
        print(f"robofish: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("robofish: interrupted", file=sys.stderr)
        return 130


def _silence_stdout() -> None:
    """Point stdout at /dev/null so that Python's final flush does not raise again."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # stdout is not a real file (e.g. captured in a test)
        pass


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
