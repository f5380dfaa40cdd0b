"""N robofish environments in one batch (Gymnasium 1.x ``VectorEnv``): one call steps every member
on the vector C backend.  Next-step autoreset (Gymnasium's default): the step after a member's
episode ends returns its new episode's first observation, reward 0, and ignores its action.
``reset(seed=s)`` seeds member i with s + i, like ``gymnasium.vector.SyncVectorEnv``; member i then
equals ``FishEnv`` reset with seed s + i, transition for transition, bit for bit.
"""
from __future__ import annotations

import numpy as np

from ..extras import require

gym = require("gymnasium", "robofish's vector env", error=ImportError)  # the 'rl' extra, at robofish's lower bound
from gymnasium.utils import seeding  # noqa: E402
from gymnasium.vector import AutoresetMode  # noqa: E402
from gymnasium.vector.utils import batch_space  # noqa: E402

from .env import spaces_of  # noqa: E402
from .episodes import CONTROL_PERIOD, DT, Episodes  # noqa: E402
from .spaces import RATE_LIMIT, EnvError, check_actions, check_seed  # noqa: E402


class FishVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` members; the other arguments are :class:`robofish.envs.env.FishEnv`'s."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, task: str = "Cruise", assembly=None, obs: str = "state",
                 control_period: float = CONTROL_PERIOD, dt: float = DT, rate_limit: float = RATE_LIMIT,
                 max_episode_steps: int | None = None, render_mode: str | None = None, backend: str = "simd",
                 set: dict | None = None):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise EnvError(f"num_envs must be a positive integer, got {num_envs!r}")
        if render_mode is not None:
            raise EnvError(f"the vector environment does not render (render_mode = {render_mode!r}): "
                           f"render one FishEnv with the same seed instead")
        self.core = Episodes(task, int(num_envs), assembly, obs, control_period, dt, rate_limit,
                             max_episode_steps, backend, set)
        self.env_id = self.core.env_id
        self.num_envs = int(num_envs)
        self.render_mode = None
        self.single_action_space, self.single_observation_space = spaces_of(self.core)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._zero = np.zeros((self.num_envs, self.core.n_act))
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._all = np.ones(self.num_envs, dtype=bool)
        self._started = False

    @property
    def t(self) -> float:
        return self.core.plant.t

    def reset(self, *, seed=None, options=None):
        if isinstance(seed, (list, tuple, np.ndarray)):
            if len(seed) != self.num_envs:
                raise EnvError(f"{self.env_id}: {len(seed)} seeds for {self.num_envs} environments")
            seeds = [check_seed(s, self.env_id) for s in seed]
        else:
            s = check_seed(seed, self.env_id)
            seeds = [None if s is None else s + i for i in range(self.num_envs)]
        if seed is not None or not self._started:
            self._np_random, self._np_random_seed = seeding.np_random(seeds[0])
        self.core.restart_clock()
        self.core.rngs = [seeding.np_random(s)[0] for s in seeds]
        obs, _, _, _, info = self.core.step(self._zero, self._all, options)
        self._autoreset[:] = False
        self._started = True
        return obs, info

    def step(self, actions):
        if not self._started:
            raise EnvError(f"{self.env_id}: step() before reset(): call reset() first")
        a = check_actions(actions, self.num_envs, self.core.n_act, self.env_id, self.t)
        obs, reward, terminated, truncated, info = self.core.step(a, self._autoreset)
        self._autoreset = terminated | truncated
        return obs, reward, terminated, truncated, info
