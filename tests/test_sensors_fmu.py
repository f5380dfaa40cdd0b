"""The closed-loop depth-hold assembly as an FMU: set-point input and sensor outputs are exposed, and
the noisy sensor trace repeats exactly after an FMU state save/restore (getFMUstate, serialised)."""
import numpy as np
import pytest

pytest.importorskip("pythonfmu")
pytest.importorskip("fmpy")
from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402


pytestmark = pytest.mark.fmu
H = 0.01
SENSORS = ["imu_yaw", "imu_wz", "imu_az", "pressure", "depth_meas", "cam_X", "kf_X", "O_pect", "Z"]


@pytest.fixture(scope="module")
def fmu(builds):
    # numpy backend: no numba compile of the FMU's private package copy for a 1 s run
    return builds.python_fmu("robofish-depth-hold", backend="numpy")


def instance(fmu, name):
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.setReal([vr["depth_ref"]], [0.35])
    s.exitInitializationMode()
    return s, vr, md


def run(s, vr, t0, t1):
    rows, t = [], t0
    while t < t1 - 1e-9:
        s.doStep(t, H)
        t = round(t + H, 9)
        rows.append(s.getReal([vr[n] for n in SENSORS]))
    return np.array(rows)


def test_fmu_exposes_set_point_and_sensors(fmu):
    md = read_model_description(str(fmu))
    causality = {v.name: v.causality for v in md.modelVariables}
    assert causality["depth_ref"] == "input"
    assert "O1" not in causality and "O2" not in causality  # taken over by the controller
    assert all(causality[n] == "output" for n in SENSORS)


def test_fmu_state_restore_repeats_the_noisy_sensor_trace(fmu):
    a, vr, _ = instance(fmu, "a")
    run(a, vr, 0.0, 0.2)
    saved = a.getFMUstate()
    blob = a.serializeFMUstate(saved)
    after = run(a, vr, 0.2, 0.4)
    assert np.std(after[:, SENSORS.index("depth_meas")] - after[:, SENSORS.index("Z")]) > 1e-4  # noisy
    a.setFMUstate(a.deSerializeFMUstate(blob))
    assert np.array_equal(run(a, vr, 0.2, 0.4), after)
    a.freeFMUstate(saved)
    a.terminate(), a.freeInstance()
    b, vr, _ = instance(fmu, "b")  # same seed, uninterrupted run: the same numbers
    run(b, vr, 0.0, 0.2)
    assert np.array_equal(run(b, vr, 0.2, 0.4), after)
    b.terminate(), b.freeInstance()
