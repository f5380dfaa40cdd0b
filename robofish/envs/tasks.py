"""The tasks: where an episode starts, what the goal is, what the fish is told about it and how it
is rewarded.  Everything is per member over a batch ((N, ...) arrays), so one environment and a
vector of them run the same code.

All tasks share the tank of the instrumented prototype (docs/sensors-control.md): X in [-2, 2] m,
Y in [-1, 1] m, depth Z in [0, 0.9] m (Z down).  Leaving it, or diverging, ends the episode
(terminated) with reward -10.  The numbers of each task are in its docstring and docs/rl.md.
"""
from __future__ import annotations

import numpy as np

from .spaces import EnvError, option_vector

TANK_MIN = np.array([-2.0, -1.0, 0.0])
TANK_MAX = np.array([2.0, 1.0, 0.9])
FAIL_REWARD = -10.0
SUCCESS_REWARD = 10.0


def wrap(angle):
    return (angle + np.pi) % (2 * np.pi) - np.pi


def norm(v: np.ndarray) -> np.ndarray:
    """Row lengths of (N, 3) vectors: np.linalg.norm(v, axis=1)'s arithmetic without its checks
    (a third of the time on a few rows)."""
    return np.sqrt(np.add.reduce(v * v, axis=1))


class Readings:
    """What the tasks read of the plant after a period (true state, SI units), every member."""

    def __init__(self, plant):
        self.position, q, self.euler, self.V, self.omega = plant.body_outputs(("position", "q", "euler", "V", "omega"))
        # position (N, 3) m, inertial, Z down; euler (N, 3) rad; V (N, 3) m/s and omega (N, 3)
        # rad/s, body frame
        self.R = plant.rotation(q)                          # (N, 3, 3) body -> inertial
        if plant.leader is not None:                        # the leader fish of a two-fish task
            self.leader_position = plant.output(f"{plant.leader}.position")
            self.leader_yaw = plant.output(f"{plant.leader}.euler")[:, 2]

    def to_body(self, vectors: np.ndarray) -> np.ndarray:
        """Inertial vectors (N, 3) in the body frame: R^T v (einsum: a third of stacked matmul's time
        on a large batch)."""
        return np.einsum("nji,nj->ni", self.R, vectors)


class Task:
    """Base: subclasses set the class attributes and the four methods."""

    name = ""
    #: ((action label, (plant inputs it drives, ...)), ...)
    commands: tuple = ()
    episode_s = 30.0
    default_assembly = "robofish"
    sensors_assembly = "robofish-sensors"   # the default plant of obs="sensors"
    #: goal arrays per member: name -> shape of one member's value
    goal_shapes: dict = {}
    #: the task part of the observation: (name, size, unit, meaning)
    observation: tuple = ()
    #: reset options: name -> meaning
    options: dict = {}
    #: the component of the learning fish in a multi-fish assembly ("" a one-fish assembly), and
    #: of the leader it reads (None: no leader)
    fish = ""
    leader = None

    def sample(self, rng: np.random.Generator, options: dict, env_id: str) -> tuple:
        """(start position (3,), start yaw [rad], {goal: value}) of one new episode."""
        raise NotImplementedError

    def begin(self, s: Readings, goal: dict, members: np.ndarray):
        """Episode memories from the first observation (e.g. the distance to the target)."""

    def observe(self, s: Readings, goal: dict) -> np.ndarray:
        raise NotImplementedError

    def reward(self, s: Readings, goal: dict) -> tuple:
        """(reward (N,), success (N,) bool) of the period just stepped; updates the memories."""
        raise NotImplementedError

    def failed(self, goal: dict) -> np.ndarray | None:
        """Members whose episode failed by the task's own rule (ends terminated, with the fail
        reward), or None."""
        return None

    def setpoints(self, s: Readings, goal: dict) -> dict:
        """Values for set-point inputs an assembly's autopilot may declare ({input: (N,)} in the
        input's unit): the task feeds them, so a closed-loop assembly flies the same task."""
        return {}

    # shared pieces
    @staticmethod
    def _start(rng, options, env_id, x=(-1.2, -0.8), y=(-0.3, 0.3), z=(0.3, 0.6), yaw=(-np.pi / 4, np.pi / 4)):
        p = option_vector(options, "start", 3, env_id)
        if p is None:
            p = np.array([rng.uniform(*x), rng.uniform(*y), rng.uniform(*z)])
        elif np.any(p <= TANK_MIN) or np.any(p >= TANK_MAX):
            raise EnvError(f"{env_id}: reset option 'start' = {list(p)} m is not inside the tank "
                           f"{list(TANK_MIN)}..{list(TANK_MAX)} m")
        a = option_vector(options, "yaw", 1, env_id)
        return p, float(rng.uniform(*yaw) if a is None else a[0])


