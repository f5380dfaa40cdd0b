"""The ``rl`` section of ``robofish bench``: the vector env's env-steps/s at N members and a 50 ms
control period beside the physics alone (a second plant of the same batch advanced one period a
call), and one env's step beside its physics.  Figures are medians of blocks of steps measured in
this run, env and physics blocks taking turns; the load average is printed beside them; nothing
here asserts a speed.

    python -m robofish.envs.bench [--quick] [--n 1024]
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import time

import numpy as np

TARGETS = {"env_steps_per_s": 100_000, "single_overhead_us": 50.0}


def _alternating(steps: dict, blocks: int, per_block: int) -> dict:
    """{name: (median calls per wall second, median calls per CPU second of this process, all its
    threads)} of each callable in ``steps``, run ``per_block`` times a block, the callables taking
    turns block by block (so the machine's load falls on all of them alike)."""
    wall: dict = {k: [] for k in steps}
    cpu: dict = {k: [] for k in steps}
    for _ in range(blocks):
        for name, step in steps.items():
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(per_block):
                step()
            wall[name].append(per_block / (time.perf_counter() - t0))
            cpu[name].append(per_block / max(time.process_time() - c0, 1e-9))
    return {k: (float(np.median(wall[k])), float(np.median(cpu[k]))) for k in steps}


def _physics_only(plant):
    """The plant's period alone, on commands that hold (f = 2 Hz, P3 = 15°): what the env steps."""
    plant.sim.set_inputs(f=2.0, P3=15.0)
    return plant.advance


def vector_figures(n: int, task: str = "Cruise", blocks: int = 7, per_block: int = 20) -> dict:
    from .vector import FishVectorEnv

    env, physics = FishVectorEnv(n, task=task), FishVectorEnv(n, task=task)
    env.reset(seed=0)
    physics.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (per_block, n, env.core.n_act))
    k = iter(range(10 ** 9))
    r = _alternating({"env": lambda: env.step(actions[next(k) % per_block]),
                      "physics": _physics_only(physics.core.plant)}, blocks, per_block)
    (env_rate, env_cpu), (phys_rate, phys_cpu) = r["env"], r["physics"]
    plant = env.core.plant
    return {"n": n, "task": task, "env_steps_per_s": env_rate * n, "physics_steps_per_s": phys_rate * n,
            "env_steps_per_cpu_s": env_cpu * n, "physics_steps_per_cpu_s": phys_cpu * n,
            "overhead_ms_per_step": 1e3 * (1 / env_rate - 1 / phys_rate),
            "one_call": plant._one_call is not None,
            "dt_s": plant.dt, "control_period_s": plant.period, "resets_included": True}


def single_figures(task: str = "Cruise", blocks: int = 7, per_block: int = 200) -> dict:
    """One env's step (unwrapped, and as gymnasium.make gives it: TimeLimit, OrderEnforcing,
    PassiveEnvChecker) beside its physics, on the default backend (simd, the vector env's bits) and
    on ``c`` (the fastest one-member physics, not bit for bit the vector env's members)."""
    import gymnasium as gym

    from .env import FishEnv

    a = np.array([-0.2, 1 / 6, 0.0])

    def stepping(env):
        env.reset(seed=0)

        def step():
            if env.step(a[:env.action_space.shape[0]])[2:4] != (False, False):
                env.reset()
        return step

    envs = {"env": FishEnv(task=task, max_episode_steps=10 ** 9),
            "wrapped": gym.make(f"robofish/{task}-v0", max_episode_steps=10 ** 9),
            "env_c": FishEnv(task=task, max_episode_steps=10 ** 9, backend="c")}
    steps = {k: stepping(e) for k, e in envs.items()}
    steps["physics"] = _physics_only(FishEnv(task=task).core.plant)
    steps["physics_c"] = _physics_only(FishEnv(task=task, backend="c").core.plant)
    r = _alternating(steps, blocks, per_block)
    us = {k: 1e6 / w for k, (w, _) in r.items()}
    cpu_us = {k: 1e6 / c for k, (_, c) in r.items()}
    return {"env_step_us": us["env"], "wrapped_step_us": us["wrapped"], "physics_step_us": us["physics"],
            "overhead_us": us["env"] - us["physics"], "overhead_cpu_us": cpu_us["env"] - cpu_us["physics"],
            "wrapped_overhead_us": us["wrapped"] - us["physics"], "wrapped_step_cpu_us": cpu_us["wrapped"],
            "wrapped_overhead_cpu_us": cpu_us["wrapped"] - cpu_us["physics"],
            "env_step_cpu_us": cpu_us["env"], "physics_step_cpu_us": cpu_us["physics"],
            "c_env_step_us": us["env_c"], "c_physics_step_us": us["physics_c"],
            "c_overhead_cpu_us": cpu_us["env_c"] - cpu_us["physics_c"], "c_physics_step_cpu_us": cpu_us["physics_c"]}


