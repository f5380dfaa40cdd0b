"""robofish.envs: Gymnasium registration, the checkers, the vector env against single envs bit for
bit, actions and their mapping, errors, and the tasks' physics (signs, rewards)."""
import shutil
import subprocess
import sys
import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
import robofish  # noqa: E402,F401  (registers the ids)
from robofish.envs import make  # noqa: E402
from robofish.envs.registration import TASK_IDS  # noqa: E402
from robofish.envs.spaces import EnvError  # noqa: E402
from robofish.envs.tasks import TANK_MAX, TANK_MIN  # noqa: E402

pytestmark = pytest.mark.skipif(__import__("shutil").which("gcc") is None, reason="the vector C backend needs gcc")


def test_import_registers_without_loading_gymnasium_or_the_simulator():
    code = ("import sys, robofish; heavy = [m for m in ('gymnasium', 'robofish.simulator', 'numba') if m in sys.modules];"
            "print(heavy); import gymnasium as gym; print(sorted(k for k in gym.registry if k.startswith('robofish/')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.splitlines()
    assert out[0] == "[]"
    assert eval(out[1]) == sorted(TASK_IDS)


def test_robofish_envs_make_after_a_plain_import():
    code = "import robofish; env = robofish.envs.make(task='PoseControl'); print(env.action_space.shape)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "(3,)"


def test_plugin_entry_point_is_declared():
    from importlib.metadata import entry_points
    eps = [e for e in entry_points(group="gymnasium.envs") if e.value.startswith("robofish.")]
    assert eps and eps[0].load().__name__ == "register_envs"


@pytest.mark.parametrize("env_id", sorted(TASK_IDS))
def test_every_env_passes_gymnasiums_checker(env_id):
    from gymnasium.utils.env_checker import check_env
    env = gym.make(env_id, max_episode_steps=None, render_mode="rgb_array")
    check_env(env.unwrapped)
    frame = env.unwrapped.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8 and frame.std() > 0
    env.close()


def _rollout_actions(n, steps, n_act, seed=3):
    return np.random.default_rng(seed).uniform(-1, 1, (steps, n, n_act))


@pytest.mark.parametrize("task,obs", [("Cruise", "state"), ("DepthHold", "sensors"), ("Schooling", "sensors")])
def test_vector_env_equals_single_envs_bit_for_bit(task, obs):
    """Each member of the vector env (one C batch) equals gymnasium's SyncVectorEnv of single envs
    seeded alike, through several autoresets (short episodes): observations, rewards, ends."""
    n, steps = 3, 14
    kw = dict(obs=obs, max_episode_steps=4)
    vec = gym.make_vec(f"robofish/{task}-v0", num_envs=n, vectorization_mode="vector_entry_point", **kw)
    ref = gym.make_vec(f"robofish/{task}-v0", num_envs=n, vectorization_mode="sync", **kw)
    assert vec.metadata["autoreset_mode"] == ref.metadata["autoreset_mode"]
    assert vec.single_observation_space == ref.single_observation_space
    assert vec.action_space == ref.action_space
    o1, _ = vec.reset(seed=11)
    o2, _ = ref.reset(seed=11)
    assert o1.dtype == o2.dtype == np.float32 and np.array_equal(o1, o2)
    resets = 0
    for a in _rollout_actions(n, steps, vec.single_action_space.shape[0]):
        o1, r1, te1, tr1, _ = vec.step(a)
        o2, r2, te2, tr2, _ = ref.step(a)
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2)
        assert np.array_equal(te1, te2) and np.array_equal(tr1, tr2)
        assert o1 in vec.observation_space
        resets += int(np.sum(te1 | tr1))
    assert resets >= n * 2  # the comparison went through autoresets
    # deterministic under seeds: the same seed again gives the same first observations
    assert np.array_equal(vec.reset(seed=11)[0], ref.reset(seed=11)[0])
    assert not np.array_equal(vec.reset(seed=12)[0], o2)
    vec.close()
    ref.close()


def test_next_step_autoreset_semantics():
    vec = make(task="Cruise", num_envs=2, max_episode_steps=3)
    first, _ = vec.reset(seed=0)
    a = np.zeros((2, vec.single_action_space.shape[0]))
    for _ in range(3):
        obs, r, te, tr, _ = vec.step(a)
    assert tr.all() and not te.any()
    obs, r, te, tr, _ = vec.step(np.ones_like(a))        # the autoreset step: action ignored
    assert np.all(r == 0) and not (te | tr).any()
    assert not np.array_equal(obs, first)                 # a new episode (new start and target)
    cmd = slice(*_slice(vec.unwrapped.core, "command"))
    assert np.array_equal(obs[:, cmd], np.tile(vec.unwrapped.core.start_action, (2, 1)).astype(np.float32))


