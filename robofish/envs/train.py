"""Baselines that show the environments learn: a random policy, the project's own autopilot and a
linear policy trained by the cross-entropy method (CEM) on the vector env, in numpy.

    python -m robofish.envs.train --tasks Cruise DepthHold --plot docs/rl-learning-curves.png

Every policy is scored on the same held-out episodes (seeds from ``--eval-seed``): the mean return
of one episode per member.  The autopilots are closed-loop assemblies flying the same task (the
task feeds their set-point inputs): DepthHold on ``robofish-depth-hold`` (PID on the pressure
depth -> O1 = O2, f = 2 Hz, P1 = P2 = 30°), Cruise on ``robofish-heading-hold`` (PID on the IMU yaw
-> O3, steered along the line of sight to the target; f and P3 the best of a small grid).

The policy: a = tanh(W z + b) with z the observation scaled by fixed statistics of random
rollouts.  CEM keeps a diagonal Gaussian over (W, b); each generation samples ``--population``
candidates, scores each on the same ``--episodes`` episodes (common random numbers: one vector env
of population x episodes members), and refits the Gaussian to the best ``--elite`` fraction.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

AUTOPILOTS = {  # task -> (assembly, constant commands to try {label: value in the input's unit})
    "DepthHold": ("robofish-depth-hold", [{"f": 2.0, "P": 30.0}]),
    "Cruise": ("robofish-heading-hold", [{"f": f, "P3": p} for f in (2.5, 5.0) for p in (15.0, 30.0)]),
}


def episode_returns(make_env, policy, n: int, seed: int) -> np.ndarray:
    """Return of the first episode of each of ``n`` members (seeds seed .. seed + n - 1)."""
    env = make_env(n)
    obs, _ = env.reset(seed=seed)
    total, done = np.zeros(n), np.zeros(n, dtype=bool)
    while not done.all():
        obs, r, te, tr, _ = env.step(policy(obs))
        total += np.where(done, 0.0, r)
        done |= te | tr
    return total


_ENVS: dict = {}


def vector(task: str, **kw):
    """A maker of vector envs of ``n`` members (one per size, reused: reset(seed) restarts it)."""
    from .vector import FishVectorEnv

    def make(n):
        key = (task, n, tuple(sorted(kw.items())))
        if key not in _ENVS:
            _ENVS[key] = FishVectorEnv(n, task=task, **kw)
        return _ENVS[key]
    return make


def random_policy(n_act: int, seed: int):
    rng = np.random.default_rng(seed)
    return lambda obs: rng.uniform(-1, 1, (len(obs), n_act))


def constant_policy(core, values: dict):
    """The action that holds ``values`` ({command label: value}) and the start value elsewhere."""
    a = core.start_action.copy()
    for j, c in enumerate(core.commands):
        if c.label in values:
            a[j] = float(np.clip(c.to_action(values[c.label]), -1, 1))
    return lambda obs: np.tile(a, (len(obs), 1))


def autopilot_return(task: str, n: int, seed: int) -> tuple:
    """(best mean return, its commands) of the task's autopilot assembly, or (None, None)."""
    if task not in AUTOPILOTS:
        return None, None
    assembly, grid = AUTOPILOTS[task]
    best = (-np.inf, None)
    for values in grid:
        make_env = vector(task, assembly=assembly)
        core = make_env(1).core
        r = episode_returns(make_env, constant_policy(core, values), n, seed).mean()
        best = max(best, (float(r), values), key=lambda x: x[0])
    return best


class LinearPolicy:
    """a = tanh(W (obs - mean) / scale + b), one (W, b) per member: ``theta`` is (members, size)."""

    def __init__(self, obs_dim: int, n_act: int, mean: np.ndarray, scale: np.ndarray):
        self.obs_dim, self.n_act = obs_dim, n_act
        self.mean, self.scale = mean, scale
        self.size = n_act * (obs_dim + 1)

    def __call__(self, theta: np.ndarray):
        W = theta[:, :self.n_act * self.obs_dim].reshape(-1, self.n_act, self.obs_dim)
        b = theta[:, self.n_act * self.obs_dim:]

        def act(obs):
            z = (obs - self.mean) / self.scale
            return np.tanh(np.einsum("nij,nj->ni", W, z) + b)
        return act


def observation_scale(make_env, n_act: int, seed: int, steps: int = 100) -> tuple:
    env = make_env(64)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    seen = [obs]
    for _ in range(steps):
        obs, *_ = env.step(rng.uniform(-1, 1, (64, n_act)))
        seen.append(obs)
    seen = np.concatenate(seen).astype(np.float64)
    return seen.mean(0), np.maximum(seen.std(0), 0.05)   # a near-constant element is not blown up


