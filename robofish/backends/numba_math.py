"""The numba backend's maths library: the functions the C backends call.

The C backends send sin, cos, asin, atan2, ... to glibc's libmvec (4-lane AVX2 forms such as
``_ZGVdN4v_sin``; the vector batch's lane loops vectorise into the same calls).  libmvec is not
bitwise libm: it differs in the last ulp for about half of the arguments, and those ulps grow to
~1e-11 of a channel's range over seconds of a run.  So that every backend gives the same
trajectories, numba-compiled code calls the same functions: each scalar libm symbol that numba's
code links against (``sin``, ``sincos``, ``atan2``, ...) is bound, before the glue is compiled or loaded
from numba's cache, to a small function that calls the libmvec form on a vector of copies of its
argument and returns lane 0.  A libmvec lane's result depends on that lane alone, so this is what a
lane of the C code computes.

The binding is process-wide (llvmlite's symbol table): numba code loaded later in the same process
calls these forms too (still within libmvec's 4 ulp).  It applies only where the C backends use
libmvec themselves: x86-64 with AVX2 and FMA, and glibc's libmvec (>= 2.35) present.
"""
from __future__ import annotations

from ..cpu import BINARY_CALLS, LIBMVEC_CALLS as VECTOR_CALLS  # the C backends' list (robofish.codegen.c_emit)

#: libm function -> arity (the libmvec forms are _ZGVdN4v<v>_<name>)
_ARITY = {name: 2 if name in BINARY_CALLS else 1 for name in VECTOR_CALLS}

_BOUND: list = []  # the compiled wrappers' engine (kept alive: their code lives in it)


def _wrapper_ir(names) -> str:
    lines = []
    for name in names:
        n = _ARITY[name]
        vec = f"_ZGVdN4{'v' * n}_{name}"
        params = ", ".join(f"double %a{i}" for i in range(n))
        lines.append(f"declare <4 x double> @{vec}({', '.join(['<4 x double>'] * n)})")
        body = []
        for i in range(n):
            body += [f"  %i{i} = insertelement <4 x double> undef, double %a{i}, i32 0",
                     f"  %v{i} = shufflevector <4 x double> %i{i}, <4 x double> undef, <4 x i32> zeroinitializer"]
        args = ", ".join(f"<4 x double> %v{i}" for i in range(n))
        body += [f"  %r = call <4 x double> @{vec}({args})", "  %s = extractelement <4 x double> %r, i32 0",
                 "  ret double %s"]
        lines.append(f"define double @robofish_{name}({params}) {{\n" + "\n".join(body) + "\n}")
    if {"sin", "cos"} <= set(names):  # LLVM merges sin(a), cos(a) into sincos(a, &s, &c)
        lines.append("define void @robofish_sincos(double %a, double* %s, double* %c) {\n"
                     "  %vs = call double @robofish_sin(double %a)\n  %vc = call double @robofish_cos(double %a)\n"
                     "  store double %vs, double* %s\n  store double %vc, double* %c\n  ret void\n}")
    return "\n".join(lines) + "\n"


def available() -> bool:
    """Whether the C backends' vector maths exists here (AVX2 + FMA, libmvec loadable)."""
    from ..cpu import cpu_flags
    if not {"avx2", "fma"} <= cpu_flags():
        return False
    import ctypes
    try:
        ctypes.CDLL("libmvec.so.1")
    except OSError:
        return False
    return True


def bind_libmvec() -> bool:
    """Bind numba's libm symbols to the libmvec forms (once per process; see the module docstring).
    False (libm stays) where the C backends do not use libmvec either."""
    if _BOUND:
        return True
    if not available():
        return False
    import llvmlite.binding as llvm
    from numba.core.registry import cpu_target

    cpu_target.target_context  # numba's own set-up binds asin, atan2, exp, ... to CPython's libm: before ours
    llvm.initialize_native_target()
    llvm.initialize_native_asmprinter()
    llvm.load_library_permanently("libmvec.so.1")
    names = sorted(_ARITY)
    mod = llvm.parse_assembly(_wrapper_ir(names))
    mod.verify()
    machine = llvm.Target.from_default_triple().create_target_machine(
        cpu=llvm.get_host_cpu_name(), features=llvm.get_host_cpu_features().flatten(), opt=2)
    engine = llvm.create_mcjit_compiler(mod, machine)
    engine.finalize_object()
    for name in names + (["sincos"] if {"sin", "cos"} <= set(names) else []):
        llvm.add_symbol(name, engine.get_function_address(f"robofish_{name}"))
    _BOUND.append(engine)
    return True
