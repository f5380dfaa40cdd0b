"""What identification reports: the JSON-ready fit, its text table and its figure."""
from __future__ import annotations

import math

import numpy as np
from .identify_data import ANGLES
from .identify_params import TABLE_II
from .identify_problem import Problem

def report_dict(problem, method, best, grid, lsq, unc) -> dict:
    x = np.asarray(best["x"], float)
    params = []
    for i, p in enumerate(problem.params):
        tb = TABLE_II.get(p.coeff.split("[")[0])
        params.append({
            "name": p.name, "slots": [f"{k}[{j}]" if j is not None else k for k, j in p.slots],
            "value": float(x[i]), "start": float(problem.default[i]),
            # a std only where the data determine the parameter; else the pseudo-inverse's, marked so
            "std": None if i in unc["free"] or not unc["identifiable"] and not unc["undetermined"]
            else float(unc["std"][i]),
            "std_pseudo_inverse": float(unc["std"][i]) if i in unc["free"] else None,
            "unit": _unit(problem, p),
            "bounds": [p.lo, p.hi], "table_ii": list(tb) if tb else None,
            "at_bound": bool(np.isclose(x[i], p.lo, atol=1e-6 * (p.hi - p.lo))
                             or np.isclose(x[i], p.hi, atol=1e-6 * (p.hi - p.lo))),
            "beyond_table_ii": (None if not tb else float(max(tb[0] - x[i], x[i] - tb[1], 0.0))),
        })
    fit_runs = _run_summaries(problem, x)
    out = {"assembly": problem.assembly, "overrides": list(problem.overrides), "method": method,
           "params": params, "cost": float(0.5 * unc["residuals"] @ unc["residuals"]),
           "n_residuals": int(len(unc["residuals"])), "dof": unc["dof"], "s2": unc["s2"],
           "condition_JtJ": unc["cond"], "identifiable": unc["identifiable"],
           "correlation": np.round(unc["corr"], 4).tolist(), "runs": fit_runs,
           "undetermined": [{"combination": {problem.params[k].name: round(float(c), 4)
                                             for k, c in enumerate(u["combination"]) if abs(c) >= 1e-3},
                             "parameters": [problem.params[k].name for k in u["involved"]],
                             "std_relative_at_stated_accuracy": u["std_relative"]} for u in unc["undetermined"]],
           "correlated": [{"parameters": [problem.params[a].name, problem.params[b].name], "correlation": c}
                          for a, b, c in unc["correlated"]],
           "simulations": problem.evaluations}
    if grid is not None:
        out["grid"] = {"x": [float(v) for v in grid["x"]], "cost": grid["cost"], "points": len(grid["costs"]),
                       "steps": [p.step for p in problem.params]}
    if lsq is not None:
        out["least_squares"] = {"x": [float(v) for v in lsq["x"]], "cost": lsq["cost"],
                                "starts": [{"start": [float(v) for v in f["start"]], "x": [float(v) for v in f["x"]],
                                            "cost": f["cost"], "nfev": f["nfev"]} for f in lsq["starts"]]}
    return out


def _unit(problem: Problem, p) -> str:
    key = p.slots[0][0]
    return str(problem.layout.param_decl(key)[1].unit or "")


def _run_summaries(problem: Problem, x) -> list:
    out = []
    for run in problem.runs:
        res = problem.simulate(run, np.stack([problem.default, x]))
        pred = problem.predictions(run, res)
        entry = {"name": run.name, "commands": run.commands, "channels": {}}
        for c, d in run.data.items():
            ok = np.isfinite(d)
            def rms(m):
                diff = m[ok] - d[ok]
                if c in ANGLES:
                    diff = (diff + 180.0) % 360.0 - 180.0
                return float(np.sqrt(np.mean(diff ** 2)))
            entry["channels"][c] = {"rms_start": rms(pred[c][0]), "rms_fit": rms(pred[c][1]),
                                    "sigma": run.sigma.get(c, problem.sigma.get(c, 1.0))}
        for c, spec in run.targets.items():
            entry["channels"][c] = {"target": spec["value"], "sigma": spec["sigma"], "window": list(spec["window"]),
                                    "model_start": float(pred[c][0, 0]), "model_fit": float(pred[c][1, 0])}
        out.append(entry)
    return out