def _slice(core, name):
    start = 0
    for n, size, _, _ in core.observation:
        if n == name:
            return start, start + size
        start += size
    raise KeyError(name)


def test_observation_equals_the_simulator_signals():
    """The observation is read after the advance without a separate recomputation: it equals the
    plant's signals recomputed from its state."""
    env = make(task="Cruise")
    env.reset(seed=5)
    for _ in range(5):
        obs, *_ = env.step(np.array([0.6, 0.4, 0.1]))
    sim = env.core.plant.sim
    y = sim.Y.copy()
    sim._refresh()
    assert np.array_equal(y, sim.Y)
    d0, d1 = _slice(env.core, "depth")
    assert obs[d0] == np.float32(sim.output("body.position")[0, 2])


def test_actions_map_onto_the_declared_ranges_with_the_rate_limit():
    env = make(task="Cruise", rate_limit=2.0)   # 2 ranges/s: 10 % of the range per 50 ms
    env.reset(seed=0)
    f = env.core.commands[0]
    assert (f.label, f.lo, f.hi, f.unit) == ("f", 0.0, 5.0, "Hz")
    sim = env.core.plant.sim
    assert sim.inputs()["f"][0] == 0.0           # start value held in the first period
    env.step(np.array([1.0, 0.0, 0.0]))
    assert sim.inputs()["f"][0] == pytest.approx(0.5)    # rate limited: 0.1 x 5 Hz
    for _ in range(12):
        env.step(np.array([1.0, 0.5, -0.5]))
    assert sim.inputs()["f"][0] == 5.0
    assert sim.inputs()["P3"][0] == pytest.approx(45.0) and sim.inputs()["O3"][0] == pytest.approx(-45.0)


@pytest.mark.parametrize("action,match", [
    (np.array([np.nan, 0, 0]), r"action\[0\] = nan is not a finite number at t = 0.05 s"),
    (np.array([0, 1.5, 0]), r"action\[1\] = 1.5 is outside the action space \[-1, 1\]"),
    (np.array([0.0, 0.0]), r"action has shape \(2,\), expected \(3,\)"),
    ("fast", r"is not real numbers|has shape"),
])
def test_bad_actions_give_one_line_errors(action, match):
    env = make(task="Cruise")
    env.reset(seed=0)
    with pytest.raises(EnvError, match=match) as e:
        env.step(action)
    assert "robofish/Cruise-v0" in str(e.value) and "\n" not in str(e.value)


def test_bad_seeds_options_and_arguments():
    env = make(task="DepthHold")
    for seed in (-1, 1.5, "7", True):
        with pytest.raises(EnvError, match="seed must be a non-negative integer"):
            env.reset(seed=seed)
    with pytest.raises(EnvError, match="unknown reset option 'targte'.*depth_ref"):
        env.reset(seed=0, options={"targte": 1})
    with pytest.raises(EnvError, match=r"'depth_ref' = 2.0 is outside \[0.05, 0.85\]"):
        env.reset(seed=0, options={"depth_ref": 2.0})
    with pytest.raises(EnvError, match="not inside the tank"):
        env.reset(seed=0, options={"start": [0, 0, -0.1]})
    obs, _ = env.reset(seed=0, options={"depth_ref": 0.4, "start": [0, 0, 0.3], "yaw": 0.0})
    e0, _ = _slice(env.core, "depth_error")
    assert obs[e0] == pytest.approx(0.1, abs=1e-4)
    with pytest.raises(EnvError, match="step\\(\\) after the episode ended|call reset"):
        make(task="Cruise").step(np.zeros(3))
    with pytest.raises(EnvError, match="control_period = 0.052 s must be a positive multiple of dt = 0.005 s"):
        make(task="Cruise", control_period=0.052)
    with pytest.raises(EnvError, match="unknown task 'Swim'"):
        make(task="Swim")
    with pytest.raises(EnvError, match="obs='sensors' reads an IMU.*lacks an IMU"):
        make("robofish", task="Cruise", obs="sensors")


