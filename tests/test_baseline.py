"""The plain baseline (written from the paper, not from robofish's blocks) against robofish."""
import numpy as np

from robofish.sims import baseline
from robofish.batch import run_batch


def test_spec_notes_hand_check():
    hc = baseline.hand_check()
    np.testing.assert_allclose(hc["F"], [-0.1842, -0.6818, 0.0], atol=5e-5)
    assert abs(hc["M"][2] - 0.1636) < 5e-5
    assert abs(hc["M"][0]) < 1e-12 and abs(hc["M"][1]) < 1e-12


def test_baseline_at_rest_stays_at_rest():
    t, d = baseline.simulate(0.2, batch=1)
    assert np.all(d[:, 0, [0, 1, 2, 7, 8, 9, 10, 11, 12]] == 0.0)


def test_baseline_and_robofish_give_the_same_trajectory():
    cmds = [dict(f=1.0, P=(0, 0, 15), O=(0, 0, 0)), dict(f=1.3, P=(20, 10, 25), O=(-30, 20, 10))]
    members = [{"f": c["f"], **{f"P{i + 1}": c["P"][i] for i in range(3)},
                **{f"O{i + 1}": c["O"][i] for i in range(3)}} for c in cmds]
    res = run_batch("robofish", members, 1.0, record_dt=0.01, progress=False)
    t, d = baseline.simulate(1.0, f=[c["f"] for c in cmds], P=[c["P"] for c in cmds],
                             O=[c["O"] for c in cmds], record_dt=0.01)
    assert res.names == list(baseline.CHANNELS)
    np.testing.assert_allclose(res.t, t)
    pos = d[:, :, 0:3]
    assert np.abs(pos[-1]).max() > 0.002                       # a real swim, not a fish at rest
    assert np.abs(res.data[:, :, 0:3] - pos).max() < 1e-9       # metres
    assert np.abs(res.data[:, :, 7:10] - d[:, :, 7:10]).max() < 1e-7   # degrees
