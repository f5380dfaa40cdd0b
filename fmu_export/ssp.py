"""``robofish export-ssp ASSEMBLY -o System.ssp [--split NAME ...]``: the assembly as an SSP 1.0
archive (``SystemStructure.ssd`` + ``resources/*.fmu``) that ecos and fmpy's SSP runner simulate.

Components: every FMU block's own FMU, one FMU per block named with ``--split`` (exported like
``export-fmu --block``), and ``fish``, the FMU of all the other blocks.  A wire between two
components becomes an SSD connection, element by element: the fish FMU gets one input per element
of a fish input fed by another component (named after that input, ``mux.O3`` or ``cpg.O[0]``) and
one output per element another component reads (named after the reading port, ``ctrl.yaw``).  Each
component carries its own parameter set, named ``--parameter-set`` (default ``assembly``), bound
inside its ``<ssd:Component>`` with the FMU's own variable names (ecos ignores a system-level
binding): the assembly's parameter values, and the start values of the system inputs it takes --
the FMU's own defaults (the forward swim of ``robofish.fmu_export.interface.SWIM_STARTS``, as
``export-fmu``), so the system under its own parameter set does what the FMUs do alone.  Each
connector and each bound value carries the type of its FMU variable (``ssc:Integer``/``ssv:Integer``
for an Integer port or a switch parameter, Boolean likewise), read from the component's
modelDescription.  ``--native`` builds the fish and the split parts as native (C) FMUs.

A co-simulation master steps all components at once and passes outputs on after each step
(Jacobi), so an FMU output the next component reads arrives one communication step later.  An
FMU block whose outputs depend only on its state (no input among their declared dependencies)
runs that way inside robofish too, so the SSP gives robofish's own run; for an output that depends
on its inputs (read after the step in robofish) the SSP lags one step (see blocks/fmu_block.py).
"""
from __future__ import annotations

import math
import tempfile
import time
import zipfile
from pathlib import Path
from xml.dom import minidom
from xml.etree.ElementTree import Element, SubElement, tostring

import numpy as np

from ..errors import RobofishError
from .interface import element_names
from ..diagram import Ref

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
FISH = "fish"


def add_arguments(p):
    from ..simulator import BACKENDS

    p.add_argument("assembly", help="assembly YAML file or shipped name")
    p.add_argument("-o", "--out", required=True, metavar="FILE.ssp", help="SSP archive to write")
    p.add_argument("--split", nargs="*", default=[], metavar="NAME", help="blocks exported as FMUs of their own")
    p.add_argument("--set", nargs="*", action="extend", default=[], metavar="block.param=V", help="parameter values (into the parameter set)")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=2, help="FMI version of the exported FMUs (default 2)")
    p.add_argument("--native", action="store_true",
                   help="the fish and the split parts as native FMUs (the diagram compiled to C, no Python in the host)")
    p.add_argument("--backend", choices=BACKENDS, default="auto", help="backend inside the Python-backed FMUs (default auto)")
    p.add_argument("--dt", type=float, default=1e-3, help="internal step of the fish FMU [s] (default 0.001)")
    p.add_argument("--stop-time", type=float, default=10.0, help="DefaultExperiment stop time [s] (default 10)")
    p.add_argument("--parameter-set", default="assembly", help="name of the parameter sets (default assembly)")


def run(args) -> int:
    t0 = time.perf_counter()
    info = export_ssp(args.assembly, args.out, split=args.split, overrides=args.set, fmi=args.fmi,
                      backend=args.backend, dt=args.dt, stop_time=args.stop_time, parameter_set=args.parameter_set,
                      native=args.native)
    kind = "native " if args.native else ""
    print(f"wrote {args.out} ({len(info['components'])} {kind}components: {', '.join(info['components'])}; "
          f"{info['connections']} connections; parameter set '{args.parameter_set}'; {time.perf_counter() - t0:.1f} s)")
    return 0


# ------------------------------------------------------------------------------- the parts
def _fmu_names(block, kind: str, port: str) -> list[str]:
    """The FMU variable names of one port of a component's block (FMU block: the FMU's own)."""
    if hasattr(block, "fmu_names"):
        return block.fmu_names(kind, port)
    p = block.port(kind, port)
    return element_names(p.name, p.size, p.scalar if kind == "input" else p.size == 1)


