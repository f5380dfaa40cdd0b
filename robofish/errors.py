"""Errors that name the place in the user's terms (file:line, key, block.port, time)."""


class RobofishError(Exception):
    """Base class: the CLI prints these as one line, without a traceback."""


class AssemblyError(RobofishError):
    """A malformed or inconsistent assembly (bad YAML, unknown block/port/parameter, wiring)."""


class AlgebraicLoopError(AssemblyError):
    """A cycle of direct-feedthrough connections."""


class CommandError(RobofishError):
    """An input command that is NaN or out of its range."""


class SimulationError(RobofishError):
    """A simulation that diverged or cannot continue."""

    def __init__(self, message, *, time=None, block=None, members=None):
        super().__init__(message)
        self.time = time
        self.block = block
        self.members = members or []


class StopRequested(Exception):
    """Raised by a block's ``update`` when members ask to end their run now (an FMU's request to
    terminate): ``reasons`` is {member: why}.  The simulator ends those members at that instant like
    a divergence (their records stop there; ``Failure.reason`` says why), the others go on."""

    def __init__(self, reasons: dict):
        super().__init__("; ".join(reasons.values()))
        self.reasons = dict(reasons)


class OutputError(RobofishError):
    """An output file that cannot be written."""
