"""The ``rl`` section of ``robofish bench``: the vector env's env-steps/s at N members and a 50 ms
control period beside the physics alone (the same Simulator batch advanced one period a call), and
one env's step beside its physics.  Figures are medians of blocks of steps measured in this run;
nothing here asserts a speed.

    python -m robofish.envs.bench [--quick] [--n 1024]
"""
from __future__ import annotations

import argparse
import shutil
import sys
import time

import numpy as np

TARGETS = {"env_steps_per_s": 100_000, "single_overhead_us": 50.0}


def _median_rate(step, blocks: int, per_block: int, cpu: list | None = None) -> float:
    """Median over ``blocks`` of calls per wall second of ``step`` (called ``per_block`` times a
    block); the median calls per CPU second of this process (all its threads) go into ``cpu``."""
    rates, cpu_rates = [], []
    for _ in range(blocks):
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(per_block):
            step()
        rates.append(per_block / (time.perf_counter() - t0))
        cpu_rates.append(per_block / max(time.process_time() - c0, 1e-9))
    if cpu is not None:
        cpu.append(float(np.median(cpu_rates)))
    return float(np.median(rates))


def vector_figures(n: int, task: str = "Cruise", blocks: int = 7, per_block: int = 20) -> dict:
    from .vector import FishVectorEnv

    env = FishVectorEnv(n, task=task)
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (per_block, n, env.core.n_act))
    k = iter(range(10 ** 9))
    cpu: list = []
    env_rate = _median_rate(lambda: env.step(actions[next(k) % per_block]), blocks, per_block, cpu) * n
    plant = env.core.plant
    plant.sim.set_inputs(f=2.0, P3=15.0)
    phys_rate = _median_rate(plant.advance, blocks, per_block, cpu) * n
    return {"n": n, "task": task, "env_steps_per_s": env_rate, "physics_steps_per_s": phys_rate,
            "env_steps_per_cpu_s": cpu[0] * n, "physics_steps_per_cpu_s": cpu[1] * n,
            "overhead_ms_per_step": 1e3 * n * (1 / env_rate - 1 / phys_rate),
            "dt_s": plant.dt, "control_period_s": plant.period, "resets_included": True}


def single_figures(task: str = "Cruise", blocks: int = 7, per_block: int = 200) -> dict:
    from .env import FishEnv

    env = FishEnv(task=task, max_episode_steps=10 ** 9)
    env.reset(seed=0)
    a = np.array([-0.2, 1 / 6, 0.0][:env.core.n_act])
    cpu: list = []
    step_rate = _median_rate(lambda: env.step(a), blocks, per_block, cpu)
    plant = env.core.plant
    phys_rate = _median_rate(plant.advance, blocks, per_block, cpu)
    return {"env_step_us": 1e6 / step_rate, "physics_step_us": 1e6 / phys_rate,
            "overhead_us": 1e6 * (1 / step_rate - 1 / phys_rate),
            "overhead_cpu_us": 1e6 * (1 / cpu[0] - 1 / cpu[1])}


def _threads() -> int:
    try:
        import numba
        return int(numba.get_num_threads())   # the C batch's OpenMP threads (robofish.codegen.simd_batch)
    except ImportError:  # pragma: no cover
        return 1


def run_rl(quick: bool = False, say=print, n: int = 1024) -> dict:
    """Measure and print the section; returns the figures (``skipped`` when it cannot run)."""
    try:
        import gymnasium  # noqa: F401
    except ImportError:
        say("(f) RL environments: skipped (pip install 'robofish[rl]')")
        return {"skipped": "gymnasium not installed"}
    if shutil.which("gcc") is None:
        say("(f) RL environments: skipped (the vector C batch needs gcc)")
        return {"skipped": "no C compiler"}
    blocks = 3 if quick else 7
    v = vector_figures(n, blocks=blocks)
    s = single_figures(blocks=blocks, per_block=50 if quick else 200)
    ok = {f"RL: N = {n} >= 100 000 env-steps/s": v["env_steps_per_s"] >= TARGETS["env_steps_per_s"],
          "RL: one env step <= 50 µs beyond its physics": s["overhead_us"] <= TARGETS["single_overhead_us"]}
    say(f"(f) RL, robofish/Cruise-v0, {v['control_period_s'] * 1e3:g} ms control period, RK4 dt = "
        f"{v['dt_s'] * 1e3:g} ms, vector C batch: N = {n}: {v['env_steps_per_s']:,.0f} env-steps/s "
        f"(physics alone {v['physics_steps_per_s']:,.0f}; the env adds {v['overhead_ms_per_step']:.2f} ms a step "
        f"= {100 * (v['physics_steps_per_s'] / v['env_steps_per_s'] - 1):.0f} %); median of {blocks} blocks")
    threads = _threads()
    env_cpu_ms = 1e3 * n * (1 / v["env_steps_per_cpu_s"] - 1 / v["physics_steps_per_cpu_s"])
    phys_cpu_ms = 1e3 * n / v["physics_steps_per_cpu_s"]
    v["idle_estimate_env_steps_per_s"] = 1e3 * n / (phys_cpu_ms / threads + env_cpu_ms)
    say(f"    CPU time (less sensitive to other work on the machine): {phys_cpu_ms:.2f} ms a step in the physics "
        f"({threads} threads), {env_cpu_ms:.2f} ms in the env (one thread) -> estimate for idle cores: "
        f"{v['idle_estimate_env_steps_per_s']:,.0f} env-steps/s")
    say(f"    one env: {s['env_step_us']:.0f} µs a step, physics alone {s['physics_step_us']:.0f} µs "
        f"-> {s['overhead_us']:.0f} µs beyond it ({s['overhead_cpu_us']:.0f} µs of CPU)")
    say("    targets: " + "; ".join(f"{k}: {'met' if x else 'MISSED'}" for k, x in ok.items()))
    return {"vector": v, "single": s, "targets": ok}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m robofish.envs.bench", description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer blocks")
    p.add_argument("--n", type=int, default=1024, help="members of the vector env (default 1024)")
    args = p.parse_args(argv)
    if args.n < 1:
        print(f"robofish: error: --n must be >= 1, got {args.n}", file=sys.stderr)
        return 2
    run_rl(args.quick, n=args.n)
    return 0


if __name__ == "__main__":
    sys.exit(main())
