"""Gymnasium environments on the robofish simulator (``pip install 'robofish[rl]'``; docs/rl.md).

    import gymnasium as gym, robofish
    env = gym.make("robofish/Cruise-v0")                       # also DepthHold, PathFollow, PoseControl, Schooling
    envs = gym.make_vec("robofish/Cruise-v0", num_envs=1024, vectorization_mode="vector_entry_point")
    env = robofish.envs.make("my-variant.yaml", task="DepthHold")   # any assembly as the plant

Modules: ``tasks`` (goals, rewards, the numbers), ``spaces`` (actions and checks), ``plant`` (the
batch), ``episodes`` (the engine both envs share), ``env``, ``vector``, ``render``, ``bench``,
``train`` (baselines: random, autopilot, CEM).
"""
from __future__ import annotations

TASK_NAMES = ("Cruise", "DepthHold", "PathFollow", "PoseControl", "Schooling")


def make(assembly=None, task: str = "Cruise", **kwargs):
    """A :class:`~robofish.envs.env.FishEnv` of ``task`` with ``assembly`` as the plant (a name or a
    YAML path; default the task's); ``num_envs=N`` gives a :class:`~robofish.envs.vector.FishVectorEnv`."""
    if "num_envs" in kwargs:
        from .vector import FishVectorEnv
        return FishVectorEnv(task=task, assembly=assembly, **kwargs)
    from .env import FishEnv
    return FishEnv(task=task, assembly=assembly, **kwargs)
