"""The names of ``robofish.graph`` before its split, kept for code that imports them from here: the
diagram model is :mod:`robofish.diagram`, its layout and checks :mod:`robofish.layout`, and the
backends that run a layout :mod:`robofish.backends`."""
from .diagram import Connection, Diagram, Ref, SystemInput, SystemOutput  # noqa: F401
from .layout import Layout, describe, kernel_source  # noqa: F401
