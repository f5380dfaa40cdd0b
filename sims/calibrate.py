"""Calibration against the paper's stated numbers (issue 3 item 5), reproducibly.

    python -m robofish.sims.calibrate --inertial # writes assemblies/robofish-calibrated.yaml,
                                                 # sims/calibration_result.json, docs/calibration-fit.png

The only steady-state numbers the paper's text states are Fig. 9a's (ascending, f = 1.5 Hz,
P1 = P2 = 15°, O1 = O2 = -45°): simulated V_x = 0.122 m/s, V_z = -0.051 m/s (measured 0.133, -0.045).
They are fitted with :mod:`robofish.sims.identify` in stages of growing freedom:

1. ``table-ii``: the paper's pectoral group {c_L1, c_L2, c_D0, c_D1, c_D2} (both pectorals tied)
   inside Table II's bounds, which is what Section IV-A did (those bounds admit negative drag);
2. ``physical``: the same with c_D0, c_D1 >= 0, so the fin drag is never negative;
3. ``geometry``: printed coefficients, only the pectoral fin area S and C.P. chord offset r_x move;
4. ``widened``: the same coefficients with bounds widened beyond Table II, plus the pectoral fin area
   S (tied) allowed up to 10x the printed value - an explicit departure from the paper;
5. ``widened-rx``: as 4, plus r_x up to 4x the printed value.

With ``--inertial`` the measured 0.133 / -0.045 m/s are fitted too, as the inertial rates dX/dt and
dZ/dt over the same window (camera and pressure sensor measure those; the paper reports its
body-frame simulation and its inertial measurement as agreeing, which also implies a small pitch).

The first physically admissible stage (drag never negative) that reaches every target within
2 sigma is shipped; if none does, the closest admissible one (lowest cost), labelled as such.  The
stated trends that are not fitted (pitch sign in Fig. 9a, Fig. 9b's V_x/V_z vs offset, backward vs
forward speed, the spiral's 60 s descent) are evaluated for the printed and the calibrated set and
written to the JSON as checks.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from . import identify as ident

ROOT = Path(__file__).resolve().parent.parent
OUT_YAML = ROOT / "assemblies" / "robofish-calibrated.yaml"
OUT_JSON = ROOT / "sims" / "calibration_result.json"
OUT_PLOT = ROOT / "docs" / "calibration-fit.png"

ASCEND = {"f": 1.5, "P1": 15.0, "P2": 15.0, "P3": 0.0, "O1": -45.0, "O2": -45.0, "O3": 0.0}
DURATION, WINDOW = 20.0, (12.0, 20.0)   # from rest; the window is 12 whole beat periods at 1.5 Hz
INERTIAL = False                        # set by --inertial: also fit the measured inertial speeds
SIGMA = 0.01                            # m/s: the paper's own simulation-vs-experiment gap (0.011, 0.006)
TARGETS = {"Vx": 0.122, "Vz": -0.051}   # Fig. 9a, simulated (the paper's model)
MEASURED = {"Vx": 0.133, "Vz": -0.045}  # Fig. 9a, experiment

_PECTORAL = ident.GROUPS["pectoral"]
_S = "hydro1.S+hydro2.S"
_RX = "fin1.r_x+fin2.r_x"
_WIDE = {_PECTORAL[0]: (-3.0, 3.0), _PECTORAL[1]: (-6.0, 6.0), _PECTORAL[2]: (0.0, 2.0),
         _PECTORAL[3]: (0.0, 3.0), _PECTORAL[4]: (0.0, 6.0), _S: (0.0056, 0.056)}
_PHYSICAL = {_PECTORAL[2]: (0.0, 1.0), _PECTORAL[3]: (0.0, 1.0)}  # c_D0, c_D1 >= 0: drag never negative
STAGES = [
    {"name": "table-ii", "params": _PECTORAL, "bounds": {}, "physical": False,
     "why": "the paper's pectoral group inside Table II's bounds (Section IV-A); those bounds allow "
            "c_D0, c_D1 down to -1, i.e. a drag that pushes the fin along the flow"},
    {"name": "physical", "params": _PECTORAL, "bounds": dict(_PHYSICAL), "physical": True,
     "why": "the pectoral group inside Table II with c_D0, c_D1 >= 0, so that the drag "
            "c_D0 + c_D1 a + c_D2 a^2 is never negative"},
    {"name": "geometry", "params": [_S, _RX], "physical": True,
     "bounds": {_S: (0.0056, 0.056), _RX: (0.03, 0.12)},
     "why": "printed coefficients; only the pectoral fin area S (up to 10x) and its C.P. chord offset "
            "r_x (up to 4x the printed 0.03 m) move (explicitly beyond the paper)"},
    {"name": "widened", "params": _PECTORAL + [_S], "physical": True, "bounds": dict(_WIDE),
     "why": "non-negative drag, lift/drag bounds widened 2-3x beyond Table II, and the pectoral fin "
            "area S up to 10x the printed 0.0056 m^2 (explicitly beyond the paper)"},
    {"name": "widened-rx", "params": _PECTORAL + [_S, _RX], "physical": True,
     "bounds": {**_WIDE, _RX: (0.03, 0.12)},
     "why": "as 'widened', and the pectoral C.P. chord offset r_x up to 4x the printed 0.03 m "
            "(explicitly beyond the paper)"},
]


def target_run(inertial=False) -> ident.Run:
    """Fig. 9a's body-frame means; with ``inertial`` also the measured values as inertial rates
    (camera: dX/dt, pressure sensor: dZ/dt), since the paper reports the two as agreeing."""
    targets = {c: {"value": v, "sigma": SIGMA, "window": WINDOW} for c, v in TARGETS.items()}
    if inertial:
        targets["X"] = {"value": MEASURED["Vx"], "sigma": SIGMA, "window": WINDOW, "kind": "rate"}
        targets["Z"] = {"value": MEASURED["Vz"], "sigma": SIGMA, "window": WINDOW, "kind": "rate"}
    return ident.Run("fig9a-ascending", dict(ASCEND), DURATION, targets=targets)


def fit_stage(stage, starts, explore, seed, progress) -> tuple:
    from ..assembly import load_layout

    layout = load_layout("robofish")
    params = ident.parse_params(stage["params"], layout, stage["bounds"])
    # two stated numbers and five or six parameters: the fit reaches a point, it cannot single one out
    problem = ident.Problem("robofish", [target_run(INERTIAL)], params, underdetermined_ok=True)
    t0 = time.perf_counter()
    report = ident.identify(problem, "lsq", starts=starts, seed=seed, progress=progress, explore=explore,
                            max_nfev=40)
    report["wall_s"] = round(time.perf_counter() - t0, 1)
    report["stage"], report["why"] = stage["name"], stage["why"]
    ch = report["runs"][0]["channels"]
    report["reached"] = bool(all(abs(v["model_fit"] - v["target"]) <= 2 * v["sigma"] for v in ch.values()))
    return problem, report


def overrides_of(report) -> dict:
    """{block.param: value} of the fitted values (tied slots expanded)."""
    out = {}
    for p in report["params"]:
        for slot in p["slots"]:
            out[slot] = p["value"]
    return out


# ------------------------------------------------------------------------------- trend checks
def _steady(res, name, window):
    sel = (res.t >= window[0] - 1e-9) & (res.t <= window[1] + 1e-9)
    return res[name][sel].mean(axis=0)


def checks(sets: dict, progress=False) -> dict:
    """The paper's stated values and trends that are not fitted, for each parameter set."""
    from .runner import run_batch

    offsets = [10.0, 30.0, 50.0, 70.0, 90.0]
    cases = [("ascend", ASCEND, DURATION)]
    cases += [(f"descend_O{o:g}", {"f": 1.5, "P1": 15.0, "P2": 15.0, "O1": o, "O2": o}, DURATION) for o in offsets]
    cases += [("backward", {"f": 1.0, "P1": 20.0, "P2": 20.0}, DURATION),
              ("forward", {"f": 1.0, "P3": 20.0}, DURATION)]
    out = {}
    for label, ov in sets.items():
        members = [{**cmd, **ov} for _, cmd, _ in cases]
        res = run_batch("robofish", members, DURATION, record_dt=0.05,
                        channels=["Vx", "Vz", "pitch", "X", "Y", "Z"], progress=progress)
        vx, vz, pitch = (_steady(res, c, WINDOW) for c in ("Vx", "Vz", "pitch"))
        # the paper's speeds may be inertial (camera: horizontal, pressure sensor: vertical)
        i0, i1 = (int(np.argmin(np.abs(res.t - w))) for w in WINDOW)
        span = res.t[i1] - res.t[i0]
        horizontal = np.hypot(res["X"][i1] - res["X"][i0], res["Y"][i1] - res["Y"][i0]) / span
        vertical = (res["Z"][i1] - res["Z"][i0]) / span
        spiral = run_batch("robofish", [{"f": 1.1, "P1": 10.0, "P2": 10.0, "O1": 8.0, "O2": 8.0, "O3": 35.0, **ov}],
                           60.0, record_dt=0.1, channels=["Z"], progress=False)
        d_vx = vx[1:1 + len(offsets)]
        d_vz = vz[1:1 + len(offsets)]
        i_back, i_fwd = 1 + len(offsets), 2 + len(offsets)
        dz = float(spiral["Z"][-1, 0] - spiral["Z"][0, 0])
        out[label] = {
            "fig9a_Vx": float(vx[0]), "fig9a_Vz": float(vz[0]), "fig9a_pitch_deg": float(pitch[0]),
            "fig9a_pitch_positive (paper: yes)": bool(pitch[0] > 0),
            "fig9a_inertial_horizontal_speed": float(horizontal[0]),
            "fig9a_inertial_vertical_speed_dZdt": float(vertical[0]),
            "fig9b_offsets_deg": offsets, "fig9b_Vx": [float(v) for v in d_vx], "fig9b_Vz": [float(v) for v in d_vz],
            "fig9b_Vx_decreases_with_offset (paper: yes)": bool(np.all(np.diff(d_vx) < 0)),
            "fig9b_Vz_increases_with_offset (paper: yes)": bool(np.all(np.diff(d_vz) > 0)),
            "backward_Vx_f1_P20": float(vx[i_back]), "forward_Vx_f1_P3_20": float(vx[i_fwd]),
            "backward_comparable_to_forward (paper: yes)": bool(vx[i_back] < 0 and
                                                               0.5 <= abs(vx[i_back]) / max(abs(vx[i_fwd]), 1e-9) <= 2),
            "spiral_descent_60s_m (paper: ~0.9, surface to the bottom of a 0.9 m tank)": dz,
        }
    return out