def fit_figure(problem: Problem, report: dict):
    """Data vs the model at the start and at the fit, one panel per (run, channel) that shows
    something: a channel flat in the data and in the model (zero everywhere, e.g. roll of a planar
    swim) is listed, not drawn.  Data are thinned open markers under the fit's line; each y axis
    has the channel's unit; the title says the assembly, each run's commands (and schedule), the
    fitted values and the channels left out."""
    import textwrap

    from ..plots import command_text, depth_axis, informative, new_figure

    x = np.array([p["value"] for p in report["params"]])
    sims = {run.name: problem.simulate(run, np.stack([problem.default, x])) for run in problem.runs}
    panels, flat = [], []
    for run in problem.runs:
        res = sims[run.name]
        for c in run.data:
            shows = informative(run.data[c]) or informative(res[c][:, 0]) or informative(res[c][:, 1])
            (panels if shows else flat).append((run, c))
        panels += [(run, c) for c in run.targets]
    ncol = max(1, min(3, len(panels)))
    nrow = max(1, math.ceil(len(panels) / ncol))
    fig = new_figure((4.6 * ncol, 3.0 * nrow + 1.1))
    axes = fig.subplots(nrow, ncol, squeeze=False)
    units = {n: so.unit for n, so in problem.layout.diagram.outputs.items()}
    for ax, (run, c) in zip(axes.ravel(), panels):
        res = sims[run.name]
        if c in run.data:
            step = max(1, len(run.t) // 150)  # a readable cloud, not a solid band over the line
            ax.plot(run.t[::step], run.data[c][::step], "o", ms=3, mfc="none", mec="0.45", mew=0.6,
                    label="data", zorder=1)
        else:
            spec = run.targets[c]
            ax.hlines(spec["value"], *spec["window"], color="0.3", lw=2, label="target", zorder=1)
            ax.axhspan(spec["value"] - spec["sigma"], spec["value"] + spec["sigma"], color="0.5", alpha=0.15)
        ax.plot(res.t, res[c][:, 0], color="C0", lw=1, ls="--", label="model at start", zorder=2)
        ax.plot(res.t, res[c][:, 1], color="C3", lw=1.6, label="model at fit", zorder=3)
        ax.set_title(f"{run.name}: {c}", fontsize=9)
        unit = units.get(c, "")
        if c == "Z":
            depth_axis(ax, label=f"depth Z [{unit or 'm'}]")
        else:
            ax.set_ylabel(f"{c} [{unit}]" if unit else c, fontsize=8)
        ax.set_xlabel("t [s]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(panels):]:
        ax.axis("off")
    if panels:
        axes.ravel()[0].legend(fontsize=7)
    inputs = problem.layout.diagram.inputs
    runs = "; ".join(f"{run.name}: {command_text(run.commands, inputs, run.schedule)}" for run in problem.runs)
    fitted = ", ".join(f"{p['name']} = {p['value']:.3g}" + (f" ± {p['std']:.2g}" if p["std"] is not None else "")
                       for p in report["params"])
    left_out = ("\nnot drawn (flat in data and model): " + ", ".join(
        f"{r.name}: {c}" if len(problem.runs) > 1 else c for r, c in flat)) if flat else ""
    fig.suptitle(textwrap.fill(f"{problem.layout.diagram.name} — {runs}", 60 * ncol) + "\nfit: "
                 + textwrap.fill(fitted, 60 * ncol) + textwrap.fill(left_out, 60 * ncol, replace_whitespace=False),
                 fontsize=8)
    fig.flat_channels = [c for _, c in flat]
    return fig


def plot_fit(problem: Problem, report: dict, path) -> None:
    """Save :func:`fit_figure` to ``path`` (atomically)."""
    from ..plots import save_figure

    save_figure(fit_figure(problem, report), path)


def format_report(report: dict) -> str:
    lines = [f"{'parameter':32s} {'fit':>10s} {'± std':>9s} {'unit':>8s} {'start':>8s}  bounds"]
    for p in report["params"]:
        flag = "  (at bound)" if p["at_bound"] else ""
        if p["beyond_table_ii"]:
            flag += f"  ({p['beyond_table_ii']:.3g} beyond Table II)"
        std = f"{p['std']:9.2g}" if p["std"] is not None else f"{'n/a':>9s}"
        unit = p.get("unit", "") if p.get("unit", "") not in ("", "1") else ""
        lines.append(f"{p['name']:32s} {p['value']:10.4g} {std} {unit:>8s} {p['start']:8.3g}  "
                     f"[{p['bounds'][0]:g}, {p['bounds'][1]:g}]{flag}")
    lines.append(f"cost ½Σr² = {report['cost']:.4g} over {report['n_residuals']} residuals, "
                 f"s² = {report['s2']:.3g} (1 = fits to the stated accuracy), cond(JᵀJ) = "
                 f"{report['condition_JtJ']:.2g}{'' if report['identifiable'] else ' - NOT identifiable'}")
    for u in report.get("undetermined", []):
        combo = " ".join(f"{'+' if c >= 0 else '-'} {abs(c):.2f}·{f'({n})' if '+' in n else n}"
                         for n, c in u["combination"].items() if abs(c) >= 0.05).lstrip("+ ")
        rel = u["std_relative_at_stated_accuracy"]
        lines.append(f"  not determined by the data: {', '.join(u['parameters'])} (the relative change {combo} "
                     f"is known to ± {'∞' if rel == float('inf') else f'{100 * rel:.3g} %'} at the stated "
                     "accuracy): no ± for them; fix some with --set or add excitation")
    for c in report.get("correlated", []):
        lines.append(f"  strongly correlated: {c['parameters'][0]} ~ {c['parameters'][1]} "
                     f"(corr {c['correlation']:+.4f})")
    for run in report["runs"]:
        for c, v in run["channels"].items():
            if "target" in v:
                lines.append(f"  {run['name']}: {c} target {v['target']:.4g} ± {v['sigma']:.2g}, model "
                             f"{v['model_start']:.4g} -> {v['model_fit']:.4g}")
            else:
                lines.append(f"  {run['name']}: {c} rms {v['rms_start']:.4g} -> {v['rms_fit']:.4g} "
                             f"(sigma {v['sigma']:g})")
    if "grid" in report:
        lines.append(f"grid: {report['grid']['points']} points, best cost {report['grid']['cost']:.4g} at "
                     + ", ".join(f"{v:.4g}" for v in report["grid"]["x"]))
    runs = [f"{report['simulations']} simulations"] if report["simulations"] or not report.get("sensitivity_runs") else []
    if report.get("sensitivity_runs"):
        runs.append(f"{report['sensitivity_runs']} runs with sensitivities")
    lines.append(", ".join(runs)
                 + (f" ({report['method']}, {report['wall_s']:.3g} s)" if "wall_s" in report else ""))
    return "\n".join(lines)