def run_rl(quick: bool = False, say=print, n: int = 1024, per_block: int | None = None) -> dict:
    """Measure and print the section (``per_block`` steps a block: default 20 for the vector env,
    200 for one env); returns the figures (``skipped`` when it cannot run)."""
    try:
        import gymnasium  # noqa: F401
    except ImportError:
        say("(f) RL environments: skipped (pip install 'robofish[rl]')")
        return {"skipped": "gymnasium not installed"}
    if shutil.which("gcc") is None:
        say("(f) RL environments: skipped (the vector C batch needs gcc)")
        return {"skipped": "no C compiler"}
    blocks = 3 if quick else 7
    load_before = os.getloadavg()[0]
    v = vector_figures(n, blocks=blocks, per_block=per_block or 20)
    s = single_figures(blocks=blocks, per_block=per_block or (50 if quick else 200))
    load = (load_before, os.getloadavg()[0])
    from ..codegen.simd_batch import threads as batch_threads
    threads = batch_threads()   # the C call's OpenMP threads
    ok = {f"RL: N = {n} >= 100 000 env-steps/s": v["env_steps_per_s"] >= TARGETS["env_steps_per_s"],
          # CPU time: a loaded machine's wall time mostly says how long the process waited for a core
          "RL: one env step <= 50 µs beyond its physics (CPU time, gymnasium.make's env)":
              s["wrapped_overhead_cpu_us"] <= TARGETS["single_overhead_us"]}
    say(f"(f) RL, robofish/Cruise-v0, {v['control_period_s'] * 1e3:g} ms control period, RK4 dt = "
        f"{v['dt_s'] * 1e3:g} ms; medians of {blocks} blocks, env and physics taking turns; load average "
        f"{load[0]:.1f} -> {load[1]:.1f} on {os.cpu_count()} cores")
    say(f"    N = {n} vector env: {v['env_steps_per_s']:,.0f} env-steps/s, physics alone "
        f"{v['physics_steps_per_s']:,.0f} env-steps/s (env / physics time = "
        f"{v['physics_steps_per_s'] / v['env_steps_per_s']:.2f}; vector C batch"
        f"{', a period in one C call' if v['one_call'] else ''}, {threads} threads)")
    say(f"    one env step beyond its physics: {s['wrapped_overhead_cpu_us']:.0f} µs of CPU (gymnasium.make's env: "
        f"{s['wrapped_step_cpu_us']:.0f} µs a step, physics alone {s['physics_step_cpu_us']:.0f}); wall time "
        f"{s['wrapped_overhead_us']:.0f} µs ({s['wrapped_step_us']:.0f} - {s['physics_step_us']:.0f})")
    env_cpu_ms = 1e3 * n * (1 / v["env_steps_per_cpu_s"] - 1 / v["physics_steps_per_cpu_s"])
    phys_cpu_ms = 1e3 * n / v["physics_steps_per_cpu_s"]
    v["idle_estimate_env_steps_per_s"] = 1e3 * n / (phys_cpu_ms / threads + max(env_cpu_ms, 0.0))
    say(f"    N = {n} in CPU time (less sensitive to other work on the machine): {phys_cpu_ms:.2f} ms a step in "
        f"the physics ({threads} threads), {env_cpu_ms:.2f} ms in the env (one thread) -> estimate for idle "
        f"cores: {v['idle_estimate_env_steps_per_s']:,.0f} env-steps/s")
    say(f"    one env without gymnasium.make's wrappers (simd, the vector env's bits; Python floats around the "
        f"C call): {s['overhead_cpu_us']:.0f} µs of CPU beyond its physics ({s['env_step_cpu_us']:.0f} µs a "
        f"step; wall {s['overhead_us']:.0f})")
    say(f"    one env on backend='c' (fastest one-member physics, not the vector env's bits): physics "
        f"{s['c_physics_step_us']:.0f} µs ({s['c_physics_step_cpu_us']:.0f} µs of CPU, simd "
        f"{s['physics_step_cpu_us']:.0f}), beyond it {s['c_overhead_cpu_us']:.0f} µs of CPU")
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
