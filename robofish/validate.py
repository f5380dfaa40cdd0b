"""Checks of command-line input, run before any work: argparse ``type=`` callables for numbers and
output paths, the run-time rules (duration, dt, record interval, schedule times), and a parser whose
errors are one line (``robofish: error: ...``, exit status 2) and that refuses a repeated option."""
from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

from .errors import RobofishError

#: longest run the CLI accepts, in integration steps and in recorded rows (guards against typos like 1e9)
MAX_STEPS = 10**9
MAX_ROWS = 5 * 10**7
#: shortest integration step [s]: the model is converged at 1 ms, so a step below 1 µs is a typo
MIN_DT = 1e-6


class UsageError(RobofishError):
    """A command line that does not parse or breaks a rule between options."""


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (raised as :class:`UsageError`) and no silently repeated options."""

    def error(self, message):
        arg, sep, rest = message.partition(": ")
        if arg.startswith("argument ") and sep:  # "argument --dt: 0 must be > 0" -> "--dt 0 must be > 0"
            raise UsageError(f"{arg.removeprefix('argument ')} {rest}")
        raise UsageError(f"{self.prog.removeprefix('robofish ')}: {message}")

    def parse_known_args(self, args=None, namespace=None):
        if args is not None:
            self._refuse_repeats(list(args))
        return super().parse_known_args(args, namespace)

    def _refuse_repeats(self, args):
        """A single-valued option given twice would silently keep the last value: refuse it."""
        single = {}
        for a in self._actions:
            if isinstance(a, argparse._StoreAction) and a.nargs in (None, "?"):
                for s in a.option_strings:
                    single[s] = a
        seen = {}
        for i, tok in enumerate(args):
            if tok == "--":
                break
            opt, eq, _ = tok.partition("=") if tok.startswith("--") else (tok, "", "")
            action = single.get(opt)
            if action is None:
                continue
            given = tok if eq or i + 1 >= len(args) else f"{tok} {args[i + 1]}"
            if action in seen:
                self.error(f"option {'/'.join(action.option_strings)} is given twice ({seen[action]}, {given}); "
                           "give it once")
            seen[action] = given


# ------------------------------------------------------------------------------ numbers
def _number(text) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None


def finite(text) -> float:
    x = _number(text)
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"{text} is not a finite number")
    return x


def positive(text) -> float:
    """A finite number > 0 (seconds, rates)."""
    x = finite(text)
    if not x > 0:
        raise argparse.ArgumentTypeError(f"{text} must be > 0")
    return x


positive_seconds = positive


def in_range(lo, hi):
    """A finite number in [lo, hi]."""
    def check(text) -> float:
        x = finite(text)
        if not lo <= x <= hi:
            raise argparse.ArgumentTypeError(f"{text} is outside [{lo:g}, {hi:g}]")
        return x
    check.__name__ = f"number in [{lo:g}, {hi:g}]"
    return check


def integer(lo=None, hi=None):
    """An integer in [lo, hi] (either bound optional)."""
    def check(text) -> int:
        try:
            x = int(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"'{text}' is not an integer") from None
        if (lo is not None and x < lo) or (hi is not None and x > hi):
            rng = f"in [{lo}, {hi}]" if lo is not None and hi is not None else (f">= {lo}" if lo is not None else f"<= {hi}")
            raise argparse.ArgumentTypeError(f"{text} must be {rng}")
        return x
    check.__name__ = "integer"
    return check


# ------------------------------------------------------------------------------ paths
def _writable_target(text: str) -> Path:
    from .io import check_writable
    if not str(text).strip():
        raise argparse.ArgumentTypeError("an empty file name")
    try:
        check_writable(text)
    except RobofishError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return Path(text)


def output_file(*suffixes):
    """A file that can be written (its folder exists and is writable), with one of ``suffixes``."""
    def check(text) -> str:
        if suffixes and Path(text).suffix.lower() not in suffixes:
            raise argparse.ArgumentTypeError(f"{text}: the file name must end in {' or '.join(suffixes)}")
        _writable_target(text)
        return text
    check.__name__ = "output file"
    return check


def figure_formats() -> set:
    """File formats matplotlib writes without extra programs (pgf needs LaTeX)."""
    from matplotlib.backend_bases import FigureCanvasBase
    return set(FigureCanvasBase.get_supported_filetypes()) - {"pgf"}


def figure_file(text) -> str:
    """A figure path whose suffix is a format matplotlib writes, in a writable folder."""
    fmt = Path(text).suffix.lower().lstrip(".")
    formats = figure_formats()
    if fmt not in formats:
        raise argparse.ArgumentTypeError(f"{text}: '{Path(text).suffix or '(no suffix)'}' is not a figure format "
                                         f"(formats: {', '.join(sorted(formats))})")
    _writable_target(text)
    return text


figure_file.__name__ = "figure file"


def output_dir(text) -> str:
    """A folder that exists or can be created (its parent exists and is writable), and is not a file."""
    p = Path(text)
    if not str(text).strip():
        raise argparse.ArgumentTypeError("an empty folder name")
    if p.exists() and not p.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: exists and is not a folder")
    parent = p if p.is_dir() else (p.parent if str(p.parent) else Path("."))
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: folder '{parent}' does not exist")
    if not os.access(parent, os.W_OK):
        raise argparse.ArgumentTypeError(f"{text}: cannot write (permission denied)")
    return text


output_dir.__name__ = "output folder"


def input_file(text) -> str:
    if not Path(text).is_file():
        raise argparse.ArgumentTypeError(f"{text}: no such file")
    return text


input_file.__name__ = "input file"


# ------------------------------------------------------------------------------ rules between options
def run_times(duration: float, dt: float, record_dt: float | None = None, *, names=("--duration", "--dt",
                                                                                  "--record-dt")) -> None:
    """0 < dt <= duration, record interval <= duration and a multiple of dt, and a run of sane length."""
    dur_n, dt_n, rec_n = names
    for name, v in zip(names, (duration, dt, record_dt)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise UsageError(f"{name} {v:g} must be a finite number > 0")
    if dt < MIN_DT:
        raise UsageError(f"{dt_n} {dt:g} s is below {MIN_DT:g} s (the model is converged at 0.001 s)")
    if dt > duration:
        raise UsageError(f"{dt_n} {dt:g} s is longer than {dur_n} {duration:g} s (the rule: 0 < dt <= duration)")
    if duration / dt > MAX_STEPS:
        raise UsageError(f"{dur_n} {duration:g} s at {dt_n} {dt:g} s is {duration / dt:.3g} steps "
                         f"(at most {MAX_STEPS:.0e}); shorten the run or raise the step")
    if record_dt is None:
        return
    if record_dt > duration:
        raise UsageError(f"{rec_n} {record_dt:g} s is longer than {dur_n} {duration:g} s "
                         "(the rule: record interval <= duration)")
    ratio = record_dt / dt
    if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
        raise UsageError(f"{rec_n} {record_dt:g} s is not a multiple of {dt_n} {dt:g} s")
    if duration / record_dt > MAX_ROWS:
        raise UsageError(f"{dur_n} {duration:g} s at {rec_n} {record_dt:g} s records {duration / record_dt:.3g} rows "
                         f"(at most {MAX_ROWS:.0e}); raise {rec_n}")


def schedule_times(entries, duration: float | None, path="", dt: float | None = None,
                   error=UsageError, lines=None) -> None:
    """Entries [(t, commands)] in file order: times strictly increase, lie in [0, duration) and on the
    dt grid; a message names ``path:line`` (``lines``: entry index -> line) and the entry."""
    prev = None
    for i, (t, _) in enumerate(entries):
        line = (lines or {}).get(i)
        at = f"{path}{f':{line}' if line else ''}: entry {i + 1} (t = {t:g} s): "
        if not (math.isfinite(t) and t >= 0):
            raise error(f"{at}time must be a finite number >= 0")
        if prev is not None and not t > prev:
            raise error(f"{at}times must increase (the entry before is at t = {prev:g} s)")
        if duration is not None and t >= duration:
            raise error(f"{at}is not inside the run (0 <= t < duration {duration:g} s)")
        if dt is not None and abs(t / dt - round(t / dt)) > 1e-6:
            raise error(f"{at}is not a multiple of dt = {dt:g} s")
        prev = t


def commands_vs_schedule(cmds: dict, schedule, what: str = "--cmd") -> None:
    """A schedule entry at t = 0 that sets a command given on the command line would override it silently."""
    for t, entry in schedule:
        if t == 0:
            both = sorted(set(cmds) & set(entry))
            if both:
                raise UsageError(f"{what} {both[0]}={cmds[both[0]]:g} and the schedule's t = 0 entry "
                                 f"({both[0]}: {entry[both[0]]:g}) both set {both[0]}; set it in one place")


def finite_values(values: dict, what: str) -> None:
    """NAME=VALUE options (--init, --cmd) must be finite numbers; the message names the option and key."""
    for k, v in values.items():
        if not math.isfinite(v):
            raise UsageError(f"{what} {k}={v}: not a finite number")
