"""The kernel rules, checked when an assembly is loaded, whatever the backend will run it.

Every backend runs the same kernel source: batched in numpy, per member under numba, traced into C.
A construct outside the rules (a Python ``if`` on a value, an unsupported numpy function) runs silently
under numba and in a one-member numpy run, and fails only on a numpy batch or in C.  The C backend's
tracer (:func:`robofish.codegen.trace.trace_layout`) names the block, the kernel and the line, so
loading runs it once: the good message comes first, for every backend.

One rule is read from the source instead: every plain Python function a kernel (``output``,
``derivative``, ``update``) refers to, directly or through another helper, is a ``@kernel_helper``
(numba compiles only those; the numpy path and the tracer would run any function and hide it).
Reading the sources is most of a warm start's own work, so a class that passed leaves a record on
disk naming the content of every source file the check read; a later process with the same files
trusts it.  (A helper re-exported through a module the check never read is followed by its own file
only: a change in that middle module alone is not seen until a file the check read changes.)
"""
from __future__ import annotations

import ast
import inspect
import os
import types

from .cache import file_digest, record_path, write_record

#: blocks (class, sizes) whose kernels have passed: a layout made only of these needs no new trace
_PASSED: set = set()
#: block classes whose kernels refer to no undecorated helper
_HELPERS_CHECKED: set = set()
#: the rules this process checks by: this module as imported
_RULES_DIGEST = file_digest(__file__)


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
    passed = layout.__dict__.get("_rules_passed")
    if passed is not None and len(passed) == len(blocks) and all(a is b for a, b in zip(passed, blocks)):
        return  # this layout with these very blocks has passed (every Simulator asks)
    check_helpers(layout)
    if any(getattr(b, "native", True) is False for b in blocks):
        return
    signatures = {_signature(b) for b in blocks}
    if signatures <= _PASSED:
        layout._rules_passed = blocks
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
    layout._rules_passed = blocks


def check_helpers(layout) -> None:
    """Every plain Python function the native blocks' kernels refer to is a ``@kernel_helper``; else a
    :class:`robofish.codegen.CodegenError` naming the block, the kernel, the helper and the line."""
    for bname, b in layout.blocks.items():
        cls = type(b)
        if cls in _HELPERS_CHECKED or getattr(b, "native", True) is False:
            continue
        record = _record_path(cls)
        if record is not None and _record_holds(record):
            _HELPERS_CHECKED.add(cls)
            continue
        from .framework import Block

        files: set = set()
        for kind in ("output", "derivative", "update"):
            fn = getattr(cls, kind)
            if fn is getattr(Block, kind):
                continue
            bad = _undecorated(fn, cls if kind == "update" else None, set(), files=files)
            if bad:
                from .codegen import CodegenError

                name, at, via = bad
                raise CodegenError(f"block {bname} ({cls.__name__}), kernel {kind}: {at}: {name}() is not a "
                                   f"@kernel_helper{via} (every function a kernel calls must be decorated "
                                   "@kernel_helper: docs/blocks.md)")
        _HELPERS_CHECKED.add(cls)
        if record is not None:
            _write_record(record, files)


def _record_path(cls):
    """Where the record of ``cls``'s passed check lives: named by the class, where its kernels are
    defined, the content of the file defining it and of this module (the rules themselves); None for
    a class without a source file."""
    try:
        source = inspect.getsourcefile(cls)
    except (OSError, TypeError):
        return None
    own, rules = source and file_digest(source), _RULES_DIGEST
    if not own or not rules:
        return None
    kernels = [(c.co_filename, c.co_firstlineno) for c in
               (getattr(getattr(cls, kind, None), "__code__", None) for kind in ("output", "derivative", "update"))
               if c is not None]  # a kernel put on the class from elsewhere is another check
    return record_path("rules", f"{cls.__module__}.{cls.__qualname__}|{own}|{rules}|{kernels}")


def _record_holds(record) -> bool:
    """Every source file the recorded check read still has the content it had."""
    try:
        lines = record.read_text(encoding="utf-8").splitlines()
    except (OSError, ValueError):  # unreadable, or not text: a damaged cache vouches for nothing
        return False
    if not lines or lines[0] != "passed":
        return False
    for line in lines[1:]:
        digest, _, path = line.partition(" ")
        if file_digest(path) != digest:
            return False
    return True


def _write_record(record, files: set) -> None:
    body = ["passed"]
    for path in sorted(files):
        digest = file_digest(path)
        if digest is None:
            return  # a source that cannot be read again cannot vouch for the next process
        body.append(f"{digest} {path}")
    write_record(record, ("\n".join(body) + "\n").encode("utf-8"))


def _undecorated(fn, cls, seen: set, via: str = "", files: set | None = None):
    """(name, "file:line", " (called from ...)") of the first undecorated function ``fn`` refers to
    (``cls``: the block class, for an update method that calls ``self.<method>``), else None; the
    source files read are added to ``files``."""
    if fn in seen:
        return None
    seen.add(fn)
    from .framework import function_tree

    found = function_tree(fn)
    if found is None:
        return None
    tree, filename = found
    if files is not None:
        files.add(os.path.abspath(filename))
    fdef = tree.body[0]
    params = [a.arg for a in fdef.args.args]
    local = set(params) | {n.id for n in ast.walk(fdef) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)}
    local |= {n.name for n in ast.walk(fdef) if isinstance(n, (ast.FunctionDef, ast.Lambda)) and n is not fdef
              and hasattr(n, "name")}
    me = params[0] if cls is not None and params else None
    body = [n for stmt in fdef.body for n in ast.walk(stmt)]  # not the decorators
    for node in body:
        method, value = False, None
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Load) and node.id not in local:
            name, value = node.id, fn.__globals__.get(node.id)
        elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == me:
            name, value, method = f"self.{node.attr}", inspect.getattr_static(cls, node.attr, None), True
            value = getattr(value, "__func__", value)  # a staticmethod's function
        elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id not in local:
            owner = fn.__globals__.get(node.value.id)
            if isinstance(owner, (types.ModuleType, type)):
                name, value = f"{node.value.id}.{node.attr}", getattr(owner, node.attr, None)
        if not isinstance(value, types.FunctionType) or (value.__module__ or "").split(".")[0] == "numpy":
            continue
        at = f"{filename}:{node.lineno}"
        if not (method or getattr(value, "kernel_helper", False)):
            return name, at, via
        found = _undecorated(value, cls if method else None, seen, via or f" (called from {name} at {at})", files)
        if found:
            return found
    return None
