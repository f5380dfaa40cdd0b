"""Build a Python-backed co-simulation FMU from an assembly.

The FMU carries its own copy of robofish (the core, the blocks, the assemblies and the FMU model)
as a private package ``robofish_fmu_<hash of the code>``, its files copied as they are (robofish
imports itself relatively), so it coexists with a host that imports robofish itself and with other robofish FMUs; the assembly
(and its ``extends`` chain) goes to ``resources/assembly/``; the entry script is
``templates/entry.py.in`` filled in.  Third-party packages (numpy, scipy,
networkx, PyYAML and, for the compiled backend, numba) come from the host's Python environment.
"""
from __future__ import annotations

import ast
import hashlib
import json
import os
import re
import shutil
import string
import subprocess
import sys
import tempfile
import warnings
import zipfile
from pathlib import Path

import numpy as np

from .. import __version__, assemblies, blocks, errors
from ..assembly import find_assembly, load_layout
from ..errors import RobofishError
from ..io import atomic_path, check_writable
from .interface import C_IDENTIFIER, FmuBuildError, input_starts, model_identifier  # noqa: F401 (the builder's API)
from ..simulator import BACKENDS

FMU_MODULES = ("__init__.py", "slave.py", "interface.py", "fmi2.py", "fmi3.py", "units.py")  # what travels from fmu_export/


# ------------------------------------------------------------------------------- the package
def _package_files() -> dict[str, str]:
    """Relative path -> source text of everything the FMU needs from robofish, as it is (robofish
    imports itself relatively, so the copy works under the private package's name)."""
    here = Path(__file__).resolve().parent
    trees = {"": Path(errors.__file__).parent, "blocks": Path(blocks.__file__).parent,
             "backends": Path(errors.__file__).parent / "backends", "codegen": Path(errors.__file__).parent / "codegen"}
    files = {}
    for sub, root in trees.items():
        for f in sorted(root.glob("*.py")):
            files[f"{sub}/{f.name}".lstrip("/")] = f.read_text(encoding="utf-8")
    # the FMU reads its own assembly from resources/assembly; shipped YAML files stay out so that
    # editing one does not change the package hash (and cost a numba recompile)
    for f in sorted(Path(assemblies.__file__).parent.glob("*.py")):
        files[f"assemblies/{f.name}"] = f.read_text(encoding="utf-8")
    for name in FMU_MODULES:
        if name == "__init__.py":
            files["fmu_export/__init__.py"] = '"""The FMU model (private copy inside an FMU)."""\n'
        elif (here / name).exists():
            files[f"fmu_export/{name}"] = (here / name).read_text(encoding="utf-8")
    return files


def package_name(files: dict[str, str]) -> str:
    h = hashlib.sha256()
    for rel, text in sorted(files.items()):
        h.update(rel.encode() + b"\0" + text.encode() + b"\0")
    return f"robofish_fmu_{h.hexdigest()[:12]}"


def write_package(dest: Path) -> str:
    """Write the private package under ``dest``; returns its name."""
    files = _package_files()
    pkg = package_name(files)
    for rel, text in files.items():
        path = dest / pkg / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return pkg


def private_imports(source: str, pkg: str) -> str:
    """A user's block module with its ``robofish`` import statements pointed at the private package
    ``pkg`` (found in the syntax tree: strings, comments and line numbers stay as they are).  The
    package's own files need none of this: they import themselves relatively."""
    lines = source.splitlines(keepends=True)
    for node in ast.walk(ast.parse(source)):
        own = [a.name == "robofish" or a.name.startswith("robofish.") for a in getattr(node, "names", ())]
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module and \
                (node.module == "robofish" or node.module.startswith("robofish.")):
            new = f"from {pkg}{node.module[len('robofish'):]} import"
            pattern = r"from\s+" + re.escape(node.module) + r"\s+import"
        elif isinstance(node, ast.Import) and any(own):  # import robofish[.x]: bind robofish to the package
            names = [f"{pkg} as {a.asname or 'robofish'}" if a.name == "robofish" else
                     f"{pkg}{a.name[len('robofish'):]} as {a.asname}" if mine and a.asname else
                     f"{pkg} as robofish, {pkg}{a.name[len('robofish'):]}" if mine else
                     a.name + (f" as {a.asname}" if a.asname else "") for a, mine in zip(node.names, own)]
            new = "import " + ", ".join(names)
            pattern = r"import\s+[\w.]+(\s+as\s+\w+)?(\s*,\s*[\w.]+(\s+as\s+\w+)?)*"
        else:
            continue
        i, c = node.lineno - 1, node.col_offset
        lines[i] = lines[i][:c] + re.sub(pattern, new, lines[i][c:], count=1)
    return "".join(lines)


