"""One robofish environment (Gymnasium 1.x ``Env``): a task on a one-member batch of any assembly.

``reset(seed=s)`` starts the clock at t = 0; ``reset()`` without a seed starts the next episode on
the running clock, as a member of :class:`robofish.envs.vector.FishVectorEnv` does when it
autoresets, so the two give the same transitions bit for bit.
"""
from __future__ import annotations

import numpy as np

from ..extras import require

gym = require("gymnasium", "robofish's Gymnasium env", error=ImportError)  # the 'rl' extra, at robofish's lower bound
from .episodes import CONTROL_PERIOD, DT, Episodes  # noqa: E402
from .one_member import OneEpisode  # noqa: E402
from .spaces import RATE_LIMIT, EnvError, check_action, check_seed  # noqa: E402

RENDER_MODES = ("rgb_array", "human")


def spaces_of(core: Episodes):
    act = gym.spaces.Box(-1.0, 1.0, (core.n_act,), dtype=np.float32)
    obs = gym.spaces.Box(-np.inf, np.inf, (core.obs_dim,), dtype=np.float32)
    return act, obs


class FishEnv(gym.Env):
    """``task``: Cruise, DepthHold, PathFollow, PoseControl or Schooling; ``assembly``: any assembly (name or
    path; default the task's); ``obs``: "state" (true state) or "sensors" (IMU and pressure
    blocks); ``control_period`` [s]; ``dt`` [s] the RK4 step; ``rate_limit``: fraction of a
    command's range per second; ``set``: parameter values {"block.param": value}."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": int(round(1 / CONTROL_PERIOD))}

    def __init__(self, task: str = "Cruise", assembly=None, obs: str = "state", control_period: float = CONTROL_PERIOD,
                 dt: float = DT, rate_limit: float = RATE_LIMIT, max_episode_steps: int | None = None,
                 render_mode: str | None = None, backend: str = "simd", set: dict | None = None):
        self.core = OneEpisode(task, assembly, obs, control_period, dt, rate_limit, max_episode_steps, backend, set)
        self.env_id = self.core.env_id
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise EnvError(f"{self.env_id}: render_mode = {render_mode!r} (choose from {', '.join(RENDER_MODES)} or None)")
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": int(round(1 / control_period))}
        self.action_space, self.observation_space = spaces_of(self.core)
        self._done = True
        self._renderer = None

    @property
    def t(self) -> float:
        """The plant's clock [s]."""
        return self.core.plant.t

    def reset(self, *, seed=None, options=None):
        seed = check_seed(seed, self.env_id)
        super().reset(seed=seed)
        if seed is not None:
            self.core.restart_clock()
        self.core.rngs[0] = self.np_random
        obs, _, _, _, info = self.core.step_one(None, options)
        self._done = False
        if self._renderer is not None:
            self._renderer.new_episode()
        self._after_step()
        info["t"] = self.t
        return obs, info

    def step(self, action):
        if self._done:
            raise EnvError(f"{self.env_id}: step() after the episode ended (or before reset()): call reset() first")
        core = self.core
        obs, reward, terminated, truncated, info = core.step_one(check_action(action, core.n_act, self.env_id, self.t))
        self._done = terminated or truncated
        if self.render_mode is not None:
            self._after_step()
        info["t"] = self.t
        return obs, reward, terminated, truncated, info

    def _after_step(self):
        if self.render_mode is None:
            return
        if self._renderer is None:
            from .render import make_renderer
            self._renderer = make_renderer(self.render_mode, self.core)
        self._renderer.record()
        if self.render_mode == "human":
            self._renderer.show()

    def render(self):
        if self.render_mode is None:
            gym.logger.warn(f"{self.env_id}: render() without a render_mode (give render_mode='rgb_array' or 'human')")
            return None
        if self._renderer is None:
            from .render import make_renderer
            self._renderer = make_renderer(self.render_mode, self.core)
        return self._renderer.frame() if self.render_mode == "rgb_array" else self._renderer.show()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
