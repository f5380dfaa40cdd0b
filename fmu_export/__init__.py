"""Export assemblies as FMI co-simulation FMUs (native C, or Python-backed with pythonfmu / pythonfmu3)
and check them in FMI tools."""


def build_fmu(*args, **kwargs):
    from .builder import build_fmu as _build
    return _build(*args, **kwargs)


def build_native_fmu(*args, **kwargs):
    from .native.builder import build_native_fmu as _build
    return _build(*args, **kwargs)


def bench_fmu(fmu_path, duration: float = 10.0, comm_step: float = 0.01, **kwargs) -> dict:
    from .bench import bench_fmu as _bench
    return _bench(fmu_path, duration, comm_step, **kwargs)


__all__ = ["build_fmu", "build_native_fmu", "bench_fmu"]