def _los(position, target):
    """Line-of-sight bearing [deg] from the fish to the target, for a yaw_ref input."""
    d = target - position
    return np.degrees(np.arctan2(d[:, 1], d[:, 0]))


class Cruise(Task):
    """Reach a target point.  Start near X = -1 m, |Y| < 0.3 m, depth 0.3-0.6 m, yaw within ±45°;
    target 0.5-1.0 m away at ±90° from the start heading, at the start depth.  Commands f, P3, O3.
    Reward 10 per metre of approach each period; +10 and the episode ends (terminated) within
    0.1 m of the target.  Truncated after 40 s."""

    name = "Cruise"
    commands = (("f", ("f",)), ("P3", ("P3",)), ("O3", ("O3",)))
    episode_s = 40.0
    radius = 0.1
    goal_shapes = {"target": (3,), "distance": ()}
    observation = (("target_body", 3, "m", "target minus position, body frame"),
                   ("distance", 1, "m", "distance to the target"))
    options = {"start": "X, Y, Z [m]", "yaw": "start yaw [rad]", "target": "X, Y, Z [m]"}

    def sample(self, rng, options, env_id):
        p, yaw = self._start(rng, options, env_id)
        d, b = rng.uniform(0.5, 1.0), yaw + rng.uniform(-np.pi / 2, np.pi / 2)
        target = option_vector(options, "target", 3, env_id)
        if target is None:
            target = np.clip(p + d * np.array([np.cos(b), np.sin(b), 0.0]), TANK_MIN + 0.2, TANK_MAX - 0.2)
        return p, yaw, {"target": target, "distance": 0.0}

    def begin(self, s, goal, members):
        goal["distance"][members] = norm(goal["target"][members] - s.position[members])

    def observe(self, s, goal):
        rel = goal["target"] - s.position
        return np.concatenate([s.to_body(rel), norm(rel)[:, None]], axis=1)

    def reward(self, s, goal):
        d = norm(goal["target"] - s.position)
        r = 10.0 * (goal["distance"] - d)
        goal["distance"][:] = d
        success = d < self.radius
        return r + SUCCESS_REWARD * success, success

    def setpoints(self, s, goal):
        return {"yaw_ref": _los(s.position, goal["target"]), "depth_ref": goal["target"][:, 2]}


class DepthHold(Task):
    """Reach and hold a depth.  Set-point 0.25-0.65 m; start 0.05-0.15 m above or below it,
    |X| < 0.5 m, |Y| < 0.3 m, any yaw.  Commands f, P (P1 = P2), O (O1 = O2).  Reward
    -10 |Z - Z_ref| [m] each period (no success end).  Truncated after 30 s."""

    name = "DepthHold"
    commands = (("f", ("f",)), ("P", ("P1", "P2")), ("O", ("O1", "O2")))
    episode_s = 30.0
    goal_shapes = {"depth_ref": ()}
    observation = (("depth_error", 1, "m", "set-point minus depth (positive: go deeper)"),
                   ("target_body", 3, "m", "the set-point's offset (0, 0, Z_ref - Z) in the body frame"))
    options = {"start": "X, Y, Z [m]", "yaw": "start yaw [rad]", "depth_ref": "set-point depth [m]"}

    def sample(self, rng, options, env_id):
        ref = option_vector(options, "depth_ref", 1, env_id, 0.05, 0.85)
        ref = rng.uniform(0.25, 0.65) if ref is None else float(ref[0])
        z = float(np.clip(ref + rng.choice([-1.0, 1.0]) * rng.uniform(0.05, 0.15), 0.1, 0.8))
        p, yaw = self._start(rng, options, env_id, x=(-0.5, 0.5), z=(z, z), yaw=(-np.pi, np.pi))
        return p, yaw, {"depth_ref": ref}

    def observe(self, s, goal):
        e = goal["depth_ref"] - s.position[:, 2]
        off = np.zeros_like(s.position)
        off[:, 2] = e
        return np.concatenate([e[:, None], s.to_body(off)], axis=1)

    def reward(self, s, goal):
        err = np.abs(s.position[:, 2] - goal["depth_ref"])
        return -10.0 * err, np.zeros(len(err), dtype=bool)

    def setpoints(self, s, goal):
        return {"depth_ref": goal["depth_ref"]}


