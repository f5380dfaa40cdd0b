"""The tasks: where an episode starts, what the goal is, what the fish is told about it and how it
is rewarded.  The maths is written on columns (robofish.envs.readings): ``s`` the readings, ``s.m``
their maths; a column is an (N,) array for a vector env and a Python float for a single env, so
both run this code and get the same bits.  ``goal`` holds each member's goal and memories: (N, ...)
arrays on a batch, floats and tuples of floats for one member (read vectors through
``s.m.columns``); a method updates a memory by assigning it (``goal["distance"] = d``).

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
TEN_DEGREES = float(np.radians(10.0))


def wrap(angle):
    return (angle + np.pi) % (2 * np.pi) - np.pi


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

    def begin(self, s, goal: dict) -> dict:
        """Episode memories from the first observation ({memory: column}, e.g. the distance to the
        target); the caller keeps them for the members that start an episode."""
        return {}

    def observe(self, s, goal: dict) -> tuple:
        """The task part of the observation: a column per element (``observation``'s order)."""
        raise NotImplementedError

    def reward(self, s, goal: dict) -> tuple:
        """(reward column, success column (bool) or False) of the period just stepped; updates
        the memories."""
        raise NotImplementedError

    def failed(self, goal: dict):
        """Members whose episode failed by the task's own rule (ends terminated, with the fail
        reward): a bool column, or None."""
        return None

    def setpoints(self, xyz: tuple, goal: dict, m) -> dict:
        """Values for set-point inputs an assembly's autopilot may declare ({input: column} in the
        input's unit) from the position columns ``xyz`` before the period: the task feeds them,
        so a closed-loop assembly flies the same task."""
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


def _los(xyz, target, m):
    """Line-of-sight bearing [deg] from the fish to the target, for a yaw_ref input."""
    return m.degrees(m.atan2(target[1] - xyz[1], target[0] - xyz[0]))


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

    def begin(self, s, goal):
        return {"distance": s.norm(s.minus(s.m.columns(goal["target"]), s.xyz))}

    def observe(self, s, goal):
        rel = s.minus(s.m.columns(goal["target"]), s.xyz)
        return (*s.to_body(rel), s.norm(rel))

    def reward(self, s, goal):
        d = s.norm(s.minus(s.m.columns(goal["target"]), s.xyz))
        r = 10.0 * (goal["distance"] - d)
        goal["distance"] = d
        success = d < self.radius
        return r + SUCCESS_REWARD * success, success

    def setpoints(self, xyz, goal, m):
        target = m.columns(goal["target"])
        return {"yaw_ref": _los(xyz, target, m), "depth_ref": target[2]}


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
        e = goal["depth_ref"] - s.xyz[2]
        return (e, *s.to_body((0.0, 0.0, e)))

    def reward(self, s, goal):
        return -10.0 * s.m.abs(s.xyz[2] - goal["depth_ref"]), False

    def setpoints(self, xyz, goal, m):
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

    @staticmethod
    def _point(goal, m, offset=0):
        """The current waypoint (``offset`` 1: the one after it; the last one at the end)."""
        return m.row_at(goal["waypoints"], goal["index"], offset)

    def begin(self, s, goal):
        return {"distance": s.norm(s.minus(self._point(goal, s.m), s.xyz))}

    def observe(self, s, goal):
        here = s.to_body(s.minus(self._point(goal, s.m), s.xyz))
        nxt = s.to_body(s.minus(self._point(goal, s.m, 1), s.xyz))
        left = (self.n_points - goal["index"]) / self.n_points
        return (*here, *nxt, left)

    def reward(self, s, goal):
        d = s.norm(s.minus(self._point(goal, s.m), s.xyz))
        r = 10.0 * (goal["distance"] - d)
        passed = d < self.radius
        goal["index"] = goal["index"] + passed
        done = goal["index"] >= self.n_points
        goal["distance"] = s.m.where(passed, s.norm(s.minus(self._point(goal, s.m), s.xyz)), d)
        return r + 5.0 * passed + SUCCESS_REWARD * done, done

    def setpoints(self, xyz, goal, m):
        p = self._point(goal, m)
        return {"yaw_ref": _los(xyz, p, m), "depth_ref": p[2]}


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
        m, ref = s.m, goal["yaw_ref"]
        e = wrap(ref - s.rpy[2])
        return (m.sin(e), m.cos(e), *s.to_body((m.cos(ref), m.sin(ref), 0.0)))

    def reward(self, s, goal):
        e = s.m.abs(wrap(goal["yaw_ref"] - s.rpy[2]))
        success = (e < TEN_DEGREES) & (s.m.abs(s.pqr[2]) < TEN_DEGREES)
        return -e / np.pi + SUCCESS_REWARD * success, success

    def setpoints(self, xyz, goal, m):
        return {"yaw_ref": m.degrees(goal["yaw_ref"])}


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
        (x, y, z), psi = s.leader_xyz, s.leader_psi
        return (x - self.station * s.m.cos(psi), y - self.station * s.m.sin(psi), z)

    def observe(self, s, goal):
        e = wrap(s.leader_psi - s.rpy[2])
        return (*s.to_body(s.minus(s.leader_xyz, s.xyz)), s.m.sin(e), s.m.cos(e),
                *s.to_body(s.minus(self._station(s), s.xyz)))

    def reward(self, s, goal):
        d = s.norm(s.minus(self._station(s), s.xyz))
        goal["lost"] = 1.0 * (s.norm(s.minus(s.leader_xyz, s.xyz)) > self.lost)
        return -10.0 * d, False

    def failed(self, goal):
        return goal["lost"] > 0

    def setpoints(self, xyz, goal, m):
        f, p3, o3 = m.columns(goal["course"])
        return {"leader.f": f, "leader.P3": p3, "leader.O3": o3}


TASKS = {t.name: t for t in (Cruise, DepthHold, PathFollow, PoseControl, Schooling)}
