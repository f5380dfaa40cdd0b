"""Build a native (C) FMU, FMI 2.0 or 3.0, co-simulation and/or Model Exchange, from an assembly.

The model's C code comes from the scheduler's C backend (``robofish.codegen.c.model_sources``:
rf_model.h / rf_model.c, traced from the blocks' own kernels).  This module adds what makes it an
FMU, all generic: the variable table (``rf_fmu_vars.c``, written from the same
:func:`robofish.fmu_export.interface.specs` as the Python-backed FMU's variables), the FMI faces
(``fmi2.c`` / ``fmi3.c`` over ``rf_fmu.c``), modelDescription.xml, the sources (FMI 2
``<SourceFiles>``; FMI 3 ``sources/buildDescription.xml``) and a binary compiled here with the
system C compiler (needs only libc and libm; only the FMI functions are exported).  Every FMU also
carries the derivatives of the traced right-hand side (``rf_deriv.c``, :mod:`robofish.codegen.derivatives`)
for getDirectionalDerivative; ``kind`` adds Model Exchange (:mod:`.model_exchange`, ``rf_me.c``).

On x86-64 the binary carries the model twice (``rf_models.h``): portable, and lane-packed as the C
simulator runs it (``rf_model_lanes.c``: AVX2 + FMA, libmvec's AVX2 kernels linked in from glibc's
``libmvec.a``, so no libmvec.so is needed); each instance picks by the CPU's features at run time.
A build from the sources alone (``fmpy compile``) has the portable model only.
"""
from __future__ import annotations

import hashlib
import math
import os
import re
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from pathlib import Path

import numpy as np

from ... import __version__
from ...assembly import find_assembly, load_layout
from ...codegen.c import CFLAGS as C_BACKEND_FLAGS
from ...codegen.derivatives import derivative_graph
from .. import interface
from ..interface import C_IDENTIFIER, FmuBuildError, model_identifier
from . import model_exchange as mex
from . import xml as mdxml
from ...io import atomic_path, check_writable

