"""Episodes of one member on Python floats: the engine of a single :class:`robofish.envs.env.FishEnv`.

:class:`robofish.envs.episodes.Episodes` steps N members with numpy; on one member its ~100 numpy
calls on one-row arrays (1-2 µs each) cost several times the physics.  This is the same period
(rate limit, commands, set-points, readings, the task's maths, observation, ends) on floats: the
task code is the batch's (robofish.envs.tasks on :data:`robofish.envs.readings.ONE`), the glue
below repeats :meth:`Episodes.step` operation for operation, so a single env equals a member of a
vector env bit for bit (tests/test_envs.py compares them through autoresets).
"""
from __future__ import annotations

import math

import numpy as np

from .episodes import DIVERGED, Episodes
from .readings import ONE, OneReadings, one_member_signals
from .spaces import check_options
from .tasks import FAIL_REWARD, TANK_MAX, TANK_MIN

_LO, _HI = TANK_MIN.tolist(), TANK_MAX.tolist()


def _as_slice(columns: np.ndarray):
    """Input columns in an arithmetic progression as the slice they are (a view: a third less of
    ``set_input_columns``' time than an index array), else the index array."""
    c = np.asarray(columns, dtype=np.int64)
    step = int(c[1] - c[0]) if len(c) > 1 else 1
    if step > 0 and np.array_equal(c, np.arange(c[0], c[0] + step * len(c), step)):
        return slice(int(c[0]), int(c[0]) + step * (len(c) - 1) + 1, step)
    return c


def _floats(value):
    """A goal value as the one-member maths holds it: a float, a tuple of floats, or of tuples."""
    v = np.asarray(value, dtype=float)
    return float(v) if v.ndim == 0 else tuple(map(tuple, v.tolist())) if v.ndim == 2 else tuple(v.tolist())


