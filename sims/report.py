"""``robofish report``: rerun Section IV (every scenario and preset sweep) for the printed and the
calibrated parameter sets; write ``report/index.html`` with the figures beside a table of the
paper's claims, each marked reproduced / not reproduced.

The report is written into a hidden sibling directory and moved into place at the end, so an
interrupted or failed run leaves the previous report untouched.
"""
from __future__ import annotations

import html
import json
import math
import time
from pathlib import Path

import numpy as np

from . import scenarios as S
from . import sweep as W
from .metrics import METRICS

ROOT = Path(__file__).resolve().parent.parent
PRINTED = "robofish"
CALIBRATED = "robofish-calibrated"
CALIBRATION_DOC = ROOT / "docs" / "calibration.md"
CALIBRATION_JSON = ROOT / "sims" / "calibration_result.json"
QUICK_SCENARIO_S = 15.0


def parameter_sets(names=None) -> list[tuple[str, str]]:
    """(label, assembly) pairs: the printed set, and the calibrated one when it is shipped."""
    from ..assembly import find_assembly, list_assemblies

    if names:
        for n in names:
            find_assembly(n)  # a clear error for an unknown assembly
        return [(Path(n).stem, n) for n in names]
    sets = [("printed (Table III)", PRINTED)]
    if CALIBRATED in list_assemblies():
        sets.append(("calibrated", CALIBRATED))
    return sets


def _fmt(v, unit=""):
    if v is None:
        return ""
    if isinstance(v, str):
        return v
    if not math.isfinite(v):
        return "n/a" if math.isnan(v) else "inf"
    return f"{v:.3g}" + (f" {unit}" if unit else "")


def _verdict(v):
    cls = "ok" if v == "reproduced" else "no"
    return f'<td class="{cls}">{v}</td>'


def run_all(sets, quick: bool, progress: bool):
    """Scenario runs and sweep results per parameter set, and the wall time of each."""
    from tqdm import tqdm

    names = sorted(S.list_scenarios(), key=lambda n: _figure_key(S.load_scenario(n).figure))
    scen = {name: S.load_scenario(name) for name in names}
    out = {}
    for label, asm in sets:
        t0 = time.perf_counter()
        runs = {}
        for name in tqdm(names, desc=f"scenarios ({label})", disable=not progress, leave=False):
            sc = scen[name]
            runs[name] = S.run_scenario(sc, asm, label=label, strict=False,
                                        duration=min(sc.duration, QUICK_SCENARIO_S) if quick else None)
        t1 = time.perf_counter()
        parts = [p for name in W.PRESETS for p in W.preset(name, quick)]
        sweeps = W.run_parts(parts, asm, duration=W.DURATION[quick], progress=progress)
        t2 = time.perf_counter()
        out[label] = dict(assembly=asm, runs=runs, sweeps=sweeps, trends=W.evaluate_trends(sweeps),
                          wall_scenarios=t1 - t0, wall_sweeps=t2 - t1,
                          members=sum(len(p.members()) for p in parts))
    return scen, out


def _figure_key(fig: str):
    """'Fig. 9 (b)' -> (9, 'b'): claims and scenarios in the paper's order."""
    import re
    m = re.match(r"\D*(\d+)\s*(?:\((\w))?", fig)
    return (int(m.group(1)), m.group(2) or "") if m else (99, fig)


def _claims_rows(scen, results) -> list[dict]:
    """One row per claim: its figure, target, the paper's measured value and each set's value."""
    labels = list(results)
    rows = []
    for name, sc in scen.items():
        for i, c in enumerate(results[labels[0]]["runs"][name].claims):
            row = dict(figure=sc.figure, source=f"scenario {name}", claim=c["claim"], target=c["target"],
                       measured=_fmt(c["measured"], c["unit"]) if c["measured"] is not None else "")
            for lab in labels:
                cc = results[lab]["runs"][name].claims[i]
                row[lab] = (_fmt(cc["model"], cc["unit"]), cc["verdict"])
            rows.append(row)
    first = results[labels[0]]["trends"]
    for i, c in enumerate(first):
        row = dict(figure=c["figure"], source="sweep", claim=c["claim"], target=c["target"], measured="")
        for lab in labels:
            cc = results[lab]["trends"][i]
            row[lab] = (cc["shown"], cc["verdict"])
        rows.append(row)
    return sorted(rows, key=lambda r: _figure_key(r["figure"]))