def test_any_assembly_is_the_plant(tmp_path):
    """A user's variant (here: the depth-hold autopilot in the loop) trains without code: the task
    drives the commands the assembly still has and feeds its set-point input."""
    env = make("robofish-depth-hold", task="DepthHold")
    assert [c.label for c in env.core.commands] == ["f", "P"]   # O1 = O2 belong to the autopilot
    env.reset(seed=2, options={"depth_ref": 0.5, "start": [0, 0, 0.3], "yaw": 0.0})
    assert env.core.plant.sim.inputs()["depth_ref"][0] == 0.5
    variant = tmp_path / "two-tails.yaml"
    variant.write_text("name: heavy\nextends: robofish.yaml\nblocks:\n  weight:\n    params: {m: 3.2 kg}\n", encoding="utf-8")
    env = make(str(variant), task="PoseControl")
    env.reset(seed=0)
    assert env.core.plant.sim.get_param("weight.m")[0, 0] == 3.2


def test_cruise_rewards_approach_and_ends_outside_the_tank():
    """Physics of the reward: swimming at the target earns its approach; a fish placed at a wall
    and swimming into it terminates with -10."""
    env = make(task="Cruise")
    swim = np.array([-0.2, 1 / 6, 0.0])              # f = 2 Hz, P3 = 15°, O3 = 0
    env.reset(seed=0, options={"start": [-1.0, 0, 0.4], "yaw": 0.0, "target": [0.0, 0, 0.4]})
    total = sum(env.step(swim)[1] for _ in range(100))
    d = np.linalg.norm(env.core.readings.position[0] - [0.0, 0, 0.4])
    assert total == pytest.approx(10 * (1.0 - d), abs=1e-9) and d < 0.9   # it swam toward it
    env.reset(seed=0, options={"start": [1.9, 0, 0.4], "yaw": 0.0, "target": [1.0, 0, 0.4]})
    for _ in range(400):
        obs, r, te, tr, info = env.step(swim)
        if te:
            break
    assert te and info["left_tank"] and r == -10.0 and env.core.readings.position[0, 0] > TANK_MAX[0]


def test_depth_hold_reward_sign_follows_the_error():
    """Positive pectoral offsets dive (docs/sensors-control.md): with the set-point below the fish,
    diving earns more than surfacing."""
    out = []
    for o in (1.0, -1.0):
        env = make(task="DepthHold")
        env.reset(seed=1, options={"depth_ref": 0.5, "start": [0, 0, 0.4], "yaw": 0.0})
        out.append(sum(env.step(np.array([-0.2, 0.33, o]))[1] for _ in range(100)))
    assert out[0] > out[1]
    assert np.all(TANK_MIN <= env.core.readings.position[0])


@pytest.mark.parametrize("value", [np.nan, 1e300])
def test_divergence_ends_the_episode_and_the_next_one_starts_clean(value):
    """A member whose state becomes non-finite (the simulator marks it) or absurdly large ends with
    -10 and info["diverged"]; its observation is zeros (finite float32), and the reset revives it."""
    env = make(task="Cruise")
    env.reset(seed=0)
    sim = env.core.plant.sim
    off, _ = sim.layout.state_decl("body.V")
    sim.X[0, off] = value
    obs, r, te, tr, info = env.step(np.zeros(3))
    assert te and r == -10.0 and info["diverged"] and not info["left_tank"]
    assert np.all(obs == 0) and obs.dtype == np.float32
    obs, _ = env.reset()
    assert not sim.failed[0] and np.all(np.isfinite(obs))
    obs, r, te, tr, info = env.step(np.zeros(3))
    assert not te and not info["diverged"]


def test_baseline_tools_score_policies_on_the_same_episodes():
    """train.py: a depth-holding linear law (full flapping, offset following the error) beats the
    random policy on the same held-out episodes; CEM runs and records its curve; bad CLI values exit 2."""
    from robofish.envs import train
    mk = train.vector("DepthHold", max_episode_steps=60)
    core = mk(1).core
    e = _slice(core, "depth_error")[0]
    law = lambda obs: np.stack([np.ones(len(obs)), np.full(len(obs), 0.5), np.tanh(20 * obs[:, e])], 1)  # noqa: E731
    held = train.episode_returns(mk, law, 4, 7)
    rand = train.episode_returns(mk, train.random_policy(3, 0), 4, 7)
    assert held.shape == (4,) and held.mean() > rand.mean()
    out = train.cem("DepthHold", 2, 4, 1, 0.5, 0, progress=False, train_steps=5)
    assert [c["generation"] for c in out["curve"]] == [1, 2] and np.isfinite(out["theta"]).all()
    assert train.main(["--generations", "0"]) == 2