def cem(task: str, generations: int, population: int, episodes: int, elite: float, seed: int,
        progress: bool = True, train_steps: int | None = None) -> dict:
    """Train (episodes cut at ``train_steps`` if given); returns the final mean parameters and the
    learning curve."""
    from tqdm import tqdm

    make_env = vector(task, **({"max_episode_steps": train_steps} if train_steps else {}))
    probe = make_env(1)
    obs_dim, n_act = probe.single_observation_space.shape[0], probe.single_action_space.shape[0]
    mean, scale = observation_scale(make_env, n_act, seed + 10_000)
    pol = LinearPolicy(obs_dim, n_act, mean, scale)
    rng = np.random.default_rng(seed)
    mu, sigma = np.zeros(pol.size), np.full(pol.size, 0.5)
    n_elite = max(2, int(round(elite * population)))
    curve = []
    bar = tqdm(range(generations), desc=f"CEM {task}", unit="gen", disable=not progress, leave=True)
    t0 = time.perf_counter()
    for g in bar:
        cand = mu + sigma * rng.standard_normal((population, pol.size))
        theta = np.repeat(cand, episodes, axis=0)  # member = candidate x episode
        # the same episodes for every candidate in a generation (seeds g * episodes + e)
        seeds = [seed + 1000 * (g + 1) + e for _ in range(population) for e in range(episodes)]
        env = make_env(population * episodes)
        obs, _ = env.reset(seed=seeds)
        act = pol(theta)
        total = np.zeros(len(theta))
        done = np.zeros(len(theta), dtype=bool)
        while not done.all():
            obs, r, te, tr, _ = env.step(act(obs))
            total += np.where(done, 0.0, r)
            done |= te | tr
        score = total.reshape(population, episodes).mean(1)
        best = np.argsort(score)[::-1][:n_elite]
        mu = cand[best].mean(0)
        sigma = cand[best].std(0) + 0.02 * (1 - g / max(1, generations))   # a little extra noise early
        curve.append({"generation": g + 1, "population_mean": float(score.mean()),
                      "elite_mean": float(score[best].mean()), "best": float(score.max()),
                      "wall_s": time.perf_counter() - t0, "env_steps": int(env.core.plant.k * len(theta))})
        bar.set_postfix(elite=f"{score[best].mean():.2f}", mean=f"{score.mean():.2f}")
    return {"policy": pol, "theta": mu, "curve": curve, "wall_s": time.perf_counter() - t0}


def baselines(task: str, generations: int, population: int, episodes: int, elite: float, eval_n: int,
              seed: int, eval_seed: int, progress: bool = True, train_steps: int | None = None) -> dict:
    make_env = vector(task)
    n_act = make_env(1).single_action_space.shape[0]
    rand = float(episode_returns(make_env, random_policy(n_act, seed), eval_n, eval_seed).mean())
    auto, auto_cmd = autopilot_return(task, eval_n, eval_seed)
    trained = cem(task, generations, population, episodes, elite, seed, progress, train_steps)
    theta = np.repeat(trained["theta"][None, :], eval_n, axis=0)
    cem_return = float(episode_returns(make_env, trained["policy"](theta), eval_n, eval_seed).mean())
    return {"task": task, "random": rand, "autopilot": auto, "autopilot_commands": auto_cmd, "cem": cem_return,
            "curve": trained["curve"], "train_wall_s": trained["wall_s"], "theta": trained["theta"].tolist(),
            "settings": dict(generations=generations, population=population, episodes=episodes, elite=elite,
                             train_steps=train_steps,
                             eval_episodes=eval_n, seed=seed, eval_seed=eval_seed)}


def plot(results: list, path: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(5 * len(results), 3.6), squeeze=False)
    for ax, r in zip(axes[0], results):
        g = [c["generation"] for c in r["curve"]]
        ax.plot(g, [c["elite_mean"] for c in r["curve"]], "o-", label="CEM elite mean (training episodes)")
        ax.plot(g, [c["population_mean"] for c in r["curve"]], "s--", ms=3, label="CEM population mean")
        ax.axhline(r["cem"], c="tab:blue", lw=0.8, ls=":", label=f"CEM, held-out episodes: {r['cem']:.1f}")
        ax.axhline(r["random"], c="gray", ls="-.", label=f"random: {r['random']:.1f}")
        if r["autopilot"] is not None:
            ax.axhline(r["autopilot"], c="tab:red", ls="--", label=f"autopilot: {r['autopilot']:.1f}")
        ax.set_title(f"robofish/{r['task']}-v0 ({r['train_wall_s'] / 60:.1f} min of training)", fontsize=9)
        ax.set_xlabel("CEM generation")
        ax.set_ylabel("mean episode return")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    from .registration import TASK_IDS

    tasks = [t.split("/")[1].split("-")[0] for t in TASK_IDS]
    p = argparse.ArgumentParser(prog="python -m robofish.envs.train", description=__doc__.split("\n")[0])
    p.add_argument("--tasks", nargs="+", default=["Cruise", "DepthHold"], choices=tasks)
    p.add_argument("--generations", type=int, default=25)
    p.add_argument("--population", type=int, default=40)
    p.add_argument("--episodes", type=int, default=6, help="training episodes per candidate")
    p.add_argument("--elite", type=float, default=0.25)
    p.add_argument("--train-steps", type=int, default=None, metavar="N",
                   help="cut training episodes at N steps (evaluation always runs the task's whole episode)")
    p.add_argument("--eval-episodes", type=int, default=96)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-seed", type=int, default=10 ** 6)
    p.add_argument("--plot", metavar="PNG")
    p.add_argument("--json", metavar="PATH")
    args = p.parse_args(argv)
    for name in ("generations", "population", "episodes", "eval_episodes"):
        if getattr(args, name) < 1:
            print(f"robofish: error: --{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}", file=sys.stderr)
            return 2
    if not 0 < args.elite < 1:
        print(f"robofish: error: --elite must be in (0, 1), got {args.elite}", file=sys.stderr)
        return 2
    results = []
    for task in args.tasks:
        r = baselines(task, args.generations, args.population, args.episodes, args.elite, args.eval_episodes,
                      args.seed, args.eval_seed, train_steps=args.train_steps)
        results.append(r)
        auto = "n/a" if r["autopilot"] is None else f"{r['autopilot']:.2f} ({r['autopilot_commands']})"
        print(f"robofish/{task}-v0: mean return over {args.eval_episodes} held-out episodes: random {r['random']:.2f}, "
              f"autopilot {auto}, CEM linear policy {r['cem']:.2f} after {args.generations} generations "
              f"({r['train_wall_s']:.0f} s of training, {r['curve'][-1]['env_steps']:,} env-steps in the last)")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(results, f, indent=1)
    if args.plot:
        plot(results, args.plot)
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
