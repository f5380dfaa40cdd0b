"""The shipped calibrated variant agrees with the calibration record that produced it."""
import json
from pathlib import Path

import numpy as np
import yaml

from robofish.sims import calibrate
from robofish.sims.runner import run_batch

ROOT = Path(__file__).resolve().parent.parent
RESULT = json.loads((ROOT / "sims" / "calibration_result.json").read_text())


def test_variant_states_only_fitted_parameters_with_their_origin():
    text = (ROOT / "assemblies" / "robofish-calibrated.yaml").read_text()
    doc = yaml.safe_load(text)
    assert doc["extends"] == "robofish.yaml" and set(doc) <= {"name", "extends", "description", "blocks"}
    fitted = {s for p in RESULT["stages"] if p["stage"] == RESULT["shipped_stage"] for q in p["params"]
              for s in q["slots"]}
    stated = {f"{b}.{k}" for b, spec in doc["blocks"].items() for k in spec["params"]}
    assert stated and stated <= fitted
    for line in text.splitlines():
        if line.startswith("      ") and ":" in line:  # every parameter line says where it came from
            assert "# printed" in line and "Table II" in line


def test_variant_reproduces_the_recorded_fig9a_speeds():
    """Rerun Fig. 9a with the shipped file: the speeds are the ones the calibration recorded."""
    res = run_batch("robofish-calibrated", [calibrate.ASCEND], calibrate.DURATION, record_dt=0.02,
                    channels=["Vx", "Vz"], progress=False)
    sel = (res.t >= calibrate.WINDOW[0] - 1e-9) & (res.t <= calibrate.WINDOW[1] + 1e-9)
    for c in ("Vx", "Vz"):
        model = float(res[c][sel, 0].mean())
        recorded = RESULT["targets"][c]["model_calibrated"]
        assert abs(model - recorded) < 2e-4, (c, model, recorded)   # YAML rounding to 6 digits only
        # the record's claim "reached" matches the numbers themselves
        hit = abs(model - RESULT["targets"][c]["paper_simulated"]) <= 2 * RESULT["targets"][c]["sigma"]
        assert hit or not RESULT["reached"]
    printed = RESULT["targets"]["Vx"]["model_printed"]
    assert abs(printed) < 0.01  # the printed set is the slow model SPEC-NOTES describes
    assert np.isfinite(RESULT["checks"]["calibrated"]["fig9a_Vx"])
