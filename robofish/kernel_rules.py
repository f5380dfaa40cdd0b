"""The kernel rules, checked when an assembly is loaded, whatever the backend will run it.

Every backend runs the same kernel source: batched in numpy, per member under numba, traced into C.
A construct outside the rules (a Python ``if`` on a value, an unsupported numpy function) runs silently
under numba and in a one-member numpy run, and fails only on a numpy batch or in C.  The C backend's
tracer (:func:`robofish.codegen.trace.trace_layout`) names the block, the kernel and the line, so
loading runs it once: the good message comes first, for every backend.
"""
from __future__ import annotations

#: blocks (class, sizes) whose kernels have passed: a layout made only of these needs no new trace
_PASSED: set = set()


def _signature(block) -> tuple:
    sizes = tuple(tuple(q.size for q in group) for group in
                  (block.inputs, block.outputs, block.states, block.discrete_states, block.params))
    return type(block), sizes


def check_kernel_rules(layout) -> None:
    """Trace every kernel of ``layout`` (cached per block class and sizes); a broken rule is a
    :class:`robofish.codegen.CodegenError` naming the block, the kernel and the line.  Diagrams with
    a block that runs plain Python (an FMU block) are left to their backend: the tracer takes whole
    diagrams only."""
    blocks = list(layout.blocks.values())
    if any(getattr(b, "native", True) is False for b in blocks):
        return
    signatures = {_signature(b) for b in blocks}
    if signatures <= _PASSED:
        return
    try:
        from .codegen import CodegenError
        from .codegen.trace import trace_layout
    except ImportError:  # a copy of the package without its code generators (inside a Python FMU)
        return

    try:
        trace_layout(layout)
    except CodegenError as e:
        # the tracer speaks of C; the rule binds every backend
        raise CodegenError(str(e).replace("cannot be translated to C: ",
                                          "breaks the kernel rules (every backend runs this kernel): ")) from None
    _PASSED.update(signatures)
