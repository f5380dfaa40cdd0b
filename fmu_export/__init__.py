"""Export assemblies as FMI co-simulation FMUs (pythonfmu / pythonfmu3) and check them in FMI tools."""


def build_fmu(*args, **kwargs):
    from robofish.fmu_export.builder import build_fmu as _build
    return _build(*args, **kwargs)


def bench_fmu(fmu_path, duration: float = 10.0, comm_step: float = 0.01, **kwargs) -> dict:
    from robofish.fmu_export.bench import bench_fmu as _bench
    return _bench(fmu_path, duration, comm_step, **kwargs)


__all__ = ["build_fmu", "bench_fmu"]