def claims_markdown(rows, labels) -> str:
    """The claims table as Markdown (for the README / docs)."""
    head = "| figure | paper's claim | target | measured (paper) | " + " | ".join(labels) + " |"
    out = [head, "|" + "---|" * (4 + len(labels))]
    for r in rows:
        cells = " | ".join(f"{r[lab][0]} **{r[lab][1]}**" if r[lab][1] == "reproduced" else f"{r[lab][0]} {r[lab][1]}"
                           for lab in labels)
        out.append(f"| {r['figure']} | {r['claim'].replace('|', '&#124;')} | {r['target'].replace('|', '&#124;')} | "
                   f"{r['measured']} | {cells} |")
    return "\n".join(out) + "\n"


def _copy_images(text: str, src_dir: Path, dest: Path) -> None:
    """Images a Markdown page links relatively (``![..](fig.png)``) go along, so its links work."""
    import re
    import shutil

    for ref in re.findall(r"!\[[^\]]*\]\(([^)\s]+)", text):
        src = (src_dir / ref).resolve()
        if "://" in ref or ref.startswith("/") or ".." in Path(ref).parts or not src.is_file():
            continue
        (dest / ref).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dest / ref)


def _markdown(text: str) -> str:
    try:
        from markdown_it import MarkdownIt
        return MarkdownIt("commonmark").enable("table").render(text)
    except ImportError:  # pragma: no cover
        return f"<pre>{html.escape(text)}</pre>"


CSS = """body{font-family:system-ui,sans-serif;max-width:1250px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;font-size:13px;margin:1em 0}td,th{border:1px solid #ccc;padding:3px 6px;
vertical-align:top}th{background:#f2f2f2}td.ok{background:#d9f2d9}td.no{background:#f8d7d7}
img{max-width:100%;border:1px solid #eee}.row{display:flex;gap:8px;flex-wrap:wrap}.row figure{flex:1;
min-width:420px;margin:0}figcaption{font-size:12px;color:#555}.note{background:#fff8e1;padding:.6em 1em;
border-left:4px solid #f0c040}code{background:#f4f4f4}"""