# ---------------------------------------------------------------------------------- outputs
def write_yaml(chosen, path=OUT_YAML):
    from ..io import atomic_path

    reached = "reaches the targets" if chosen["reached"] else "does NOT reach the targets (the closest found)"
    command = "python -m robofish.sims.calibrate" + (" --inertial" if INERTIAL else "")
    lines = [
        f"# Calibrated variant of the prototype: GENERATED by `{command}`; do not edit by",
        "# hand (rerun the script).  Fitted with robofish.sims.identify (bounded least squares, several starts)",
        "# to the paper's stated Fig. 9a steady speeds (f = 1.5 Hz, P1 = P2 = 15 deg, O1 = O2 = -45 deg):",
        f"# V_x = {TARGETS['Vx']} m/s, V_z = {TARGETS['Vz']} m/s (sigma {SIGMA} m/s each, mean over t = "
        f"{WINDOW[0]:g}-{WINDOW[1]:g} s from rest)"
        + (f", and the measured {MEASURED['Vx']} / {MEASURED['Vz']} m/s as inertial dX/dt, dZ/dt." if INERTIAL else "."),
        f"# Stage '{chosen['stage']}': {chosen['why']}.",
        f"# This set {reached}; see sims/calibration_result.json and docs/calibration.md.",
        "# Only the changed parameters are stated; everything else is robofish.yaml (Table III as read).",
        "name: robofish-calibrated",
        "extends: robofish.yaml",
        "description: Prototype with pectoral-fin parameters calibrated to Fig. 9a's stated speeds",
        "",
        "blocks:",
    ]
    by_block: dict = {}
    for p in chosen["params"]:
        if abs(p["value"] - p["start"]) < 1e-12:
            continue
        for slot in p["slots"]:
            block, pname = slot.split(".", 1)
            tb = p["table_ii"]
            where = (f"Table II [{tb[0]:g}, {tb[1]:g}]" + (f", {p['beyond_table_ii']:.3g} beyond it"
                                                            if p["beyond_table_ii"] else ", inside it")
                     if tb else "not in Table II")
            fit = (f"fit ± {p['std']:.2g} (1 sigma)" if p["std"] is not None else
                   f"not identifiable alone ({chosen['n_residuals']} targets, {len(chosen['params'])} parameters)")
            note = (f"printed {p['start']:g}; {fit}; searched "
                    f"[{p['bounds'][0]:g}, {p['bounds'][1]:g}]; {where}"
                    + ("; AT THE SEARCH BOUND" if p["at_bound"] else ""))
            value = min(p["bounds"], key=lambda b: abs(b - p["value"])) if p["at_bound"] else p["value"]
            by_block.setdefault(block, []).append((pname, value, note))
    for block, items in by_block.items():
        lines += [f"  {block}:", "    params:"]
        for pname, value, note in items:
            unit = {"S": " m^2", "r_x": " m"}.get(pname, "")
            lines.append(f"      {pname}: {value:.6g}{unit}".ljust(34) + f"# {note}")
    text = "\n".join(lines) + "\n"
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def plot_stages(summary: dict, path) -> None:
    """Fig. 9a's V_x, V_z and pitch from rest for the printed set and every stage's fit, with targets."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from ..io import atomic_path
    from .runner import run_batch

    sets = [("printed (Table III)", {})] + [
        (f"{r['stage']}{' (shipped)' if r['stage'] == summary['shipped_stage'] else ''}", overrides_of(r))
        for r in summary["stages"]]
    res = run_batch("robofish", [{**ASCEND, **ov} for _, ov in sets], DURATION, record_dt=0.02,
                    channels=["Vx", "Vz", "pitch"], progress=False)
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for j, (label, _) in enumerate(sets):
        for ax, c in zip(axes, ("Vx", "Vz", "pitch")):
            ax.plot(res.t, res[c][:, j], lw=1.4 if "shipped" in label else 0.9, label=label,
                    color="0.5" if j == 0 else f"C{j}")
    for ax, c in zip(axes[:2], ("Vx", "Vz")):
        ax.hlines(TARGETS[c], *WINDOW, color="k", lw=2.5, label="paper, simulated")
        ax.hlines(MEASURED[c], *WINDOW, color="k", lw=1.5, ls="--", label="paper, measured (inertial)")
        ax.axhspan(TARGETS[c] - 2 * SIGMA, TARGETS[c] + 2 * SIGMA, color="k", alpha=0.08)
        ax.set_ylabel(f"{c} [m/s] (body frame)")
    axes[2].axhline(0, color="k", lw=0.6)
    axes[2].set_ylabel("pitch [deg] (paper: positive, head up)")
    for ax in axes:
        ax.set_xlabel("t [s]")
    axes[0].legend(fontsize=7)
    fig.suptitle("robofish — Fig. 9a ascending (f = 1.5 Hz, P1 = P2 = 15°, O1 = O2 = -45°): printed vs calibrated "
                 "pectoral parameters; band = target ± 2σ", fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m robofish.sims.calibrate", description=__doc__.split("\n")[0])
    ap.add_argument("--starts", type=int, default=3, help="least-squares starts per stage (default 3)")
    ap.add_argument("--explore", type=int, default=48, help="random points screened for the starts (default 48)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--stages", nargs="+", default=[s["name"] for s in STAGES], help="stages to run")
    ap.add_argument("--json", default=str(OUT_JSON))
    ap.add_argument("--yaml", default=str(OUT_YAML))
    ap.add_argument("--plot", default=str(OUT_PLOT))
    ap.add_argument("--from-json", action="store_true",
                    help="rewrite the YAML and the figure from the existing JSON, without refitting")
    ap.add_argument("--inertial", action="store_true",
                    help="also fit the measured 0.133 / -0.045 m/s as inertial dX/dt, dZ/dt")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    global INERTIAL
    from ..io import atomic_path

    if args.from_json:
        summary = json.loads(Path(args.json).read_text(encoding="utf-8"))
        INERTIAL = bool(summary.get("inertial_targets_fitted"))
        write_yaml(next(r for r in summary["stages"] if r["stage"] == summary["shipped_stage"]), Path(args.yaml))
        plot_stages(summary, args.plot)
        print(f"wrote {args.yaml}, {args.plot}")
        return 0

    progress = not args.quiet
    INERTIAL = args.inertial
    results, problems = [], {}
    for stage in STAGES:
        if stage["name"] not in args.stages:
            continue
        print(f"stage {stage['name']}: {stage['why']}", file=sys.stderr)
        problem, rep = fit_stage(stage, args.starts, args.explore, args.seed, progress)
        print(ident.format_report(rep), file=sys.stderr)
        rep["physical"] = stage["physical"]
        results.append(rep)
        problems[stage["name"]] = problem
        if rep["reached"] and stage["physical"]:
            break
    # ship the first physically admissible stage that reaches the targets, else the closest one
    admissible = [r for r in results if r["physical"]] or results
    reached = [r for r in admissible if r["reached"]]
    chosen = reached[0] if reached else min(admissible, key=lambda r: r["cost"])
    chk = checks({"printed": {}, "calibrated": overrides_of(chosen)}, progress)
    ch = chosen["runs"][0]["channels"]
    summary = {
        "targets": {c: {"paper_simulated": TARGETS[c], "paper_measured": MEASURED[c], "sigma": SIGMA,
                        "window_s": list(WINDOW), "model_printed": ch[c]["model_start"],
                        "model_calibrated": ch[c]["model_fit"]} for c in TARGETS},
        "commands": ASCEND, "inertial_targets_fitted": INERTIAL,
        "shipped_stage": chosen["stage"], "reached": chosen["reached"],
        "parameters": {p["name"]: {k: p[k] for k in ("value", "std", "std_pseudo_inverse", "start", "bounds", "table_ii",
                                                      "beyond_table_ii", "at_bound")} for p in chosen["params"]},
        "checks": chk, "stages": results,
        "reproduce": "python -m robofish.sims.calibrate" + (" --inertial" if INERTIAL else ""),
    }
    with atomic_path(args.json) as tmp:
        tmp.write_text(json.dumps(summary, indent=1), encoding="utf-8")
    write_yaml(chosen, Path(args.yaml))
    if args.plot:
        plot_stages(summary, args.plot)
    print(json.dumps({"shipped": chosen["stage"], "reached": chosen["reached"],
                      "targets": summary["targets"], "checks": chk}, indent=1))
    print(f"wrote {args.json}, {args.yaml}" + (f", {args.plot}" if args.plot else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