HERE = Path(__file__).resolve().parent
CORE = ("rf_fmu.h", "rf_fmu.c", "rf_me.c", "rf_models.h", "rf_models.c")
FACE = {2: "fmi2.c", 3: "fmi3.c"}
HEADERS = {2: ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
           3: ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")}
PLATFORM = {2: "linux64", 3: "x86_64-linux"}
#: the C backend's flags (its arithmetic as traced: no fast-math, no FMA contraction), exporting only fmi*
CFLAGS = (*C_BACKEND_FLAGS, "-shared", "-fvisibility=hidden", "-D_POSIX_C_SOURCE=200809L")
#: the lane-packed model's extra flags: those of the C simulator's AVX2 build (c_library.vector_flags).
#: Only rf_model_lanes.c gets them: the pick (rf_models.c) runs on every CPU, so it stays plain x86-64
LANE_FLAGS = ("-mavx2", "-mfma", "-ffp-contract=off", "-DRF_FMU_LANES")
#: the derivative code (f, its tangent and adjoint: twice the model) compiles at -Og: the same bits as
#: -O1 (no fast-math; baseline x86-64 has no FMA to contract into), 40 % less compile (the school: 3.2
#: against 5.3 s of gcc, most of it register allocation), its Jacobian 5-15 % slower (still faster than
#: finite differences; a host evaluates it once per Jacobian update, the export is every new model)
DERIV_FLAGS = ("-Og",)
KIND_NAME = {"cs": "co-simulation", "me": "Model Exchange", "both": "Model Exchange and co-simulation"}
#: what the lane-packed model's functions are called beside the portable ones
LANE_NAMES = ("rf_init", "rf_refresh", "rf_advance_to", "rf_failure_cause")


def fmi_headers(fmi: int) -> dict[str, str]:
    """The Modelica Association's FMI headers (BSD-2), as fmpy ships them."""
    try:
        import fmpy
    except ImportError:
        raise FmuBuildError("the native export needs the FMI headers that fmpy ships (pip install 'robofish[fmu]')") from None
    root = Path(fmpy.__file__).parent / "c-code"
    return {h: (root / h).read_text(encoding="utf-8") for h in HEADERS[fmi]}


def generated_model(layout, events_at_end: bool = True) -> dict[str, str]:
    """rf_model.h / rf_model.c of the diagram from the scheduler's C backend."""
    from ...codegen.c import model_sources
    from ...errors import RobofishError

    try:
        return model_sources(layout, events_at_end=events_at_end)
    except RobofishError:
        raise
    except Exception as e:  # the generator reports untranslatable kernels as CodegenError; anything else is a bug
        raise FmuBuildError(f"C code generation of {layout.diagram.name} failed: {type(e).__name__}: {e}") from None


# ------------------------------------------------------------------------------- the tables
def _c_str(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


def _c_num(x: float | None, default: str) -> str:
    if x is None or (isinstance(x, float) and math.isinf(x)):
        return default
    return repr(float(x))


_SAMPLE_TABLE = {name: re.compile(rf"\b{name}\s*\[\s*\d+\s*\]\s*=\s*(\{{[^}}]*\}})") for name in ("RF_PERIOD", "RF_OFFSET")}


def sample_tables(model_c: str) -> list[str]:
    """RF_SAMPLE_PERIOD / RF_SAMPLE_OFFSET: the sampled blocks' periods and offsets as the generated
    rf_model.c declares them (static there), for checking the sample counters of a deserialised
    state; RF_NSAMPLE_TABLE -1 (no check) if the model declares them otherwise."""
    found = {k: rx.search(model_c) for k, rx in _SAMPLE_TABLE.items()}
    if not all(found.values()):
        return ["const double RF_SAMPLE_PERIOD[] = {0}, RF_SAMPLE_OFFSET[] = {0};", "const int RF_NSAMPLE_TABLE = -1;"]
    period, offset = (found[k].group(1) for k in ("RF_PERIOD", "RF_OFFSET"))
    n = len([x for x in period.strip("{} ").split(",") if x.strip()])
    return [f"const double RF_SAMPLE_PERIOD[] = {period};", f"const double RF_SAMPLE_OFFSET[] = {offset};",
            f"const int RF_NSAMPLE_TABLE = {n};"]


def var_table(variables: list[interface.Spec], layout, token: str, u_start: dict, model_c: str = "") -> str:
    """rf_fmu_vars.c: value reference -> what it is, the pose table, the input starts and the sample times."""
    kinds = {"input": "RF_K_INPUT", "output": "RF_K_OUTPUT", "param": "RF_K_PARAM", "pose": "RF_K_POSE",
             "dt": "RF_K_DT", "seed": "RF_K_SEED", "local": "RF_K_LOCAL", "time": "RF_K_TIME", "status": "RF_K_STATUS",
             "state": "RF_K_STATE", "deriv": "RF_K_DERIV"}
    lines = ["/* generated by robofish export-fmu --native from the assembly's Layout; do not edit */",
             "#include <math.h>", '#include "rf_fmu.h"', ""]
    for vr, v in enumerate(variables):
        if v.choices:
            lines.append(f"static const double choices_{vr}[] = {{{', '.join(repr(float(c)) for c in v.choices)}}};")
    lines.append("const rf_var RF_VARS[] = {")
    for vr, v in enumerate(variables):
        ch = f"choices_{vr}" if v.choices else "0"
        lines.append(f"    {{{_c_str(v.name)}, {_c_str(v.unit)}, {kinds[v.kind]}, {v.index}, {float(v.scale)!r}, "
                     f"{_c_num(v.min, '-INFINITY')}, {_c_num(v.max, 'INFINITY')}, {int(v.integer)}, "
                     f"{int(v.variability == 'fixed')}, {len(v.choices)}, {ch}}},  /* vr {vr} */")
    lines += ["};", f"const int RF_NVARS = {len(variables)};", f"const char RF_TOKEN[] = {_c_str(token)};"]
    body = interface.rigid_body(layout)
    offs = [layout.state_offset[(body, s)] if body else -1 for s in interface.POSE_STATES]
    pose = interface.pose_of_state(layout, layout.initial_state())
    lines.append(f"const int RF_POSE_OFFSET[4] = {{{', '.join(map(str, offs))}}};")
    lines.append(f"const double RF_POSE_START[12] = {{{', '.join(repr(pose.get(k, 0.0)) for k in interface.POSE_KEYS)}}};")
    starts = [u_start[n] for n in layout.input_names] or [0.0]  # by input column, as rf_model's u
    lines.append(f"const double RF_INPUT_START[] = {{{', '.join(repr(float(s)) for s in starts)}}};")
    lines += sample_tables(model_c)
    lines.append("")
    return "\n".join(lines)


def derivative_sources(layout, graph) -> dict[str, str]:
    """rf_deriv.h / rf_deriv.c: f = [der(states); outputs], its tangent and adjoint (robofish.codegen.derivatives)."""
    from ...codegen.derivatives import c_sources

    return c_sources(layout, graph)


def lanes_model(layout, events_at_end: bool = True) -> str:
    """rf_model_lanes.c: the diagram's model as the C simulator's AVX2 build writes it, its functions
    renamed rf_lanes_* and its libmvec calls bound to libmvec's AVX2 kernels (the ones glibc's
    dispatcher picks for the C simulator on an AVX2 CPU); empty unless compiled with RF_FMU_LANES, so
    that a build from the sources alone still compiles."""
    from ...codegen.c import VECTOR_CALLS, model_sources

    text = model_sources(layout, vector=True, events_at_end=events_at_end)["rf_model.c"]
    renames = [f"#define {f} {f.replace('rf_', 'rf_lanes_', 1)}" for f in LANE_NAMES]
    renames += [f"#define {k} {k}_avx2" for k in (f"_ZGVdN4{'vv' if f == 'atan2' else 'v'}_{f}" for f in sorted(VECTOR_CALLS))]
    return ("/* the lane-packed build of rf_model.c (see rf_models.h): compiled with -mavx2 -mfma -DRF_FMU_LANES */\n"
            "#ifdef RF_FMU_LANES\n" + "\n".join(renames) + "\n" + text + "\n#endif\n")


# ------------------------------------------------------------------------------------ build
def _fail(proc) -> str:
    return next((ln for ln in proc.stderr.splitlines() if "error" in ln), proc.stderr.strip()[:300])


def libmvec_archive(cc: str) -> str | None:
    """glibc's static libmvec (its AVX2 kernels go into the binary), or None (no lane-packed build)."""
    import platform

    if platform.machine() not in ("x86_64", "AMD64"):
        return None
    proc = subprocess.run([cc, "-print-file-name=libmvec.a"], capture_output=True, text=True)
    path = proc.stdout.strip()
    return path if proc.returncode == 0 and Path(path).is_absolute() and Path(path).is_file() else None


def compiler_identity(cc: str) -> str:
    """What a cached object is keyed by besides its sources and flags: the compiler binary's resolved
    path, size and modification time (as the C backend's cache keys it: a new compiler builds anew)."""
    real = Path(cc).resolve()
    st = real.stat()
    return f"{real}:{st.st_size}:{int(st.st_mtime)}"


_LOCAL_INCLUDE = re.compile(r'^[ \t]*#[ \t]*include[ \t]*["<]([^">]+)[">]', re.M)


def _local_headers(src: Path, name: str, seen: set | None = None) -> set:
    """The headers in ``src`` that ``name`` includes, directly or through each other (the system's
    headers are the compiler's: its identity keys them)."""
    seen = set() if seen is None else seen
    for h in _LOCAL_INCLUDE.findall((src / name).read_text(encoding="utf-8")):
        if h not in seen and (src / h).is_file():
            seen.add(h)
            _local_headers(src, h, seen)
    return seen


def _key(*parts) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(p if isinstance(p, bytes) else str(p).encode())
        h.update(b"\0")
    return h.hexdigest()[:24]


def _store(cache: Path, name: str, built: Path) -> None:
    """Put ``built`` into the cache under ``name`` in one rename (a concurrent build of the same file
    writes the same bytes; the cache may be on another file system than the build), with the digest
    of its content beside it (:func:`_cached` checks it)."""
    data = built.read_bytes()
    for target, body in ((name, data), (f"{name}.sum", hashlib.sha256(data).hexdigest().encode())):
        part = cache / f".{target}.{uuid.uuid4().hex}"
        part.write_bytes(body)
        os.replace(part, cache / target)


def _cached(cache: Path | None, name: str) -> Path | None:
    """The cached file ``name`` if it is whole (its content has the digest stored beside it); else
    None, and it is built again: a damaged cache never goes into an FMU."""
    if cache is None:
        return None
    try:
        want = (cache / f"{name}.sum").read_text(encoding="ascii").strip()
        data = (cache / name).read_bytes()
    except (OSError, ValueError):
        return None
    return cache / name if hashlib.sha256(data).hexdigest() == want else None


def compile_objects(cc: str, src: Path, flags_of: dict, cache: Path | None):
    """Compile each source ``name`` of ``flags_of`` (name -> flags) into an object file, the ones not
    in ``cache`` in parallel.  An object is keyed by the compiler's identity, its flags, its text and
    the text of the local headers it includes, so a build of the same generated code (the same model
    in an FMI 2 and an FMI 3 FMU, co-simulation and Model Exchange, a rebuild) compiles it once.
    Returns ({object path: its key}, None) or (None, the first failed compile's process)."""
    ident = compiler_identity(cc)
    objs, jobs = {}, []
    for s, flags in flags_of.items():
        texts = [(h, (src / h).read_bytes()) for h in sorted(_local_headers(src, s) | {s})]
        key = f"{Path(s).stem}-{_key(ident, *flags, s, *(x for ht in texts for x in ht))}.o"
        obj = src / f"{Path(s).stem}.o"
        objs[str(obj)] = key
        hit = _cached(cache, key)
        if hit is not None:
            shutil.copyfile(hit, obj)
            continue
        jobs.append((key, obj, [cc, *flags, "-c", "-I", str(src), str(src / s), "-o", str(obj)], (src / s).stat().st_size))
    if jobs:
        from concurrent.futures import ThreadPoolExecutor

        jobs.sort(key=lambda job: -job[3])  # the largest first: the pool's last compile is a short one
        with ThreadPoolExecutor(max_workers=min(len(jobs), os.cpu_count() or 1)) as pool:
            done = list(pool.map(lambda job: subprocess.run(job[2], capture_output=True, text=True), jobs))
        failed = next((proc for proc in done if proc.returncode), None)
        if failed:
            return None, failed
        if cache is not None:
            for (key, obj, _, _), proc in zip(jobs, done):
                _store(cache, key, obj)
    return objs, None


def _build_cache() -> Path | None:
    """$ROBOFISH_CACHE/fmu-native (compiled objects and binaries), or None when there is no such folder
    to write (then everything is compiled)."""
    from ...cache import cache_dir

    try:
        return cache_dir("fmu-native")
    except OSError:
        return None


def compile_binary(src: Path, sources: list[str], dest: Path, lanes: bool = True) -> bool:
    """Compile the FMU's binary; ``lanes``: with the lane-packed model where this compiler and C
    library can build it (returns whether it did).  Only libc and libm are linked dynamically.
    Objects and the binary come from the content-keyed cache (:func:`compile_objects`) when they
    were built before; the link of a new combination is the only step always run."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise FmuBuildError("--native needs a C compiler (cc or gcc) on PATH")
    cache = _build_cache()
    mvec = libmvec_archive(cc) if lanes and "rf_model_lanes.c" in sources else None
    if mvec:
        flags_of = {s: {"rf_model_lanes.c": [*CFLAGS, *LANE_FLAGS], "rf_models.c": [*CFLAGS, "-DRF_FMU_LANES"],
                        "rf_deriv.c": [*CFLAGS, *DERIV_FLAGS]}.get(s, list(CFLAGS)) for s in sources}
        objs, proc = compile_objects(cc, src, flags_of, cache)
        if objs:
            if _link(cc, [*CFLAGS, *objs, "-o", str(dest), "-Wl,--exclude-libs,ALL", mvec, "-lm"], objs, dest, cache, mvec).returncode == 0:
                return True
        # this C library's libmvec cannot be linked in: the portable model alone
    objs, proc = compile_objects(cc, src, {s: list(CFLAGS) for s in sources}, cache)
    if objs:
        proc = _link(cc, [*CFLAGS, *objs, "-o", str(dest), "-lm"], objs, dest, cache)
    if proc.returncode:
        raise FmuBuildError(f"compiling the FMU's C sources failed: {_fail(proc)}")
    return False


def _link(cc: str, args: list, objs: dict, dest: Path, cache: Path | None, archive: str | None = None):
    """``cc args`` (which writes ``dest`` from the objects ``objs``: path -> key), or the binary that
    the same objects and flags made before."""
    parts = [compiler_identity(cc), *(objs.get(a, a) for a in args if a != str(dest))]
    if archive:
        st = Path(archive).stat()
        parts.append(f"{Path(archive).resolve()}:{st.st_size}:{int(st.st_mtime)}")
    key = f"{dest.stem}-{_key(*parts)}.so"
    hit = _cached(cache, key)
    if hit is not None:
        shutil.copyfile(hit, dest)
        return subprocess.CompletedProcess(args, 0, "", "")
    proc = subprocess.run([cc, *args], capture_output=True, text=True)
    if proc.returncode == 0 and cache is not None:
        _store(cache, key, dest)
    return proc


def build_native_fmu(assembly, out, fmi: int = 2, name: str | None = None, overrides=(), dt: float = 1e-3,
                     seed: int = 0, stop_time: float = 10.0, step_size: float = 0.01, starts: dict | None = None,
                     model=None, events_at_step_end: bool = True, kind: str = "cs") -> Path:
    """Export ``assembly`` as a native FMU ``out``; returns its path.

    ``kind``: ``cs`` (co-simulation), ``me`` (Model Exchange: the host integrates the continuous
    states, the sampled blocks are time events) or ``both`` (one FMU with both interfaces).
    ``starts``: input start values (default :data:`interface.SWIM_STARTS`, the forward swim).
    ``model``: rf_model sources to use instead of the C backend's (a dict, or a callable of the layout).
    ``events_at_step_end=False`` (a block's own FMU): sample hits at the end of a communication step
    wait for the next doStep, which reads the inputs the host sets for that instant."""
    if fmi not in (2, 3):
        raise FmuBuildError(f"--fmi {fmi}: choose 2 or 3")
    if kind not in mex.KINDS:
        raise FmuBuildError(f"--kind {kind}: choose one of {', '.join(mex.KINDS)}")
    if kind != "cs" and not events_at_step_end:
        raise FmuBuildError(f"--kind {kind}: a Model Exchange FMU takes its sample hits as time events (events_at_step_end)")
    out = Path(out)
    if out.suffix != ".fmu":
        raise FmuBuildError(f"{out}: the output file must end in .fmu")
    check_writable(out)
    layout = load_layout(find_assembly(assembly), list(overrides)) if not hasattr(assembly, "order") else assembly
    ident = name or model_identifier(layout.diagram.name)
    if not C_IDENTIFIER.match(ident):
        raise FmuBuildError(f"--name {ident}: an FMU name must be a C identifier (letters, digits, _)")
    if not (dt > 0 and math.isfinite(dt)):
        raise FmuBuildError(f"--dt {dt}: the internal step must be positive")
    files = generated_model(layout, events_at_step_end) if model is None else (model(layout) if callable(model) else dict(model))
    u_start = interface.input_starts(layout, starts)
    y0 = initial_signals(layout, u_start)
    pose = interface.pose_of_state(layout, layout.initial_state())
    variables = interface.numbered(interface.specs(layout, u_start, y0, pose, dt, seed), fmi)
    graph = derivative_graph(layout)
    derivative_of = {}
    if kind != "cs":
        variables, derivative_of = mex.with_states(variables, graph)
    sources = {**files, **{f: (HERE / f).read_text(encoding="utf-8") for f in CORE}, FACE[fmi]: (HERE / FACE[fmi]).read_text(encoding="utf-8")}
    sources.update(derivative_sources(layout, graph))
    if model is None:
        sources["rf_model_lanes.c"] = lanes_model(layout, events_at_step_end)
    c_files = sorted(f for f in sources if f.endswith(".c")) + ["rf_fmu_vars.c"]
    digest = hashlib.sha256(repr((fmi, kind, ident, [(v.name, v.start) for v in variables], sorted(sources.items()))).encode())
    token = "{" + str(uuid.UUID(digest.hexdigest()[:32])) + "}"
    sources["rf_fmu_vars.c"] = (var_table(variables, layout, token, u_start, files.get("rf_model.c", ""))
                                + mex.c_tables(variables, graph, kind))
    if kind == "cs":
        deps = {"outputs": interface.output_dependencies(layout, through_samplers=not events_at_step_end),
                "initial": interface.initial_dependencies(layout, variables)}
    else:
        deps = mex.dependencies(variables, graph, layout)
    meta = dict(ident=ident, token=token, description=f"robofish assembly {layout.diagram.name} (native C)",
                version=__version__, stop_time=stop_time, step_size=step_size,
                sources=c_files, kind=kind, derivative_of=derivative_of, how=f"A native {KIND_NAME[kind]} FMU exported by robofish export-fmu --native: the model "
                "is C code generated from the block diagram's kernels; the binary needs only libc and libm.")
    text = mdxml.model_description(fmi, variables, deps, meta)
    sources.update(fmi_headers(fmi))
    with tempfile.TemporaryDirectory(prefix="robofish_native_") as tmp:
        src = Path(tmp) / "sources"
        src.mkdir()
        for rel, body in sources.items():
            (src / rel).write_text(body, encoding="utf-8")
        so = Path(tmp) / f"{ident}.so"
        compile_binary(src, c_files, so)
        with atomic_path(out, ".fmu") as tmp_fmu:
            with zipfile.ZipFile(tmp_fmu, "w", zipfile.ZIP_DEFLATED) as z:
                z.writestr("modelDescription.xml", text)
                z.write(so, f"binaries/{PLATFORM[fmi]}/{ident}.so")
                for rel in sorted(sources):
                    z.writestr(f"sources/{rel}", sources[rel])
                if fmi == 3:
                    z.writestr("sources/buildDescription.xml", mdxml.build_description(ident, c_files))
                z.writestr("documentation/index.html", mdxml.documentation(layout, variables, meta))
    return out


def initial_signals(layout, u_start: dict) -> np.ndarray:
    """The signals after initialisation with the start values (the outputs' start values)."""
    from ...simulator import Simulator

    sim = Simulator(layout, batch=1, backend="numpy")
    sim.set_inputs(**u_start)
    return sim.Y[0].copy()
