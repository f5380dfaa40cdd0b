"""One block of an assembly as its own FMU (``robofish export-fmu ASSEMBLY --block NAME``), and
the parts of an assembly as flat assemblies of their own (for ``export-ssp --split``).

The block's FMU is built from a one-block assembly: its system inputs are the block's input ports
and its outputs the block's output ports, with the same names (a vector port ``v`` of size n
becomes ``v[0] .. v[n-1]``); its parameters carry the assembly's values as start values, and its
states live inside the FMU (saved with the FMU state).  A sampled block's FMU takes a sample due at
the end of a communication step at the start of the next one, on the inputs the host set for that
instant: stepped by an FMU block with ``step`` = the block's sample period, it gives the block's
own run exactly (see blocks/fmu_block.py).
"""
from __future__ import annotations

import math
import shutil
import tempfile
from pathlib import Path

import numpy as np
import yaml

from ..errors import RobofishError
from .interface import element_names
from ..diagram import Ref


def _plain(v):
    """Structure values as YAML can write them (tuples -> lists, numpy scalars -> numbers)."""
    if isinstance(v, (list, tuple)):
        return [_plain(e) for e in v]
    if isinstance(v, dict):
        return {str(k): _plain(e) for k, e in v.items()}
    return v.item() if isinstance(v, np.generic) else v


def _number(a):
    a = np.asarray(a, dtype=float)
    return float(a) if a.ndim == 0 else [float(v) for v in a.ravel()]


def _block_spec(layout, bname: str) -> dict:
    """type, structure and every parameter value (the assembly's, in the declared unit) of a block."""
    d, b = layout.diagram, layout.blocks[bname]
    structure = {k: _plain(v) for k, v in b.structure.items() if k != "folder"}
    if getattr(b, "structure_folder", False):  # files relative to the original YAML: made absolute
        structure["path"] = str(b.file)
    spec = {"type": type(b).__name__}
    if structure:
        spec["structure"] = structure
    params = {}
    for p in b.params:
        value = d.param_values.get((bname, p.name), p.default)
        params[p.name] = _number(value[0] if p.scalar and np.ndim(value) else value)
    if params:
        spec["params"] = params
    return spec


def _start_signals(layout) -> np.ndarray:
    """Every signal at t = 0 before any sample (numpy path, nothing compiled)."""
    from ..simulator import Simulator

    return Simulator(layout, batch=1, backend="numpy").Y[0]


def part_assembly(layout, keep: list[str], name: str, extra_inputs=None, extra_outputs=None) -> dict:
    """A flat assembly (a dict for YAML) of the blocks ``keep`` with their wiring among themselves,
    the original system inputs and outputs that touch only them, and extra ones:
    ``extra_inputs`` {name: (dest Ref, unit, start)}, ``extra_outputs`` {name: (source Ref, unit)}."""
    d = layout.diagram
    keep_set = set(keep)
    out = {"name": name, "description": f"part of {d.name}: {', '.join(keep)}",
           "blocks": {b: _block_spec(layout, b) for b in keep}, "connections": {}, "inputs": {}, "outputs": {},
           "initial": {}}
    for c in d.connections:
        if c.source.block in keep_set and c.dest.block in keep_set:
            out["connections"][str(c.dest)] = str(c.source)
    for iname, si in d.inputs.items():
        if si.to.block in keep_set:
            spec = {"to": str(si.to), "unit": si.unit, "start": si.start}
            spec.update({k: getattr(si, k) for k in ("min", "max") if math.isfinite(getattr(si, k))})
            if si.description:
                spec["description"] = si.description
            out["inputs"][iname] = spec
    for iname, (ref, unit, start) in (extra_inputs or {}).items():
        out["inputs"][iname] = {"to": str(ref), "unit": unit, "start": float(start)}
    for oname, so in d.outputs.items():
        if so.source.block in keep_set:
            out["outputs"][oname] = {"from": str(so.source), "unit": so.unit, "description": so.description}
    for oname, (ref, unit) in (extra_outputs or {}).items():
        out["outputs"][oname] = {"from": str(ref), "unit": unit}
    for (bname, sname), value in d.initial_values.items():
        if bname in keep_set:
            out["initial"][f"{bname}.{sname}"] = _number(value)
    return {k: v for k, v in out.items() if v != {}}


def block_assembly(layout, bname: str) -> dict:
    """The one-block assembly of ``bname``: system inputs and outputs named as its ports."""
    if bname not in layout.blocks:
        raise RobofishError(f"--block {bname}: no such block (blocks: {', '.join(layout.blocks)})")
    b = layout.blocks[bname]
    y0 = _start_signals(layout)
    inputs, outputs = {}, {}
    for p in b.inputs:
        src = layout.in_source[(bname, p.name)]
        for i, n in enumerate(element_names(p.name, p.size, p.scalar)):
            inputs[n] = (Ref(bname, p.name, i, i + 1), p.unit, float(y0[src + i]))
    for q in b.outputs:
        for i, n in enumerate(element_names(q.name, q.size, q.size == 1)):
            outputs[n] = (Ref(bname, q.name, i, i + 1), q.unit)
    spec = part_assembly(layout, [bname], f"{layout.diagram.name}-{bname}", inputs, outputs)
    spec["description"] = f"block {bname} ({type(b).__name__}) of {layout.diagram.name}"
    spec.pop("connections", None)
    spec["outputs"] = {n: {"from": str(r), "unit": u} for n, (r, u) in outputs.items()}
    spec["inputs"] = {n: {"to": str(r), "unit": u, "start": s} for n, (r, u, s) in inputs.items()}
    return spec


def write_yaml(spec: dict, path: Path) -> Path:
    path.write_text("# generated by robofish (a part of an assembly); values in the declared units\n"
                    + yaml.safe_dump(spec, sort_keys=False, default_flow_style=None, width=110), encoding="utf-8")
    return path


def export_block(assembly, bname: str, out, fmi: int = 2, name: str | None = None, overrides=(),
                 backend: str = "auto", dt: float = 1e-3, stop_time: float = 10.0,
                 step_size: float | None = None, layout=None, native: bool = False) -> Path:
    """Write block ``bname`` of ``assembly`` as the FMU ``out``; an FMU block's own file is copied."""
    from ..assembly import load_layout
    from .builder import build_fmu
    from .interface import model_identifier

    layout = layout or load_layout(assembly, list(overrides))
    spec = block_assembly(layout, bname)
    b = layout.blocks[bname]
    out = Path(out)
    if hasattr(b, "fmu_names"):  # an FMU block: its FMU is the part
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(b.file, out)
        return out
    if step_size is None:
        step_size = b.sample[0] if b.sample else 0.01
    with tempfile.TemporaryDirectory(prefix="robofish_block_") as tmp:
        path = write_yaml(spec, Path(tmp) / f"{model_identifier(bname)}.yaml")
        if native:
            from .native.builder import build_native_fmu

            return build_native_fmu(path, out, fmi=fmi, name=name or model_identifier(bname), dt=dt,
                                    stop_time=stop_time, step_size=step_size, events_at_step_end=False)
        return build_fmu(path, out, fmi=fmi, name=name or model_identifier(bname), backend=backend, dt=dt,
                         stop_time=stop_time, step_size=step_size, events_at_step_end=False)
