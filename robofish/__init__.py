"""robofish: 3D dynamics of a fin-actuated robotic fish as composable causal blocks.

The public API (stable; imported lazily, so ``import robofish`` stays cheap):

* blocks of your own: :class:`Block`, :class:`Port`, :class:`State`, :class:`Param`, :func:`register`,
  :data:`ALL`, and for kernels :func:`where`, :func:`clip`, :func:`kernel_helper`
  (``docs/blocks.md``);
* models: :func:`load` -> :class:`Model` with ``simulate`` -> :class:`Run` (``docs/api.md``);
* errors: :class:`RobofishError` and its subclasses;
* reinforcement learning: :mod:`robofish.envs`, registered with Gymnasium as ``robofish/Cruise-v0``,
  ``robofish/DepthHold-v0``, ``robofish/PathFollow-v0``, ``robofish/PoseControl-v0``, ``robofish/Schooling-v0`` (``docs/rl.md``).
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
    if name == "envs":  # the subpackage, on first use (robofish.envs.make)
        import importlib
        return importlib.import_module("robofish.envs")
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'robofish' has no attribute '{name}'")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))


# ------------------------------------------------------------ Gymnasium ids (robofish.envs)
class _AfterGymnasium:
    """One-shot meta-path finder: registers the robofish ids right after Gymnasium's own import, so
    ``import robofish`` imports neither Gymnasium nor any robofish module for it."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":  # before any import here: an import inside would come back to this finder
            return None
        import sys
        from importlib.util import find_spec

        if self in sys.meta_path:
            sys.meta_path.remove(self)
        spec = find_spec(name)
        loader = getattr(spec, "loader", None)
        if loader is None or not hasattr(loader, "exec_module"):
            return spec
        run = loader.exec_module

        def exec_module(module):
            run(module)
            _register_gymnasium_ids()

        loader.exec_module = exec_module
        return spec


def _register_gymnasium_ids():
    try:
        from .envs.registration import register_envs
    except ImportError:  # a copy of the package without robofish.envs (the Python-backed FMU's)
        return
    try:
        register_envs()
    except Exception as e:  # pragma: no cover - never break the user's import of Gymnasium
        import sys
        print(f"robofish: warning: could not register the Gymnasium environments ({e})", file=sys.stderr)


def _install_gymnasium_ids():
    import sys

    if hasattr(sys.modules.get("gymnasium"), "make"):
        _register_gymnasium_ids()
    elif not any(type(f).__name__ == "_AfterGymnasium" for f in sys.meta_path):
        sys.meta_path.insert(0, _AfterGymnasium())


_install_gymnasium_ids()
