"""modelDescription.xml (FMI 2.0 and 3.0), buildDescription.xml and the documentation page of a
native FMU, written from the interface's :class:`~robofish.fmu_export.interface.Spec` records."""
from __future__ import annotations

import html
from xml.etree.ElementTree import Element, SubElement, indent, tostring

from ..interface import model_structure
from . import model_exchange
from ..units import base_unit


def _num(x) -> str:
    return str(int(x)) if isinstance(x, int) else f"{float(x):.17g}"


def _units(root: Element, variables) -> None:
    names = sorted({v.unit for v in variables if v.unit not in ("", "1") and not v.integer})
    defs = SubElement(root, "UnitDefinitions")
    for u in names:
        node = SubElement(defs, "Unit", {"name": u})
        base = base_unit(u)
        if base:
            SubElement(node, "BaseUnit", base)


def _attrs(v, fmi: int) -> dict:
    """causality, variability, initial of one variable (outputs and locals are calculated)."""
    a = {"name": v.name, "causality": v.causality, "variability": v.variability}
    if v.causality in ("output", "local"):
        a["initial"] = "calculated"
    if v.description:
        a["description"] = v.description
    return a


def _values(v) -> dict:
    a = {}
    if v.start is not None and v.causality not in ("output", "local", "independent"):
        a["start"] = _num(int(v.start) if v.integer else v.start)
    if v.unit not in ("", "1") and not v.integer:
        a["unit"] = v.unit
    if v.min is not None:
        a["min"] = _num(int(v.min) if v.integer else v.min)
    if v.max is not None:
        a["max"] = _num(int(v.max) if v.integer else v.max)
    return a


def model_description(fmi: int, variables, deps: dict, meta: dict) -> str:
    """``deps``: {"outputs": channel -> input names, "initial": channel -> known names} (co-simulation
    only), or the positions of :func:`model_exchange.dependencies` (with Model Exchange).  ``meta``:
    ``kind`` (cs, me, both) and ``derivative_of`` (derivative's position -> its state's)."""
    ident = meta["ident"]
    kind = meta.get("kind", "cs")
    derivative_of = meta.get("derivative_of", {})
    root = Element("fmiModelDescription", {
        "fmiVersion": f"{fmi}.0", "modelName": ident, ("guid" if fmi == 2 else "instantiationToken"): meta["token"],
        "description": meta["description"], "generationTool": "robofish export-fmu --native",
        "version": meta.get("version", ""), "variableNamingConvention": "structured"})
    if fmi == 2:
        root.set("numberOfEventIndicators", "0")
        common = {"modelIdentifier": ident, "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true",
                  "canNotUseMemoryManagementFunctions": "true", "canBeInstantiatedOnlyOncePerProcess": "false",
                  "providesDirectionalDerivative": "true"}
        faces = []
        if kind in ("me", "both"):
            # completedIntegratorStepNotNeeded="false" (default): it checks the states stay finite
            faces.append(SubElement(root, "ModelExchange", {"modelIdentifier": ident, **common}))
        if kind in ("cs", "both"):
            faces.append(SubElement(root, "CoSimulation", {"modelIdentifier": ident,
                                                           "canHandleVariableCommunicationStepSize": "true", **common}))
        for face in faces:
            files = SubElement(face, "SourceFiles")
            for f in meta["sources"]:
                SubElement(files, "File", {"name": f})
    else:
        common = {"canGetAndSetFMUState": "true", "canSerializeFMUState": "true",
                  "canBeInstantiatedOnlyOncePerProcess": "false", "providesDirectionalDerivatives": "true",
                  "providesAdjointDerivatives": "true"}
        if kind in ("me", "both"):
            SubElement(root, "ModelExchange", {"modelIdentifier": ident, "needsCompletedIntegratorStep": "true", **common})
        if kind in ("cs", "both"):
            SubElement(root, "CoSimulation", {"modelIdentifier": ident, "canHandleVariableCommunicationStepSize": "true",
                                              **common, "hasEventMode": "false"})
    _units(root, variables)
    cats = SubElement(root, "LogCategories")
    SubElement(cats, "Category", {"name": "logStatusError", "description": "refused calls, naming variable and time"})
    SubElement(cats, "Category", {"name": "logModel", "description": "the build of the model an instance runs"})
    SubElement(root, "DefaultExperiment", {"startTime": "0", "stopTime": _num(meta["stop_time"]),
                                           "stepSize": _num(meta["step_size"])})
    mv = SubElement(root, "ModelVariables")
    for vr, v in enumerate(variables):
        a = _attrs(v, fmi)
        values = _values(v)
        if vr in derivative_of:  # FMI 2: the state's 1-based index; FMI 3: its value reference
            values["derivative"] = str(derivative_of[vr] + (1 if fmi == 2 else 0))
        if fmi == 2:
            el = SubElement(mv, "ScalarVariable", {**a, "valueReference": str(vr)})
            SubElement(el, "Integer" if v.integer else "Real", values)
        else:
            SubElement(mv, "Int32" if v.integer else "Float64", {**a, "valueReference": str(vr), **values})
    if kind == "cs":
        model_structure(root, fmi, [v.name for v in variables], deps)
    else:
        model_exchange.model_structure(root, fmi, variables, deps, derivative_of)
    indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(root, encoding="unicode") + "\n"


def build_description(ident: str, sources: list[str]) -> str:
    root = Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    cfg = SubElement(root, "BuildConfiguration", {"modelIdentifier": ident})
    fs = SubElement(cfg, "SourceFileSet", {"language": "C99"})
    for f in sources:
        SubElement(fs, "SourceFile", {"name": f})
    SubElement(cfg, "Library", {"name": "m"})
    indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(root, encoding="unicode") + "\n"


def _stepping(kind: str) -> str:
    cs = ("Co-simulation: each communication step runs fixed-step RK4 with the internal step <code>dt</code> "
          "(a parameter) plus a remainder, and the sampled blocks at their sample hits.")
    me = ("Model Exchange: the host integrates the continuous states (<code>der(...)</code> from the generated "
          "right-hand side); the sampled blocks are time events (<code>nextEventTime</code>).")
    return {"cs": cs, "me": me, "both": f"{me} {cs}"}[kind] + (
        " getDirectionalDerivative (FMI 3: and getAdjointDerivative) come from the exact tangent and adjoint code "
        "of the same graph.")


def documentation(layout, variables, meta: dict) -> str:
    """documentation/index.html: what the FMU is, its inputs and outputs, and how it was built."""
    rows = "\n".join(
        f"<tr><td>{html.escape(v.name)}</td><td>{v.causality}</td><td>{html.escape(v.unit)}</td>"
        f"<td>{'' if v.start is None else html.escape(str(v.start))}</td><td>{html.escape(v.description)}</td></tr>"
        for v in variables if v.causality in ("input", "output"))
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{html.escape(meta['ident'])}</title></head><body>
<h1>{html.escape(meta['ident'])}: {html.escape(meta['description'])}</h1>
<p>{html.escape(meta['how'])} {_stepping(meta.get('kind', 'cs'))}</p>
<p>The inputs start at the commands of the forward swim, so the default experiment shows the fish swimming.
Every block parameter is a parameter (vectors element-wise, <code>block.param[i]</code>), every block output
a local; <code>initial.*</code> set the rigid body's pose before initialisation.</p>
<table border="1"><tr><th>name</th><th>causality</th><th>unit</th><th>start</th><th>description</th></tr>
{rows}
</table></body></html>
"""
