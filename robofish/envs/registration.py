"""Gymnasium registration of the robofish environments, cheap enough for ``import robofish``.

``import robofish`` registers the ids at once if Gymnasium is already imported, otherwise right
after Gymnasium's own import (a one-shot import hook), so neither import pays for the other.  The
``gymnasium.envs`` entry point in pyproject.toml names :func:`register_envs` for hosts that load
Gymnasium plugins.  The entry points are strings: nothing of the simulator loads until ``make``.
"""
from __future__ import annotations

import sys

TASK_IDS = {"robofish/Cruise-v0": "Cruise", "robofish/DepthHold-v0": "DepthHold",
            "robofish/PathFollow-v0": "PathFollow", "robofish/PoseControl-v0": "PoseControl"}
ENTRY_POINT = "robofish.envs.env:FishEnv"
VECTOR_ENTRY_POINT = "robofish.envs.vector:FishVectorEnv"


def register_envs() -> None:
    """Register every robofish id with Gymnasium (again is harmless)."""
    from gymnasium.envs.registration import register, registry

    for env_id, task in TASK_IDS.items():
        if env_id not in registry:
            register(id=env_id, entry_point=ENTRY_POINT, vector_entry_point=VECTOR_ENTRY_POINT,
                     kwargs={"task": task})


class _AfterGymnasium:
    """Meta-path finder that registers the ids once Gymnasium's own import has finished."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        if self in sys.meta_path:
            sys.meta_path.remove(self)
        from importlib.util import find_spec

        spec = find_spec(name)
        loader = getattr(spec, "loader", None)
        if loader is None or not hasattr(loader, "exec_module"):
            return spec
        run = loader.exec_module

        def exec_module(module):
            run(module)
            try:
                register_envs()
            except Exception as e:  # pragma: no cover - never break the user's import of Gymnasium
                print(f"robofish: warning: could not register the Gymnasium environments ({e})", file=sys.stderr)

        loader.exec_module = exec_module
        return spec


def install() -> None:
    """Called by ``import robofish``."""
    gym = sys.modules.get("gymnasium")
    if gym is not None and hasattr(gym, "make"):
        register_envs()
    elif not any(isinstance(f, _AfterGymnasium) for f in sys.meta_path):
        sys.meta_path.insert(0, _AfterGymnasium())
