"""Episodes of a task on N members of a plant: the one engine behind :class:`robofish.envs.env.FishEnv`
(N = 1) and :class:`robofish.envs.vector.FishVectorEnv`.

A call to :meth:`Episodes.step` steps every member one control period: members flagged ``restart``
begin a new episode instead (placed, their action ignored, the assembly's input start values held
for the period: Gymnasium's next-step autoreset), the others apply their action.
"""
from __future__ import annotations

import numpy as np

from .plant import Plant
from .spaces import RATE_LIMIT, EnvError, check_options, commands_of
from .readings import BATCH, BatchReadings
from .tasks import FAIL_REWARD, TANK_MAX, TANK_MIN, TASKS

OBS_KINDS = ("state", "sensors")
CONTROL_PERIOD = 0.05   # s
DT = 0.005              # s, RK4 step (docs/performance.md: 5 ms is within 0.05 mm of 0.5 ms after 60 s)
DIVERGED = 1e6          # an observed value beyond this (SI units) counts as divergence


def resolve_task(task) -> type:
    if isinstance(task, str):
        key = task.removeprefix("robofish/").split("-v")[0]
        if key not in TASKS:
            raise EnvError(f"unknown task '{task}' (tasks: {', '.join(TASKS)})")
        return TASKS[key]
    raise EnvError(f"task must be a task name ({', '.join(TASKS)}), got {task!r}")


