"""Code generators: the scheduler's backends beyond numpy and numba.

``trace`` runs a diagram's block kernels on symbolic scalars and records one expression graph per
diagram (CSE'd, straight-line); ``step`` extends it to one whole RK4 step.  ``c_emit`` writes a graph
as C statements, packing one member's isomorphic parts into vector lanes with ``slp``; ``c`` writes
the one-member model (native FMUs, and the batch entry point of ``Simulator(backend="c")``) and
``c_library`` compiles and loads it; ``c_simd`` writes the graph as vector C over structure-of-arrays
chunks of members, and ``simd_batch`` builds and drives that (``Simulator(backend="simd")``).
``ad`` differentiates a graph (tangent and adjoint, as more nodes of it) and ``derivatives`` applies
it to a diagram's right-hand side and outputs (C, sparsity, an in-process callable).
Nothing here knows about fish.
"""
from ..errors import RobofishError


class CodegenError(RobofishError):
    """A kernel cannot be translated (names the block, the kernel and the line)."""