def write_report(tmp: Path, scen, results, quick: bool, started: float) -> None:
    """Figures, data and the page; ``started``: the command's ``time.perf_counter()`` at its start, so
    that the page's total is the command's (the figures included)."""
    labels = list(results)
    slug = {lab: "".join(ch if ch.isalnum() else "-" for ch in results[lab]["assembly"]) for lab in labels}
    # figures
    for name in scen:
        for lab in labels:
            S.plot_scenario([results[lab]["runs"][name]], tmp / f"{name}-{slug[lab]}.png")
    sweep_figs, skipped = [], {}
    for k, pr in enumerate(results[labels[0]]["sweeps"]):
        prs = [results[lab]["sweeps"][k] for lab in labels]
        keep, skipped[pr.part.name] = W.plotted_metrics(prs)
        for m in keep:
            fn = f"sweep-{pr.part.name}-{m}.png"
            W.plot_part(prs, m, tmp / fn, labels, [results[lab]["assembly"] for lab in labels])
            sweep_figs.append((pr.part, m, fn))
    # data
    from ..io import write_csv
    for lab in labels:
        for pr in results[lab]["sweeps"]:
            write_csv(tmp / f"sweep-{pr.part.name}-{slug[lab]}.csv", W.table_csv(pr))
    rows = _claims_rows(scen, results)
    (tmp / "claims.json").write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
    (tmp / "claims.md").write_text(claims_markdown(rows, labels), encoding="utf-8")

    def claims_table(filter_fig=None):
        sel = [r for r in rows if filter_fig is None or r["figure"] == filter_fig]
        if not sel:
            return ""
        head = "".join(f"<th>{html.escape(lab)}</th><th>verdict</th>" for lab in labels)
        h = [f"<table><tr><th>figure</th><th>paper's claim</th><th>target</th><th>measured (paper)</th>{head}</tr>"]
        for r in sel:
            cells = "".join(f"<td>{html.escape(r[lab][0])}</td>{_verdict(r[lab][1])}" for lab in labels)
            h.append(f"<tr><td>{html.escape(r['figure'])}</td><td>{html.escape(r['claim'])}</td>"
                     f"<td>{html.escape(r['target'])}</td><td>{html.escape(r['measured'])}</td>{cells}</tr>")
        return "\n".join(h) + "</table>"

    counts = {lab: sum(r[lab][1] == "reproduced" for r in rows) for lab in labels}
    wall = time.perf_counter() - started  # everything but this page's own few milliseconds
    simulated = sum(results[lab]["wall_scenarios"] + results[lab]["wall_sweeps"] for lab in labels)
    h = [f"<!doctype html><html><head><meta charset='utf-8'><title>robofish: Section IV reproduced</title>"
         f"<style>{CSS}</style></head><body>",
         "<h1>robofish vs. the paper's Section IV</h1>",
         f"<p>Every scenario of <code>sims/scenarios/</code> and every preset sweep (fig7, fig8, fig9b) run for "
         + ", ".join(f"<b>{html.escape(lab)}</b> (<code>assemblies/{results[lab]['assembly']}.yaml</code>)"
                     for lab in labels) + ". "
         f"{'<b>Quick mode</b>: coarse grids, 15 s runs - trends only indicative. ' if quick else ''}"
         f"Total run time {wall:.0f} s wall ({simulated:.0f} s simulating, {wall - simulated:.0f} s loading, "
         f"drawing and writing).</p>",
         "<p>" + "; ".join(f"{html.escape(l)}: {counts[l]} of {len(rows)} claims reproduced" for l in labels) + ".</p>",
         "<p class='note'>How claims are judged: a value claim is reproduced within the stated relative tolerance "
         "of the paper's <i>simulated</i> value; a sign/threshold claim uses the sensor accuracy the paper states "
         "(IMU 1-2 deg, gyro 0.5 deg/s) as the smallest measurable effect; a trend claim uses the median over grid "
         "slices of Spearman's rank correlation between the axis and the metric (|rho| >= 0.8), and 'constant' means "
         "a median relative variation <= 20 %. Speeds are cycle averages over whole beats of the steady window "
         "(see <code>sims/metrics.py</code>).</p>"]
    if len(labels) == 1:
        h.append("<p class='note'>No calibrated parameter set (<code>assemblies/robofish-calibrated.yaml</code>) "
                 "is shipped yet: only the printed parameters are shown.</p>")
    h += ["<h2>All claims</h2>", claims_table()]
    timing = "".join(f"<tr><td>{html.escape(l)}</td><td>{len(scen)}</td><td>{results[l]['wall_scenarios']:.1f}</td>"
                     f"<td>{results[l]['members']}</td><td>{results[l]['wall_sweeps']:.1f}</td></tr>" for l in labels)
    h.append("<h3>Run time</h3><table><tr><th>parameter set</th><th>scenarios</th><th>wall [s]</th>"
             f"<th>sweep members (one batch)</th><th>wall [s]</th></tr>{timing}</table>")
    h.append("<h2>Scenarios (one per experiment)</h2>")
    for name, sc in scen.items():
        h.append(f"<h3>{html.escape(sc.figure)}: {html.escape(sc.title)}</h3><p>{html.escape(sc.description)} "
                 f"<i>(sims/scenarios/{name}.yaml)</i></p><div class='row'>")
        for lab in labels:
            h.append(f"<figure><img src='{name}-{slug[lab]}.png'><figcaption>{html.escape(lab)}</figcaption></figure>")
        h.append("</div>")
        for lab in labels:
            if results[lab]["runs"][name].failure:
                h.append(f"<p class='note'>{html.escape(lab)}: {html.escape(results[lab]['runs'][name].failure)}"
                         "; its metrics are n/a.</p>")
        mt = "".join(f"<th>{html.escape(l)}</th>" for l in labels)
        h.append(f"<table><tr><th>metric</th><th>unit</th>{mt}</tr>")
        for m in results[labels[0]]["runs"][name].metrics:
            vals = "".join(f"<td>{_fmt(results[l]['runs'][name].metrics[m])}</td>" for l in labels)
            h.append(f"<tr><td>{m}</td><td>{METRICS[m][0]}</td>{vals}</tr>")
        h.append("</table>")
        h.append(claims_table(sc.figure))
    h.append("<h2>Sweeps (the paper's grids, one batch per parameter set)</h2>")
    done = set()
    for part, m, fn in sweep_figs:
        if part.name not in done:
            done.add(part.name)
            axes = ", ".join(f"{k} = {v[0]:g}..{v[-1]:g} ({len(v)})" for k, v in part.axes.items())
            fixed = ", ".join(f"{k} = {v:g}" for k, v in part.fixed.items())
            h.append(f"<h3>{html.escape(part.title)}</h3><p>grid {axes}{'; ' + fixed if fixed else ''}; "
                     f"{W.DURATION[quick]:g} s per member.  CSV: "
                     + ", ".join(f"<a href='sweep-{part.name}-{slug[l]}.csv'>{html.escape(l)}</a>" for l in labels)
                     + "</p>")
            k = [pr.part.name for pr in results[labels[0]]["sweeps"]].index(part.name)
            for lab in labels:
                t = results[lab]["sweeps"][k].table
                nf, steady = int(t["failed"].sum()), float(np.isfinite(t["t_steady"]).mean())
                h.append(f"<p>{html.escape(lab)}: {100 * steady:.0f} % of the members reached a steady state"
                         + (f"; <b>{nf} diverged</b> (metrics n/a)" if nf else "") + ".</p>")
            if skipped[part.name]:
                h.append(f"<p>Not plotted (zero or constant at every grid point): {', '.join(skipped[part.name])}.</p>")
            fig = part.title.split(":")[0]
            h.append(claims_table(fig) if fig not in {sc.figure for sc in scen.values()} else "")
        h.append(f"<figure><img src='{fn}'><figcaption>{m}: {METRICS[m][1]}</figcaption></figure>")
    h.append("<h2>Calibration</h2>")
    if CALIBRATION_DOC.is_file():
        text = CALIBRATION_DOC.read_text(encoding="utf-8")
        _copy_images(text, CALIBRATION_DOC.parent, tmp)
        h.append(_markdown(text))
    else:
        h.append("<p>No calibration write-up (<code>docs/calibration.md</code>) yet.</p>")
    if CALIBRATION_JSON.is_file():
        h.append(f"<details><summary>sims/calibration_result.json</summary><pre>"
                 f"{html.escape(CALIBRATION_JSON.read_text(encoding='utf-8'))}</pre></details>")
    h.append("</body></html>")
    (tmp / "index.html").write_text("\n".join(h), encoding="utf-8")


# ------------------------------------------------------------------------------------- CLI
def add_arguments(p):
    from ..validate import output_dir

    p.add_argument("--out", default="report", type=output_dir, help="output directory (default report)")
    p.add_argument("--quick", action="store_true", help="coarse grids and 15 s runs (a smoke test, several times faster than the full report)")
    p.add_argument("--assembly", nargs="*", metavar="NAME",
                   help="parameter sets to compare (default: robofish and robofish-calibrated if shipped)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args) -> int:
    t0 = time.perf_counter()
    sets = parameter_sets(args.assembly)
    for n in S.list_scenarios():  # every scenario file must load before anything runs
        S.load_scenario(n)
    with W.staging(args.out, "index.html") as tmp:
        scen, results = run_all(sets, args.quick, not args.quiet)
        write_report(tmp, scen, results, args.quick, t0)
    wall = time.perf_counter() - t0
    if not args.quiet:
        rows = json.loads((Path(args.out) / "claims.json").read_text(encoding="utf-8"))
        for lab in results:
            n = sum(r[lab][1] == "reproduced" for r in rows)
            print(f"{lab}: {n} of {len(rows)} claims reproduced")
    print(f"wrote {Path(args.out) / 'index.html'} in {wall:.0f} s")
    return 0