def write_assembly(path: Path, dest: Path, pkg: str) -> str:
    """Copy the assembly, the files it extends and the block modules it imports from next to them
    into ``dest`` (one folder), so the FMU needs nothing outside itself; returns the top file's name.

    ``extends:`` lines are pointed at the copies (a shipped name or a ROBOFISH_PATH file would not
    resolve inside the FMU); the user's imported modules get their robofish import statements pointed
    at ``pkg`` (:func:`private_imports`), so their blocks register with the FMU's own copy."""
    from ..assembly import load_assembly
    from ..plugins import local_module

    diagram = load_assembly(path)
    dest.mkdir(parents=True, exist_ok=True)
    names = {}
    for f in reversed(diagram.files):  # the top file first: it keeps its own name
        stem, k = f.stem, 1
        while f"{stem}.yaml" in names.values():
            k, stem = k + 1, f"{f.stem}-{k + 1}"
        names[f] = f"{stem}.yaml"
    for upper, base in zip(diagram.files[1:], diagram.files):
        text = re.sub(r"^(extends\s*:\s*)[^#\n]*?(\s*(#.*)?)$", rf"\g<1>{names[base]}\g<2>",
                      upper.read_text(encoding="utf-8"), count=1, flags=re.M)
        (dest / names[upper]).write_text(text, encoding="utf-8")
    (dest / names[diagram.files[0]]).write_text(diagram.files[0].read_text(encoding="utf-8"), encoding="utf-8")
    for f in getattr(diagram, "component_files", ()):  # components (type: robofish) resolve beside the top file
        if not (dest / f.name).exists():
            (dest / f.name).write_text(f.read_text(encoding="utf-8"), encoding="utf-8")
    for module, folder, _ in diagram.imports:
        local = local_module(module, folder)
        for src in ([local] if local is not None and local.is_file() else
                    sorted(local.rglob("*.py")) if local is not None else []):
            target = dest / src.relative_to(local.parent)
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(private_imports(src.read_text(encoding="utf-8"), pkg), encoding="utf-8")
    return names[diagram.files[-1]]


# --------------------------------------------------------------------------------- the entry
ENTRY_TEMPLATE = Path(__file__).resolve().parent / "templates" / "entry.py.in"


def entry_source(title: str, pkg: str, face: str, cls: str, bases: str, config: dict, requires: dict) -> str:
    """The FMU's entry script (pythonfmu's slave class): templates/entry.py.in filled in."""
    template = string.Template(ENTRY_TEMPLATE.read_text(encoding="utf-8"))
    return template.substitute(title=repr(title), pkg=repr(pkg), face=face, cls=cls, bases=bases,
                               config=repr(config), requires=repr(requires))


#: the third-party modules the FMU imports at run time -> their distribution names
FMU_IMPORTS = {"numpy": "numpy", "scipy": "scipy", "networkx": "networkx", "yaml": "pyyaml", "numba": "numba"}


def host_requirements() -> dict[str, str]:
    """Import name -> requirement with robofish's own lower bound (from its package metadata)."""
    from ..extras import lower_bounds

    bounds = lower_bounds()
    return {mod: f"{dist}>={bounds[dist][0]}" if dist in bounds else dist for mod, dist in FMU_IMPORTS.items()}


def requirements_txt(requires: dict[str, str]) -> str:
    lines = ["# The host's Python (>= 3.10) needs these to run this robofish FMU: pip install -r requirements.txt"]
    for mod, req in requires.items():
        lines.append(req + ("    # optional: without it the FMU runs on numpy, about 300x slower" if mod == "numba" else ""))
    return "\n".join(lines) + "\n"