class PathFollow(Task):
    """Pass four waypoints in order.  Start at X = -1.5 m, |Y| < 0.3 m, depth 0.3-0.6 m, yaw within
    ±30°; waypoints at X = -1.0, -0.4, 0.2, 0.8 m, |Y| < 0.6 m, the start depth; a waypoint is
    passed within 0.15 m.  Commands f, P3, O3.  Reward 10 per metre of approach to the current
    waypoint, +5 per waypoint passed, +10 more and the end (terminated) after the last.  Truncated
    after 60 s."""

    name = "PathFollow"
    commands = Cruise.commands
    episode_s = 60.0
    radius = 0.15
    n_points = 4
    goal_shapes = {"waypoints": (4, 3), "index": (), "distance": ()}
    observation = (("waypoint_body", 3, "m", "current waypoint minus position, body frame"),
                   ("next_body", 3, "m", "the waypoint after it (the last one again at the end), body frame"),
                   ("remaining", 1, "1", "fraction of waypoints still ahead"))
    options = {"start": "X, Y, Z [m]", "yaw": "start yaw [rad]", "waypoints": "4 x (X, Y, Z) [m]"}

    def sample(self, rng, options, env_id):
        p, yaw = self._start(rng, options, env_id, x=(-1.5, -1.5), yaw=(-np.pi / 6, np.pi / 6))
        w = option_vector(options, "waypoints", 3 * self.n_points, env_id)
        if w is None:
            w = np.stack([[x, rng.uniform(-0.6, 0.6), p[2]] for x in (-1.0, -0.4, 0.2, 0.8)])
        return p, yaw, {"waypoints": w.reshape(self.n_points, 3), "index": 0.0, "distance": 0.0}

    def _points(self, goal, offset=0):
        i = np.minimum(goal["index"].astype(np.int64) + offset, self.n_points - 1)
        return goal["waypoints"][np.arange(len(i)), i]

    def begin(self, s, goal, members):
        goal["distance"][members] = norm(self._points(goal)[members] - s.position[members])

    def observe(self, s, goal):
        here = s.to_body(self._points(goal) - s.position)
        nxt = s.to_body(self._points(goal, 1) - s.position)
        left = (self.n_points - goal["index"]) / self.n_points
        return np.concatenate([here, nxt, left[:, None]], axis=1)

    def reward(self, s, goal):
        d = norm(self._points(goal) - s.position)
        r = 10.0 * (goal["distance"] - d)
        passed = d < self.radius
        goal["index"][:] = goal["index"] + passed
        done = goal["index"] >= self.n_points
        goal["distance"][:] = np.where(passed, norm(self._points(goal) - s.position), d)
        return r + 5.0 * passed + SUCCESS_REWARD * done, done

    def setpoints(self, s, goal):
        p = self._points(goal)
        return {"yaw_ref": _los(s.position, p), "depth_ref": p[:, 2]}


class PoseControl(Task):
    """Turn to a new heading (a U-turn at most) and stop turning.  Start |X| < 0.5 m, |Y| < 0.3 m,
    depth 0.3-0.6 m, any yaw; the target heading is 90-180° to either side.  Commands f, P3, O3.
    Reward -|heading error| / π each period; +10 and the end (terminated) once within 10° with
    |yaw rate| < 10°/s.  Truncated after 30 s."""

    name = "PoseControl"
    commands = Cruise.commands
    episode_s = 30.0
    goal_shapes = {"yaw_ref": ()}
    observation = (("heading_error", 2, "1", "sin and cos of target heading minus yaw"),
                   ("target_body", 3, "1", "unit vector along the target heading, body frame"))
    options = {"start": "X, Y, Z [m]", "yaw": "start yaw [rad]", "yaw_ref": "target heading [rad]"}

    def sample(self, rng, options, env_id):
        p, yaw = self._start(rng, options, env_id, x=(-0.5, 0.5), yaw=(-np.pi, np.pi))
        ref = option_vector(options, "yaw_ref", 1, env_id)
        turn = rng.choice([-1.0, 1.0]) * rng.uniform(np.pi / 2, np.pi)
        return p, yaw, {"yaw_ref": float(wrap(yaw + turn) if ref is None else wrap(ref[0]))}

    def observe(self, s, goal):
        e = wrap(goal["yaw_ref"] - s.euler[:, 2])
        ref = goal["yaw_ref"]
        d = np.stack([np.cos(ref), np.sin(ref), np.zeros_like(ref)], axis=1)
        return np.concatenate([np.sin(e)[:, None], np.cos(e)[:, None], s.to_body(d)], axis=1)

    def reward(self, s, goal):
        e = np.abs(wrap(goal["yaw_ref"] - s.euler[:, 2]))
        success = (e < np.radians(10.0)) & (np.abs(s.omega[:, 2]) < np.radians(10.0))
        return -e / np.pi + SUCCESS_REWARD * success, success

    def setpoints(self, s, goal):
        return {"yaw_ref": np.degrees(goal["yaw_ref"])}