def test_human_render_mode_drives_a_viser_scene(monkeypatch):
    pytest.importorskip("viser")
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setenv("ROBOFISH_VIEWER_PORT", str(port))
    env = make(task="Cruise", render_mode="human")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            env.reset(seed=0)
            for _ in range(3):
                env.step(np.array([0.2, 0.3, 0.0]))
        old_api = [str(w.message) for w in caught if "deprecated" in str(w.message)]
        assert old_api == [], old_api  # the scene is drawn with viser's current names (points, thickness)
        p = env.core.readings.position[0]
        assert np.allclose(env._renderer.fish.position, [p[0], p[1], -p[2]])   # Z down -> viser's z up
        assert len(env._renderer.points) == 4
    finally:
        env.close()


def test_schooling_station_keeping_physics():
    """Schooling: the leader flies the episode's course (its inputs are the course); the observation
    places the leader ahead and the reward is -10 x the observed distance to the station; a
    follower that swims like the leader earns more than one at rest, which falls behind, is lost
    (> 1.5 m) and ends with -10."""
    course, lead = [2.0, 30.0, -2.0], [-1.0, -0.5, 0.45, 0.0]
    returns, ends = [], []
    for action in (np.array([-0.2, 1 / 3, 0.0]), np.array([-1.0, 0.0, 0.0])):   # f 2 Hz, P3 30° / at rest
        env = make(task="Schooling")
        obs, _ = env.reset(seed=4, options={"course": course, "leader_start": lead})
        sim = env.core.plant.sim
        assert [sim.inputs()[k][0] for k in ("leader.f", "leader.P3", "leader.O3")] == course
        lb, st = _slice(env.core, "leader_body"), _slice(env.core, "station_body")
        assert 0.15 < obs[lb[0]] < 0.45                   # the leader 0.3 m ahead, give or take the start noise
        total, info = 0.0, {}
        for _ in range(env.core.max_steps):
            obs, r, te, tr, info = env.step(action)
            total += r
            if te or tr:
                break
            assert r == pytest.approx(-10 * np.linalg.norm(obs[st[0]:st[1]]), rel=1e-5)
            assert np.all(TANK_MIN < env.core.readings.leader_position[0]) and np.all(env.core.readings.leader_position[0] < TANK_MAX)
        returns.append(total)
        ends.append((te, tr, r, info.get("lost")))
    assert returns[0] > returns[1]
    assert ends[1] == (True, False, -10.0, True)          # at rest: lost
    with pytest.raises(EnvError, match=r"no block with the role 'body' \(a RigidBody\) in component 'follower'"):
        make("robofish", task="Schooling")


def test_one_member_rotation_fast_path_equals_the_batch_path_bit_for_bit():
    """Plant.rotation's Python-float path for one member gives the batch path's bits (eq. 23)."""
    env = make(task="Cruise")
    q = np.random.default_rng(0).normal(size=(64, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    batch = env.core.plant.rotation(q)
    one = np.concatenate([env.core.plant.rotation(q[i:i + 1]) for i in range(len(q))])
    assert one.shape == batch.shape == (64, 3, 3) and np.array_equal(one, batch)
    assert np.allclose(batch @ batch.transpose(0, 2, 1), np.eye(3), atol=1e-12)



def test_the_registration_finder_imports_nothing_for_other_modules():
    """The one-shot finder that registers the ids sees every import after ``import robofish``: it
    must not import anything before it knows the name is Gymnasium's (in an interpreter without
    importlib.util yet, importing it from inside the finder came back to the finder, recursively)."""
    import sys

    import robofish

    saved = sys.modules.pop("importlib.util")
    try:
        assert robofish._AfterGymnasium().find_spec("json") is None
        assert "importlib.util" not in sys.modules
    finally:
        sys.modules["importlib.util"] = saved


def test_the_compiled_code_a_simulator_runs_is_public_and_refused_without_one():
    """robofish.envs calls the backend's library itself, through Simulator.compiled_code."""
    from robofish.assembly import load_layout
    from robofish.errors import RobofishError
    from robofish.simulator import Simulator

    with pytest.raises(RobofishError, match="backend numpy runs no compiled library"):
        Simulator(load_layout("robofish"), backend="numpy").compiled_code()
    if shutil.which("cc") or shutil.which("gcc"):
        assert hasattr(Simulator(load_layout("robofish"), backend="c").compiled_code().lib, "rf_batch_advance")
