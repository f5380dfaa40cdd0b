"""Gymnasium registration of the robofish environments.

``import robofish`` calls :func:`register_envs` at once if Gymnasium is already imported, otherwise
right after Gymnasium's own import (a one-shot import hook in ``robofish/__init__.py``), so neither
import pays for the other.  The ``gymnasium.envs`` entry point in pyproject.toml names it too, for
hosts that load Gymnasium plugins.  The entry points are strings: nothing of the simulator loads
until ``make``.
"""
from __future__ import annotations

TASK_IDS = {"robofish/Cruise-v0": "Cruise", "robofish/DepthHold-v0": "DepthHold",
            "robofish/PathFollow-v0": "PathFollow", "robofish/PoseControl-v0": "PoseControl",
            "robofish/Schooling-v0": "Schooling"}
ENTRY_POINT = "robofish.envs.env:FishEnv"
VECTOR_ENTRY_POINT = "robofish.envs.vector:FishVectorEnv"


def register_envs() -> None:
    """Register every robofish id with Gymnasium (again is harmless)."""
    from gymnasium.envs.registration import register, registry

    for env_id, task in TASK_IDS.items():
        if env_id not in registry:
            register(id=env_id, entry_point=ENTRY_POINT, vector_entry_point=VECTOR_ENTRY_POINT,
                     kwargs={"task": task})