class Episodes:
    def __init__(self, task, n: int, assembly=None, obs: str = "state", control_period: float = CONTROL_PERIOD,
                 dt: float = DT, rate_limit: float = RATE_LIMIT, max_episode_steps: int | None = None,
                 backend: str = "simd", set: dict | None = None, env_id: str | None = None):
        from ..api import load

        self.task = resolve_task(task)()
        self.env_id = env_id or f"robofish/{self.task.name}-v0"
        if obs not in OBS_KINDS:
            raise EnvError(f"{self.env_id}: obs = {obs!r} (choose from {', '.join(OBS_KINDS)})")
        if not (isinstance(rate_limit, (int, float)) and rate_limit > 0):
            raise EnvError(f"{self.env_id}: rate_limit = {rate_limit!r} must be a positive fraction of the range per second")
        if assembly is None:
            assembly = self.task.sensors_assembly if obs == "sensors" else self.task.default_assembly
        self.assembly = str(assembly)
        self.plant = Plant(load(assembly, set=set).layout, n, control_period, dt, backend,
                           self.task.fish, self.task.leader)
        self.obs_kind = obs
        p = self.plant
        if obs == "sensors" and (p.imu is None or p.pressure is None):
            raise EnvError(f"{self.env_id}: obs='sensors' reads an IMU and a PressureSensor block, and assembly "
                           f"'{p.layout.diagram.name}' lacks {'an IMU' if p.imu is None else 'a PressureSensor'} "
                           f"(use robofish-sensors or a variant of it, or obs='state')")
        self.N = int(n)
        self.commands = commands_of(p.inputs, self.task.commands, self.env_id)
        self.n_act = len(self.commands)
        self.max_steps = int(max_episode_steps or round(self.task.episode_s / control_period))
        self.step_limit = rate_limit * control_period * 2.0  # in action units ([-1, 1] spans 2)
        self.observation = self._observation_layout()
        self.obs_dim = sum(size for _, size, _, _ in self.observation)
        self.goal = {k: np.zeros((n,) + shape) for k, shape in self.task.goal_shapes.items()}
        start = np.array([c.to_action(p.start_inputs[c.inputs[0]]) for c in self.commands])
        self.start_action = np.clip(start, -1.0, 1.0)
        self.action = np.tile(self.start_action, (n, 1))     # the applied commands, action units
        # the commands' input columns, once: every input a command drives, and the command's index
        self._lo = np.array([c.lo for c in self.commands])
        self._span = np.array([c.hi - c.lo for c in self.commands])
        self._drives = np.array([j for j, c in enumerate(self.commands) for _ in c.inputs])
        self._columns = np.array([p.layout.input_column[name] for c in self.commands for name in c.inputs])
        self.steps = np.zeros(n, dtype=np.int64)
        self.rngs: list = [None] * n
        self._setpoints = None
        # whether the plant has any of the task's set-point inputs (the names are the task's, fixed)
        probe = self.task.setpoints((np.zeros(n),) * 3, {k: v.copy() for k, v in self.goal.items()}, BATCH)
        self._feeds_setpoints = any(name in p.inputs for name in probe)
        self._position = np.zeros((n, 3))
        self.readings = None

    # ---------------------------------------------------------------------------- layout
    def _observation_layout(self) -> list:
        p = self.plant
        if self.obs_kind == "sensors":
            common = [("imu_attitude", 3, "rad", f"{p.imu}.attitude: roll, pitch, yaw"),
                      ("imu_rate", 3, "rad/s", f"{p.imu}.rate: body angular rate"),
                      ("imu_accel", 3, "m/s^2", f"{p.imu}.accel: specific force, body frame"),
                      ("depth", 1, "m", f"{p.pressure}.depth: depth from pressure")]
        else:
            common = [("depth", 1, "m", "Z, down positive"),
                      ("V", 3, "m/s", "body velocity"),
                      ("omega", 3, "rad/s", "body angular velocity"),
                      ("gravity_body", 3, "1", "unit vertical (down) in the body frame: roll and pitch")]
            if p.cpg is not None:
                n_fins = p.layout.blocks[p.cpg].outputs[0].size
                common.append(("zeta", n_fins, "rad", f"{p.cpg}.zeta: fin angles"))
        common.append(("command", self.n_act, "1", "applied commands, action units ("
                       + ", ".join(c.label for c in self.commands) + ")"))
        return common + list(self.task.observation)

    # --------------------------------------------------------------------------- stepping
    def restart_clock(self):
        self.plant.restart_clock()

    def step(self, actions: np.ndarray, restart: np.ndarray, options: dict | None = None):
        """One period for all: ``actions`` (N, n_act) checked, ``restart`` (N,) bool members that
        begin an episode (with reset ``options``).  Returns obs, reward, terminated, truncated, info."""
        p, task = self.plant, self.task
        members = np.flatnonzero(restart)
        opts = check_options(options, task.options, self.env_id) if len(members) else {}
        # commands: rate limited toward the action; a restarting member holds the start values
        # (clip as maximum and minimum: the same values, a fraction of np.clip's time on a few rows)
        step = np.minimum(np.maximum(actions - self.action, -self.step_limit), self.step_limit)
        moved = np.minimum(np.maximum(self.action + step, -1.0), 1.0)
        self.action = np.where(restart[:, None], self.start_action, moved) if len(members) else moved
        position = self._position
        if len(members):
            self._begin(members, opts)
            position = position.copy()
            position[members] = self._start_position
        # Command.to_input for every command at once (the same arithmetic, element by element)
        # (no clip: the applied action is in [-1, 1] and rounding is monotonic, so this is in
        # [lo, lo + span], the bounds a clip would apply)
        commanded = self._lo + (self.action + 1.0) * 0.5 * self._span
        columns, values = self._columns, commanded[:, self._drives]
        if self._feeds_setpoints:
            columns, values = self._with_setpoints(task.setpoints(BATCH.columns(position), self.goal, BATCH),
                                                   columns, values)
        p.sim.set_input_columns(columns, values, outputs=False)   # the advance computes the other signals
        p.advance()
        with np.errstate(all="ignore"):  # a diverged member's values may overflow; it is handled below
            return self._conclude(p, task, members)

    def _with_setpoints(self, setpoints: dict, columns, values):
        """The task's set-points for the inputs the plant has, clipped to their ranges (a diverged
        member's held at the start value), after the commands' columns and values."""
        p = self.plant
        extra_columns, extra = [], []
        for name, v in setpoints.items():
            if name in p.inputs:
                si = p.inputs[name]
                extra_columns.append(p.layout.input_column[name])
                extra.append(np.where(np.isfinite(v), np.clip(v, si.min, si.max), p.start_inputs[name]))
        if not extra:
            return columns, values
        return (np.concatenate([columns, extra_columns]),
                np.concatenate([values, np.stack(extra, axis=1)], axis=1))

    def _conclude(self, p, task, members):
        s = BatchReadings(p)
        self.readings = s
        self._position = s.position
        fresh = {k: v[members].copy() for k, v in self.goal.items()} if len(members) else None
        reward, success = task.reward(s, self.goal)
        if success is False:
            success = np.zeros(self.N, dtype=bool)
        if len(members):  # a new episode's goal is as sampled; its memories start from this reading
            for k, v in fresh.items():
                self.goal[k][members] = v
            for k, v in task.begin(s, self.goal).items():
                self.goal[k][members] = v[members]
        obs = self._observe(s)
        # (reductions along a short axis are slow in numpy: the position's three columns or'ed, and
        # the observation's rows reduced only when some value is beyond the limit)
        outside = (s.position < TANK_MIN) | (s.position > TANK_MAX)
        out = outside[:, 0] | outside[:, 1] | outside[:, 2]
        # diverged: non-finite (the simulator's mark) or beyond DIVERGED in any observed SI value
        bad = p.sim.failed | _rows_any(~(np.abs(obs) < DIVERGED))
        lost = task.failed(self.goal)  # the task's own failure (the leader lost): ends like leaving the tank
        fail = out | bad if lost is None else out | bad | lost
        terminated = success | fail
        reward = np.where(fail, FAIL_REWARD, reward)
        self.steps += 1
        truncated = ~terminated & (self.steps >= self.max_steps)
        obs[bad] = 0.0
        info = {"success": success & ~fail, "left_tank": out & ~bad, "diverged": bad}
        if lost is not None:
            info["lost"] = lost & ~out & ~bad
        if len(members):  # a restarting member's period is its new episode's first: no reward, no end
            for flags in (terminated, truncated, *info.values()):
                flags[members] = False
            reward[members] = 0.0
            self.steps[members] = 0
        return obs.astype(np.float32), reward, terminated, truncated, info

    def _begin(self, members: np.ndarray, options: dict):
        starts, yaws, seeds = [], [], []
        for m in members:
            rng = self.rngs[m]
            pos, yaw, goal = self.task.sample(rng, options, self.env_id)
            for k, v in goal.items():
                self.goal[k][m] = v
            starts.append(pos)
            yaws.append(yaw)
            seeds.append(int(rng.integers(0, 2 ** 63)))
        self._start_position = np.array(starts)
        leader = None
        if self.plant.leader is not None:  # the task samples the leader's start pose with its goal
            lead = self.goal["leader_start"][members]
            leader = (lead[:, :3], lead[:, 3])
        self.plant.place(members, self._start_position, np.array(yaws), np.array(seeds, dtype=np.uint64), leader)
        self.steps[members] = 0

    def _observe(self, s: BatchReadings) -> np.ndarray:
        p = self.plant
        if self.obs_kind == "sensors":
            parts = [p.output(f"{p.imu}.attitude"), p.output(f"{p.imu}.rate"),
                     p.output(f"{p.imu}.accel"), p.output(f"{p.pressure}.depth")]
        else:
            parts = [s.position[:, 2:3], s.V, s.omega, np.stack(s.rot[2], axis=1)]
            if p.cpg is not None:
                parts.append(p.output(f"{p.cpg}.zeta"))
        parts += [self.action, np.stack(self.task.observe(s, self.goal), axis=1)]
        return np.concatenate(parts, axis=1)


def _rows_any(mask: np.ndarray) -> np.ndarray:
    """(N,) whether each row of an (N, k) boolean mask has a True: one pass over the whole mask,
    and the per-row reduction only when it has one."""
    if not np.logical_or.reduce(mask, axis=None):
        return np.zeros(len(mask), dtype=bool)
    return np.logical_or.reduce(mask, axis=1)