class Schooling(Task):
    """Follow a leader fish and hold station 0.3 m straight behind it (bearing 180° from its
    heading) at its depth.  Plant: assembly ``schooling`` (components ``leader`` and ``follower``).
    The leader swims a course fixed per episode: f = 1.5-2.5 Hz, P3 = 30°, O3 = -4-0°, its other
    commands at rest: a gentle left turn (30-110° over the episode); it starts at X = -1.2 to -0.8 m,
    Y = -0.6 to -0.4 m, depth 0.3-0.6 m, yaw -30 to -10°, so it stays in the tank (|Y| < 0.9 m).  The follower
    starts on the station within ±0.1 m (each axis) and ±15° of the leader's yaw.  Commands f, P3,
    O3 (the follower's).  Reward -10 x the distance to the station [m] each period; the episode
    ends (terminated, -10) when the follower leaves the tank or diverges, or is more than 1.5 m from
    the leader (lost: info["lost"]).  Truncated after 15 s."""

    name = "Schooling"
    fish, leader = "follower.", "leader."
    commands = (("f", ("follower.f",)), ("P3", ("follower.P3",)), ("O3", ("follower.O3",)))
    episode_s = 15.0
    default_assembly = sensors_assembly = "schooling"   # the follower carries the IMU and pressure sensor
    station = 0.3       # m behind the leader
    lost = 1.5          # m
    goal_shapes = {"leader_start": (4,), "course": (3,), "lost": ()}
    observation = (("leader_body", 3, "m", "leader minus follower position, follower body frame"),
                   ("leader_heading", 2, "1", "sin and cos of the leader's yaw minus the follower's"),
                   ("station_body", 3, "m", "station minus follower position, follower body frame"))
    options = {"leader_start": "leader X, Y, Z [m], yaw [rad]", "course": "leader f [Hz], P3 [deg], O3 [deg]"}

    def sample(self, rng, options, env_id):
        course = option_vector(options, "course", 3, env_id)
        if course is None:
            course = np.array([rng.uniform(1.5, 2.5), 30.0, rng.uniform(-4.0, 0.0)])
        lead = option_vector(options, "leader_start", 4, env_id)
        if lead is None:
            lead = np.array([rng.uniform(-1.2, -0.8), rng.uniform(-0.6, -0.4), rng.uniform(0.3, 0.6),
                             np.radians(rng.uniform(-30.0, -10.0))])
        elif np.any(lead[:3] <= TANK_MIN) or np.any(lead[:3] >= TANK_MAX):
            raise EnvError(f"{env_id}: reset option 'leader_start' = {list(lead[:3])} m is not inside the tank "
                           f"{list(TANK_MIN)}..{list(TANK_MAX)} m")
        behind = lead[:3] - self.station * np.array([np.cos(lead[3]), np.sin(lead[3]), 0.0])
        p = np.clip(behind + rng.uniform(-0.1, 0.1, 3), TANK_MIN + 0.05, TANK_MAX - 0.05)
        yaw = float(wrap(lead[3] + np.radians(rng.uniform(-15.0, 15.0))))
        return p, yaw, {"leader_start": lead, "course": course, "lost": 0.0}

    def _station(self, s):
        return s.leader_position - self.station * np.stack(
            [np.cos(s.leader_yaw), np.sin(s.leader_yaw), np.zeros_like(s.leader_yaw)], axis=1)

    def observe(self, s, goal):
        e = wrap(s.leader_yaw - s.euler[:, 2])
        return np.concatenate([s.to_body(s.leader_position - s.position), np.sin(e)[:, None], np.cos(e)[:, None],
                               s.to_body(self._station(s) - s.position)], axis=1)

    def reward(self, s, goal):
        d = norm(self._station(s) - s.position)
        goal["lost"][:] = norm(s.leader_position - s.position) > self.lost
        return -10.0 * d, np.zeros(len(d), dtype=bool)

    def failed(self, goal) -> np.ndarray:
        return goal["lost"] > 0

    def setpoints(self, s, goal):
        c = goal["course"]
        return {"leader.f": c[:, 0], "leader.P3": c[:, 1], "leader.O3": c[:, 2]}


TASKS = {t.name: t for t in (Cruise, DepthHold, PathFollow, PoseControl, Schooling)}