class OneEpisode(Episodes):
    """:class:`Episodes` of one member (the same arguments, ``n`` = 1).  ``goal``, ``action`` and
    ``steps`` read as the batch's (1, ...) arrays; the stepping holds them as floats."""

    def __init__(self, task, *args, **kwargs):
        super().__init__(task, 1, *args, **kwargs)
        p = self.plant
        self._lo_of = [self._lo[j] for j in self._drives.tolist()]
        self._span_of = [self._span[j] for j in self._drives.tolist()]
        self._drives_of = self._drives.tolist()
        self._start = self.start_action.tolist()
        self._setpoint_inputs = None      # [(name, min, max, start)] of the set-points the plant has
        self._input_columns = _as_slice(self._columns)
        # every signal a period reads, in one gather: the readings', then the observed blocks' outputs
        if self.obs_kind == "sensors":
            observed = [f"{p.imu}.attitude", f"{p.imu}.rate", f"{p.imu}.accel", f"{p.pressure}.depth"]
        else:
            observed = [f"{p.cpg}.zeta"] if p.cpg is not None else []
        signals = one_member_signals(p)
        self._observed_from = len(signals)
        signals += [i for k in observed for i in range(*p.layout.output_slice(k).indices(10 ** 9))]
        self._signals = np.array(signals, dtype=np.intp)
        self._xyz = (0.0, 0.0, 0.0)

    # the batch's views of the state held as floats
    goal = property(lambda self: {k: np.array(v).reshape((1,) + np.shape(v)) for k, v in self.memory.items()},
                    lambda self, arrays: setattr(self, "memory", {k: _floats(v[0]) for k, v in arrays.items()}))
    action = property(lambda self: np.array([self._act]),
                      lambda self, rows: setattr(self, "_act", np.asarray(rows, dtype=float)[0].tolist()))
    steps = property(lambda self: np.array([self._steps]),
                     lambda self, counts: setattr(self, "_steps", int(np.asarray(counts)[0])))

    def step(self, actions, restart, options=None):
        """:meth:`Episodes.step`'s interface: (1, n_act) actions, (1,) restart; (1, ...) results."""
        obs, reward, terminated, truncated, info = self.step_one(None if restart[0] else actions[0].tolist(), options)
        return (obs[None], np.array([reward]), np.array([terminated]), np.array([truncated]),
                {k: np.array([v]) for k, v in info.items()})

    def step_one(self, action: list | None, options: dict | None = None):
        """One period: ``action`` the checked action (floats), or None to begin an episode (with
        reset ``options``).  Returns obs (float32 array), reward, terminated, truncated, info."""
        p, task = self.plant, self.task
        if action is None:
            self._begin_one(check_options(options, task.options, self.env_id))
            act = self._act = list(self._start)
            xyz = self._start_xyz
        else:   # rate limited toward the action, inside [-1, 1] (Episodes.step's order of operations)
            lim, nlim = self.step_limit, -self.step_limit
            act = self._act = [min(max(x + min(max(a - x, nlim), lim), -1.0), 1.0) for x, a in zip(self._act, action)]
            xyz = self._xyz
        values = [lo + (act[j] + 1.0) * 0.5 * span for lo, j, span in zip(self._lo_of, self._drives_of, self._span_of)]
        if self._feeds_setpoints:
            values += self._setpoint_values(task.setpoints(xyz, self.memory, ONE))
        p.sim.set_input_columns(self._input_columns, values, outputs=False)   # a list broadcasts over the one row
        p.advance()
        return self._conclude_one(p, task, action is None)

    def _setpoint_values(self, setpoints: dict) -> list:
        if self._setpoint_inputs is None:   # the set-points the plant has, in the task's order (fixed)
            p = self.plant
            self._setpoint_inputs = [(n, float(p.inputs[n].min), float(p.inputs[n].max), p.start_inputs[n])
                                     for n in setpoints if n in p.inputs]
            self._input_columns = _as_slice(np.concatenate([self._columns, [p.layout.input_column[n]
                                                                            for n, *_ in self._setpoint_inputs]]))
        return [min(max(setpoints[n], lo), hi) if math.isfinite(setpoints[n]) else start
                for n, lo, hi, start in self._setpoint_inputs]

    def _conclude_one(self, p, task, restarting: bool):
        values = p.sim.Y.take(self._signals).tolist()     # row 0 of the C-contiguous (N, signals)
        s = OneReadings(values, p.leader is not None)
        self.readings = s
        self._xyz = s.xyz
        memory = self.memory
        if restarting:   # its first period: no reward, no end; the memories start from this reading
            reward, success = 0.0, False
            memory.update(task.begin(s, memory))
        else:
            reward, success = task.reward(s, memory)
        obs = self._observe_one(s, values[self._observed_from:])
        x, y, z = s.xyz
        out = x < _LO[0] or x > _HI[0] or y < _LO[1] or y > _HI[1] or z < _LO[2] or z > _HI[2]   # NaN: not out
        # |v| < DIVERGED for all: max and min bound the numbers, a NaN makes the sum NaN
        total = sum(obs)
        bad = p.sim.failed.item(0) or not (max(obs) < DIVERGED and min(obs) > -DIVERGED and total == total)
        lost = task.failed(memory)
        fail = out or bad or bool(lost)
        terminated = bool(success) or fail
        self._steps += 1
        truncated = not terminated and self._steps >= self.max_steps
        info = {"success": bool(success) and not fail, "left_tank": out and not bad, "diverged": bad}
        if lost is not None:
            info["lost"] = bool(lost) and not out and not bad
        if restarting:
            terminated = truncated = False
            info = dict.fromkeys(info, False)
            self._steps = 0
        elif fail:
            reward = FAIL_REWARD
        obs = np.zeros(len(obs), dtype=np.float32) if bad else np.array(obs, dtype=np.float32)
        return obs, float(reward), terminated, truncated, info

    def _observe_one(self, s: OneReadings, observed: list) -> list:
        """Episodes._observe's columns; ``observed`` the sensor blocks' outputs (or the fin angles)."""
        obs = observed if self.obs_kind == "sensors" else [s.xyz[2], *s.uvw, *s.pqr, *s.rot[2], *observed]
        obs += self._act
        obs += self.task.observe(s, self.memory)
        return obs

    def _begin_one(self, options: dict):
        """:meth:`Episodes._begin` for the member."""
        rng = self.rngs[0]
        pos, yaw, goal = self.task.sample(rng, options, self.env_id)
        self.memory = {k: _floats(v) for k, v in goal.items()}
        seed = int(rng.integers(0, 2 ** 63))
        start = np.array([pos], dtype=float)
        self._start_xyz = tuple(start[0].tolist())
        leader = None
        if self.plant.leader is not None:   # the task samples the leader's start pose with its goal
            lead = np.array([goal["leader_start"]], dtype=float)
            leader = (lead[:, :3], lead[:, 3])
        self.plant.place(np.zeros(1, dtype=np.int64), start, np.array([yaw]), np.array([seed], dtype=np.uint64),
                         leader)
        self._steps = 0
