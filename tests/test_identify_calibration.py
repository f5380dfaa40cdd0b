"""The shipped calibrated variant agrees with the calibration record that produced it."""
import json
from pathlib import Path

import numpy as np
import yaml

from robofish.assembly import load_layout

from robofish.sims import calibrate
from robofish.batch import run_batch

ROOT = Path(__file__).resolve().parent.parent
RESULT = json.loads((ROOT / "sims" / "calibration_result.json").read_text(encoding="utf-8"))


def test_variant_states_only_fitted_parameters_with_their_origin():
    text = (ROOT / "assemblies" / "robofish-calibrated.yaml").read_text(encoding="utf-8")
    doc = yaml.safe_load(text)
    assert doc["extends"] == "robofish.yaml" and set(doc) <= {"name", "extends", "description", "blocks"}
    fitted = {s for p in RESULT["stages"] if p["stage"] == RESULT["shipped_stage"] for q in p["params"]
              for s in q["slots"]}
    stated = {f"{b}.{k}" for b, spec in doc["blocks"].items() for k in spec["params"]}
    assert stated and stated <= fitted
    for line in text.splitlines():
        if line.startswith("      ") and ":" in line:  # every parameter line says where it came from
            assert "# printed" in line and "Table II" in line


def _changed_params() -> dict:
    """{block.param: value} where the shipped variant differs from the printed set."""
    printed, calibrated = load_layout("robofish"), load_layout("robofish-calibrated")
    a, b = printed.default_params(), calibrated.default_params()
    out = {}
    for (block, pname), off in calibrated.par_offset.items():
        size = calibrated.param_decl(f"{block}.{pname}")[1].size
        if not np.array_equal(a[off:off + size], b[off:off + size]):
            out[f"{block}.{pname}"] = float(b[off]) if size == 1 else b[off:off + size]
    return out


def test_variant_reproduces_the_recorded_fig9a_speeds():
    """Rerun Fig. 9a with the shipped file's parameters: the speeds are the ones the calibration
    recorded.  (The printed diagram plus the variant's changed values: same equations, and no
    second numba compile in the test.)"""
    changed = _changed_params()
    assert set(changed) == {s for r in RESULT["stages"] if r["stage"] == RESULT["shipped_stage"]
                            for p in r["params"] for s in p["slots"]}
    # member 0: the shipped variant's values; member 1: the printed set (one run, one compile)
    res = run_batch("robofish", [{**calibrate.ASCEND, **changed}, dict(calibrate.ASCEND)], calibrate.DURATION,
                    record_dt=0.02, channels=["Vx", "Vz"], progress=False)
    sel = (res.t >= calibrate.WINDOW[0] - 1e-9) & (res.t <= calibrate.WINDOW[1] + 1e-9)
    hits = []
    for c in ("Vx", "Vz"):
        model, printed = (float(res[c][sel, m].mean()) for m in (0, 1))
        target = RESULT["targets"][c]
        assert abs(model - target["model_calibrated"]) < 2e-4, (c, model, target)   # YAML rounding to 6 digits only
        assert abs(printed - target["model_printed"]) < 2e-4, (c, printed, target)
        assert abs(printed) < 0.01  # the printed set is the slow model docs/model.md describes
        hits.append(abs(model - target["paper_simulated"]) <= 2 * target["sigma"])
    # the record's claim "reached" is what the recomputed speeds say, both ways
    assert RESULT["reached"] == all(hits), (RESULT["reached"], hits)