def add_documentation(fmu: Path, layout, config: dict, ident: str, fmi: int) -> None:
    """documentation/index.html: the interface and what the host needs (pythonfmu3 has no option for it)."""
    from . import interface
    from .native.xml import documentation

    y0 = np.zeros(layout.y_size)
    pose = interface.pose_of_state(layout, layout.initial_state())
    variables = interface.specs(layout, config["starts"], y0, pose, config["dt"], config["seed"])
    how = ("A Python-backed FMU (pythonfmu): the host needs Python >= 3.10 with the packages of "
           "resources/requirements.txt; in a C/C++ host the FMU loads the Python it was exported with (elsewhere set "
           "LD_PRELOAD to a libpython, PYTHONHOME and PYTHONPATH). "
           "robofish export-fmu --native makes an FMU that needs no Python.")
    meta = {"ident": ident, "description": config["description"], "how": how}
    with zipfile.ZipFile(fmu, "a", zipfile.ZIP_DEFLATED) as z:
        z.writestr("documentation/index.html", documentation(layout, variables, meta))


# ------------------------------------------------------------------------------ status shim
def python_runtime() -> dict[str, str]:
    """The Python this FMU is built with, for the status shim to start in a host without Python:
    its shared library (empty for a static build), its home and the site-packages (numpy & co.)."""
    import sysconfig

    lib = Path(sysconfig.get_config_var("LIBDIR") or "") / (sysconfig.get_config_var("INSTSONAME") or "")
    shared = bool(sysconfig.get_config_var("Py_ENABLE_SHARED")) and lib.is_file()
    paths = sysconfig.get_paths()
    site = list(dict.fromkeys([paths["purelib"], paths["platlib"]]))
    return {"RF_PYTHON_LIB": str(lib) if shared else "", "RF_PYTHON_HOME": sys.base_prefix,
            "RF_PYTHON_PATH": os.pathsep.join(site)}


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def compile_status_shim(dest: Path, fmi: int = 2) -> bool:
    """Compile the status shim (status_shim.c; for FMI 3 the source shim3.py writes from the FMI 3
    header fmpy ships) to ``dest`` with the system C compiler; False if there is no compiler."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if not cc:
        return False
    here = Path(__file__).resolve().parent
    include = [f"-I{here}"]
    src = here / "status_shim.c"
    if fmi == 3:
        from .native.builder import fmi_headers
        from .shim3 import shim_source

        headers = fmi_headers(3)
        src = dest.with_name("status_shim3.c")
        for name, text in headers.items():
            (dest.parent / name).write_text(text, encoding="utf-8")
        src.write_text(shim_source(headers["fmi3FunctionTypes.h"]), encoding="utf-8")
        include.append(f"-I{dest.parent}")
    python = [f"-D{k}={_c_string(v)}" for k, v in python_runtime().items()]
    proc = subprocess.run([cc, "-shared", "-fPIC", "-O2", *include, *python, "-o", str(dest), str(src), "-ldl"],
                          capture_output=True, text=True)
    if proc.returncode:
        warnings.warn(f"the status shim did not compile: {proc.stderr.strip()[:300]}")
    return proc.returncode == 0


def _installed_binaries(dist: str) -> Path | None:
    """The binaries folder of the *installed* pythonfmu/pythonfmu3 (not an FMU's embedded copy)."""
    from importlib import metadata

    try:
        path = Path(metadata.distribution(dist).locate_file(f"{dist}/resources/binaries"))
    except metadata.PackageNotFoundError:
        return None
    return path if path.is_dir() else None


def finish_binaries(fmu: Path, ident: str, dist: str, shim: bool, fmi: int = 2) -> bool:
    """Make sure the FMU has pythonfmu's binaries (a builder imported from an FMU's embedded copy
    of pythonfmu has none) and, on Linux, put the status shim in front.  Returns whether the shim
    went in."""
    with zipfile.ZipFile(fmu) as src:
        names = set(src.namelist())
    missing = {}
    binaries = _installed_binaries(dist)
    if binaries is not None:
        for f in list(binaries.rglob("*.so")) + list(binaries.rglob("*.dll")) + list(binaries.rglob("*.dylib")):
            arc = f"binaries/{f.parent.relative_to(binaries).as_posix()}/{ident}{f.suffix}"
            if arc not in names:
                missing[arc] = f
    so = f"binaries/{'linux64' if fmi == 2 else 'x86_64-linux'}/{ident}.so"
    with tempfile.TemporaryDirectory() as tmp:
        shim_so = Path(tmp) / "shim.so"
        shim = shim and (so in names or so in missing) and compile_status_shim(shim_so, fmi)
        if not missing and not shim:
            return False
        rebuilt = Path(tmp) / "fmu.zip"
        with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(rebuilt, "w", zipfile.ZIP_DEFLATED) as dst:
            for item in src.infolist():
                dst.writestr(so.replace(".so", "_pythonfmu.so") if shim and item.filename == so else item,
                             src.read(item))
            for arc, f in missing.items():
                dst.write(f, so.replace(".so", "_pythonfmu.so") if shim and arc == so else arc)
            if shim:
                dst.write(shim_so, so)
        shutil.copyfile(rebuilt, fmu)
    return bool(shim)


def drop_sources(fmu: Path) -> None:
    """Remove ``sources/``: pythonfmu3 ships its C++ sources without the buildDescription.xml FMI 3
    needs (``fmpy compile`` then fails with an IndexError), and they would not rebuild this binary (the
    status shim in front of pythonfmu's) anyway.  A Python-backed FMU declares no sources."""
    with zipfile.ZipFile(fmu) as src:
        if not any(n.startswith("sources/") for n in src.namelist()):
            return
        with tempfile.TemporaryDirectory() as tmp:
            rebuilt = Path(tmp) / "fmu.zip"
            with zipfile.ZipFile(rebuilt, "w", zipfile.ZIP_DEFLATED) as dst:
                for item in src.infolist():
                    if not item.filename.startswith("sources/"):
                        dst.writestr(item, src.read(item))
            shutil.copyfile(rebuilt, fmu)


def copy_block_files(layout, dest: Path) -> list[Path]:
    """Put the files of FMU blocks into an exported FMU's ``resources/assembly`` (``dest``, where
    the builder puts every YAML file of the chain side by side), at their path relative to the YAML."""
    copied: dict[Path, Path] = {}
    for name, b in layout.blocks.items():
        if not getattr(b, "structure_folder", False):
            continue
        rel = Path(b.structure["path"])
        if rel.is_absolute() or ".." in rel.parts:
            raise FmuBuildError(f"block '{name}': its FMU {b.file} travels inside the exported FMU only from the "
                                f"assembly's folder or below it (path: {rel})")
        target = dest / rel
        if copied.get(target, b.file) != b.file:
            raise FmuBuildError(f"block '{name}': two different FMU files are both named {rel}")
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(b.file, target)
        copied[target] = b.file
    return list(copied)


def build_fmu(assembly, out, fmi: int = 2, name: str | None = None, overrides=(), backend: str = "auto",
              dt: float = 1e-3, seed: int = 0, stop_time: float = 10.0, step_size: float = 0.01,
              status_shim: bool = True, events_at_step_end: bool = True, starts: dict | None = None) -> Path:
    """Export ``assembly`` (a path or shipped name) as ``out`` (an .fmu file); returns its path.

    ``status_shim`` (Linux): compile a small C front binary so refused calls return an error status
    (without it pythonfmu can only report a discard from doStep; see status_shim.h).
    ``events_at_step_end=False``: sample hits at the end of a communication step wait for the next
    doStep (see robofish.fmu_export.block_export).
    ``starts``: input start values (default: the forward swim, interface.SWIM_STARTS)."""
    if fmi not in (2, 3):
        raise FmuBuildError(f"--fmi {fmi}: choose 2 or 3")
    if backend not in BACKENDS:
        raise FmuBuildError(f"--backend {backend}: choose from {', '.join(BACKENDS)}")
    out = Path(out)
    if out.suffix != ".fmu":
        raise FmuBuildError(f"{out}: the output file must end in .fmu")
    check_writable(out)
    path = find_assembly(assembly)
    layout = load_layout(path, list(overrides))  # errors name the file and line before any build work
    ident = name or model_identifier(layout.diagram.name)
    if not C_IDENTIFIER.match(ident):
        raise FmuBuildError(f"--name {ident}: an FMU name must be a C identifier (letters, digits, _)")
    try:
        if fmi == 2:
            from pythonfmu import FmuBuilder
        else:
            from pythonfmu3 import FmuBuilder
    except ImportError as e:
        raise FmuBuildError(f"building an FMI {fmi} FMU needs {'pythonfmu' if fmi == 2 else 'pythonfmu3'} "
                            f"(pip install 'robofish[fmu]'): {e}") from None
    config = {"assembly": "", "overrides": list(overrides), "backend": backend, "dt": float(dt), "seed": int(seed),
              "description": f"robofish assembly {layout.diagram.name}: {layout.diagram.source and Path(layout.diagram.source).name}",
              "version": __version__, "stop_time": float(stop_time),
              "step_size": float(step_size), "events_at_step_end": bool(events_at_step_end),
              "starts": input_starts(layout, starts)}
    requires = host_requirements()
    with tempfile.TemporaryDirectory(prefix="robofish_fmu_") as tmp:
        stage = Path(tmp)
        pkg = write_package(stage)
        config["assembly"] = "assembly/" + write_assembly(path, stage / "assembly", pkg)
        copy_block_files(layout, stage / "assembly")  # FMU blocks' own FMUs travel along
        digest = hashlib.sha256(json.dumps([pkg, ident, fmi, config], sort_keys=True).encode())
        for f in sorted(p for p in (stage / "assembly").rglob("*") if p.is_file()):  # YAML, block modules, FMUs
            digest.update(f.read_bytes())
        entry = stage / f"{ident}_{digest.hexdigest()[:10]}.py"  # unique: FMUs in one process share sys.modules
        face, base = ("fmi2", "FishFmi2") if fmi == 2 else ("fmi3", "FishFmi3")
        # pythonfmu3 finds the class by a regex that wants "Fmi3Slave" among the written bases
        bases = f"_fmi.{base}" if fmi == 2 else f"_fmi.{base}, _fmi.Fmi3Slave"
        entry.write_text(entry_source(layout.diagram.name, pkg, face, ident, bases, config, requires), encoding="utf-8")
        (stage / "requirements.txt").write_text(requirements_txt(requires), encoding="utf-8")
        saved_path = list(sys.path)
        try:
            with atomic_path(out, ".fmu") as tmp_fmu:
                options = dict(canGetAndSetFMUstate=True, canSerializeFMUstate=True)
                if fmi == 3:
                    options = dict(canGetAndSetFMUState=True, canSerializeFMUState=True)
                try:
                    built_dir = stage / "built"  # pythonfmu3 takes only a folder as destination
                    built = FmuBuilder.build_FMU(entry, dest=built_dir, project_files=[stage / pkg, stage / "assembly", stage / "requirements.txt"],
                                                 **options)
                    shutil.copyfile(built, tmp_fmu)
                except RobofishError:
                    raise
                except Exception as e:  # pythonfmu reports build problems as assorted exceptions
                    raise FmuBuildError(f"{out}: pythonfmu could not build the FMU: {type(e).__name__}: {e}") from None
                add_documentation(tmp_fmu, layout, config, ident, fmi)
                shimmed = finish_binaries(tmp_fmu, ident, "pythonfmu" if fmi == 2 else "pythonfmu3",
                                          shim=status_shim, fmi=fmi)
                drop_sources(tmp_fmu)
                if status_shim and not shimmed:
                    warnings.warn("no C compiler: the FMU reports refused calls as a discard from doStep (and an "
                                  "OK from a refused set in FMI 3) instead of an error (install gcc; from Python, "
                                  "build_fmu(..., status_shim=False) silences this)")
        finally:
            sys.path[:] = saved_path
            for name, mod in list(sys.modules.items()):  # modules whose files were in the staging folder
                if str(getattr(mod, "__file__", None) or "").startswith(str(stage)) or name == entry.stem:
                    del sys.modules[name]
    return out