def plan(layout, split=()) -> dict:
    """Components, the fish part's extra inputs/outputs, the connections and the bound values."""
    from .block_export import _start_signals
    from .interface import input_starts

    d = layout.diagram
    u0 = input_starts(layout)  # the system inputs' start values as the fish FMU has them
    for name in split:
        if name not in layout.blocks:
            raise RobofishError(f"--split {name}: no such block (blocks: {', '.join(layout.blocks)})")
    parts = [b for b, blk in layout.blocks.items() if hasattr(blk, "fmu_names")]  # FMU blocks
    parts += [b for b in split if b not in parts]
    rest = [b for b in layout.blocks if b not in parts]
    if not rest:
        raise RobofishError("export-ssp: every block is split off; leave the fish at least one block")

    def owner(block):
        return FISH if block in rest else block

    y0 = _start_signals(layout)
    extra_in, extra_out, links = {}, {}, []
    for c in d.connections:
        src, dst = owner(c.source.block), owner(c.dest.block)
        if src == dst:
            continue
        db = layout.blocks[c.dest.block]
        dport = db.port("input", c.dest.port)
        dnames = (element_names(f"{c.dest.block}.{c.dest.port}", dport.size, dport.scalar) if dst == FISH
                  else _fmu_names(db, "input", c.dest.port))
        sb = layout.blocks[c.source.block]
        sport = sb.port("output", c.source.port)
        s0 = c.source.start or 0
        if src == FISH:
            snames = []
            for i, n in enumerate(element_names(f"{c.dest.block}.{c.dest.port}", dport.size, dport.scalar)):
                ref = Ref(c.source.block, c.source.port, s0 + i, s0 + i + 1)
                extra_out[n] = (ref, sport.unit)
                snames.append(n)
        else:
            snames = _fmu_names(sb, "output", c.source.port)[s0:s0 + dport.size]
        if dst == FISH:
            off = layout.out_offset[(c.source.block, c.source.port)] + s0
            for i, n in enumerate(dnames):
                extra_in[n] = (Ref(c.dest.block, c.dest.port, i, i + 1), dport.unit, float(y0[off + i]))
        links += [(src, s, dst, t) for s, t in zip(snames, dnames)]
    bound = {FISH: {}, **{p: {} for p in parts}}
    par = layout.default_params()
    for (bname, pname), off in layout.par_offset.items():
        comp = owner(bname)
        b = layout.blocks[bname]
        decl = b.param(pname)
        values = par[off:off + decl.size]
        if comp != FISH and hasattr(b, "fmu_names"):
            names = b.fmu_names("param", pname)
        else:
            names = element_names(f"{bname}.{pname}", decl.size, decl.scalar)
        bound[comp].update(zip(names, map(float, values)))
    for iname, si in d.inputs.items():
        comp = owner(si.to.block)
        if comp == FISH:
            bound[FISH][iname] = u0[iname]
        else:  # a split part takes the system input's start value on its own input
            b = layout.blocks[si.to.block]
            names = _fmu_names(b, "input", si.to.port)
            scale = layout.input_scale[iname]
            bound[comp][names[si.to.start or 0]] = u0[iname] * scale
    return {"parts": parts, "rest": rest, "extra_in": extra_in, "extra_out": extra_out, "links": links,
            "bound": bound}


# ------------------------------------------------------------------------------- the SSD
def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


#: FMI variable type -> SSP type (SystemStructureCommon)
SSP_TYPES = {"Real": "Real", "Float64": "Real", "Float32": "Real", "Integer": "Integer", "Boolean": "Boolean",
             "String": "String", "Enumeration": "Integer",
             **{t: "Integer" for t in ("Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64")}}


def fmu_types(fmu) -> dict[str, str]:
    """{variable name: SSP type} of an FMU's scalar variables (SSP 1.0 connectors are scalars: an
    FMI 3 array variable has none)."""
    from fmpy import read_model_description

    return {v.name: SSP_TYPES.get(v.type, "Real") for v in read_model_description(str(fmu), validate=False).modelVariables
            if not getattr(v, "shape", ())}


def _value(kind: str, value: float) -> str:
    if kind == "Boolean":
        return "true" if value else "false"
    if kind == "Integer":
        return str(int(round(value)))
    return repr(float(value))


