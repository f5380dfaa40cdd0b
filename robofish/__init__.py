"""robofish: 3D dynamics of a fin-actuated robotic fish as composable causal blocks.

The public API (stable; imported lazily, so ``import robofish`` stays cheap):

* blocks of your own: :class:`Block`, :class:`Port`, :class:`State`, :class:`Param`, :func:`register`,
  :data:`ALL`, and for kernels :func:`where`, :func:`clip`, :func:`kernel_helper`
  (``docs/blocks.md``);
* models: :func:`load` -> :class:`Model` with ``simulate`` -> :class:`Run` (``docs/api.md``);
* errors: :class:`RobofishError` and its subclasses;
* reinforcement learning: :mod:`robofish.envs`, registered with Gymnasium as ``robofish/Cruise-v0``,
  ``robofish/DepthHold-v0``, ``robofish/PathFollow-v0``, ``robofish/PoseControl-v0`` (``docs/rl.md``).
"""
__version__ = "0.1.0"

#: public name -> module that defines it
_EXPORTS = {
    **dict.fromkeys(("Block", "Port", "State", "Param", "register", "registry", "where", "clip",
                     "kernel_helper", "ALL"), "robofish.framework"),
    **dict.fromkeys(("load", "Model", "Run"), "robofish.api"),
    **dict.fromkeys(("RobofishError", "AssemblyError", "CommandError", "SimulationError"), "robofish.errors"),
}
__all__ = sorted(_EXPORTS)


def __getattr__(name):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'robofish' has no attribute '{name}'")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))


from robofish.envs.registration import install as _install_envs  # noqa: E402  (cheap: no gymnasium import)

_install_envs()