def ssd_xml(name: str, components: dict, links, bound: dict, parameter_set: str, stop_time: float) -> bytes:
    """``components``: name -> (resource path, [(connector, kind)], {variable: SSP type})."""
    from xml.etree.ElementTree import register_namespace

    for k, v in NS.items():
        register_namespace(k, v)
    root = Element(_q("ssd", "SystemStructureDescription"), {"version": "1.0", "name": name})
    system = SubElement(root, _q("ssd", "System"), {"name": name})
    elements = SubElement(system, _q("ssd", "Elements"))
    for comp, (source, connectors, types) in components.items():
        el = SubElement(elements, _q("ssd", "Component"),
                        {"name": comp, "source": source, "type": "application/x-fmu-sharedlibrary"})
        if connectors:
            cons = SubElement(el, _q("ssd", "Connectors"))
            for cname, kind in connectors:
                c = SubElement(cons, _q("ssd", "Connector"), {"name": cname, "kind": kind})
                SubElement(c, _q("ssc", types.get(cname, "Real")))
        if bound.get(comp):
            pvs = SubElement(SubElement(SubElement(el, _q("ssd", "ParameterBindings")), _q("ssd", "ParameterBinding")),
                             _q("ssd", "ParameterValues"))
            pset = SubElement(pvs, _q("ssv", "ParameterSet"), {"version": "1.0", "name": parameter_set})
            params = SubElement(pset, _q("ssv", "Parameters"))
            for pname, value in bound[comp].items():
                p = SubElement(params, _q("ssv", "Parameter"), {"name": pname})
                kind = types.get(pname, "Real")
                SubElement(p, _q("ssv", kind), {"value": _value(kind, value)})
    if links:
        conns = SubElement(system, _q("ssd", "Connections"))
        for src, s, dst, t in links:
            SubElement(conns, _q("ssd", "Connection"),
                       {"startElement": src, "startConnector": s, "endElement": dst, "endConnector": t})
    SubElement(root, _q("ssd", "DefaultExperiment"), {"startTime": "0", "stopTime": f"{stop_time:g}"})
    return minidom.parseString(tostring(root)).toprettyxml(indent="  ", encoding="UTF-8")


def export_ssp(assembly, out, split=(), overrides=(), fmi: int = 2, backend: str = "auto", dt: float = 1e-3,
               stop_time: float = 10.0, parameter_set: str = "assembly", native: bool = False) -> dict:
    """Write the SSP archive ``out``; returns {components, connections}."""
    from ..assembly import load_layout
    from .block_export import export_block, part_assembly, write_yaml
    from .builder import build_fmu, model_identifier
    from ..io import atomic_path, check_writable

    out = Path(out)
    if out.suffix != ".ssp":
        raise RobofishError(f"{out}: the output file must end in .ssp")
    check_writable(out)
    layout = load_layout(assembly, list(overrides))
    p = plan(layout, split)
    name = model_identifier(layout.diagram.name)
    components = {}
    with tempfile.TemporaryDirectory(prefix="robofish_ssp_") as tmp:
        stage = Path(tmp)
        fish_spec = part_assembly(layout, p["rest"], f"{layout.diagram.name}-fish", p["extra_in"], p["extra_out"])
        fish_yaml = write_yaml(fish_spec, stage / "fish.yaml")
        fish_fmu = stage / "resources" / f"{name}.fmu"
        fish_fmu.parent.mkdir()
        if native:
            from .native.builder import build_native_fmu

            build_native_fmu(fish_yaml, fish_fmu, fmi=fmi, name=name, dt=dt, stop_time=stop_time)
        else:
            build_fmu(fish_yaml, fish_fmu, fmi=fmi, name=name, backend=backend, dt=dt, stop_time=stop_time)
        fish_ports = [(n, "input") for n in p["extra_in"]] + [(n, "output") for n in fish_spec.get("outputs", {})]
        components[FISH] = (f"resources/{fish_fmu.name}", fish_ports, fmu_types(fish_fmu))
        for part in p["parts"]:
            b = layout.blocks[part]
            fmu = stage / "resources" / f"{model_identifier(part)}.fmu"
            export_block(assembly, part, fmu, fmi=fmi, backend=backend, dt=b.sample[0] if b.sample else dt,
                         stop_time=stop_time, layout=layout, native=native)
            types = fmu_types(fmu)
            ports = [(n, "input") for inp in b.inputs for n in _fmu_names(b, "input", inp.name)
                     if any(l[2] == part and l[3] == n for l in p["links"])]
            ports += [(n, "output") for o in b.outputs for n in _fmu_names(b, "output", o.name)]
            for n, kind in ports:
                if n not in types and any(l[0 if kind == "output" else 2] == part and l[1 if kind == "output" else 3] == n
                                          for l in p["links"]):
                    raise RobofishError(f"export-ssp: {part}.{n} is an element of an FMI 3 array; SSP 1.0 "
                                        f"connectors are scalars, so an array port cannot be wired between components")
            ports = [(n, kind) for n, kind in ports if n in types]  # (an unwired array output has no connector)
            components[part] = (f"resources/{fmu.name}", ports, types)
        xml = ssd_xml(name, components, p["links"], p["bound"], parameter_set, stop_time)
        with atomic_path(out, ".ssp") as tmp_out:
            with zipfile.ZipFile(tmp_out, "w", zipfile.ZIP_DEFLATED) as z:
                z.writestr("SystemStructure.ssd", xml)
                for f in sorted((stage / "resources").glob("*.fmu")):
                    z.write(f, f"resources/{f.name}")
    return {"components": list(components), "connections": len(p["links"])}
