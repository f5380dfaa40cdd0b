"""Benchmark: ``identify --method gradient`` (exact sensitivities) against ``--method lsq``
(finite differences) on the same problem, in the same process, one after the other.

    python -m robofish.sims.identify_bench [--repeats 3] [--duration 30] [--warmup 1]

The problem is issue 20's: noise-free synthetic data of a 30 s swim with caudal and pectoral fins
beating and two turns; six parameters (hydro3.c_L1, hydro3.c_D2, hull.C_D, hull.C_w[2], hydro1.S,
weight.r_b[2]) from +-30 % of the truth; one start each.  Prints the gradient fit's stages and
steps, what one run with sensitivities costs beside the model alone, then each method's wall time
(median over the repeats after an untimed warm-up round of both, the compiled sensitivities cached
after the first build, whose time is printed apart), its CPU time (less disturbed by other jobs on
a shared machine), its worst relative error and its model runs, and the ratios."""
from __future__ import annotations

import argparse
import time

import numpy as np

TRUTH = {"hydro3.c_L1": 0.8, "hydro3.c_D2": 2.5, "hull.C_D": 0.672, "hull.C_w[2]": 0.02,
         "hydro1.S": 0.0056, "weight.r_b[2]": -0.005}
BOUNDS = {"hull.C_D": (0.1, 2.0), "hydro1.S": (0.001, 0.02), "weight.r_b[2]": (-0.02, 0.0)}
START = (1.3, 0.7, 1.3, 0.7, 1.3, 0.7)  # x truth (hydro3.c_L1 then starts at its bound 1)
COMMANDS = {"f": 1.0, "P1": 20, "P2": 20, "P3": 20, "O1": -20, "O2": -20}
SCHEDULE = [(10.0, {"O3": 20}), (20.0, {"O3": -10, "P2": 5})]
CHANNELS = ["X", "Y", "Z", "roll", "pitch", "yaw", "Vx", "Vy", "Vz", "wx", "wy", "wz"]


def problem(duration=30.0):
    from .identify import Problem, Run, parse_params
    from .runner import cached_layout, run_batch

    res = run_batch("robofish", [COMMANDS], duration, dt=1e-3, record_dt=0.02, channels=CHANNELS,
                    schedule=SCHEDULE, progress=False)
    data = {c: np.round(res[c][:, 0], 9) for c in CHANNELS}  # as a CSV of `robofish simulate` holds them
    run = Run("turns", COMMANDS, float(res.t[-1]), t=res.t, data=data, schedule=SCHEDULE)
    start = [f"{k}={v * s!r}" for (k, v), s in zip(TRUTH.items(), START)]
    params = parse_params(list(TRUTH), cached_layout("robofish", tuple(start)), BOUNDS)
    return Problem("robofish", [run], params, overrides=start)


def main(argv=None) -> int:
    from .identify import identify

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--warmup", type=int, default=1, help="untimed rounds of both methods first (imports, caches)")
    args = ap.parse_args(argv)
    prob = problem(args.duration)
    truth = np.array(list(TRUTH.values()))
    t0 = time.perf_counter()
    from .identify_gradient import GradientProblem, gradient_fit
    G = GradientProblem(prob)  # trace + compile (cached on disk: later fits load the library)
    print(f"sensitivity code built in {time.perf_counter() - t0:.2f} s (once per parameter set and channels)")
    fit = gradient_fit(prob, progress=False, gradient=G)
    n_whole = int(round(max(r.duration for r in prob.runs) / prob.dt)) * len(prob.runs)
    print("gradient stages " + ", ".join(f"{s['horizon_s']:g} s x {s['nfev']}" for s in fit["stages"])
          + f": {G.steps} RK4 steps with sensitivities = {G.steps / n_whole:.2f} whole runs ({fit['status']})")
    x0, segments = G._setup[0]
    par = G._par(prob.default)
    sens, primal = [], []
    for _ in range(5):  # interleaved, CPU time
        c = time.process_time()
        G.sens.run(par, x0, segments, prob.dt, G.every)
        sens.append(time.process_time() - c)
        c = time.process_time()
        prob.residuals(prob.default[None, :], progress=False)
        primal.append(time.process_time() - c)
    s, p = np.median(sens), np.median(primal)
    print(f"one run with {len(truth)} sensitivities {s:.3f} s CPU, the model alone {p:.3f} s: {s / p:.1f}x "
          "(medians of 5)")
    for _ in range(args.warmup):  # the first fit in a process imports scipy.optimize and fills caches
        for method in ("gradient", "lsq"):
            identify(prob, method, starts=1, progress=False)
    times = {"gradient": [], "lsq": []}
    cpu = {"gradient": [], "lsq": []}
    for _ in range(args.repeats):
        for method in times:  # interleaved: both see the same machine load
            prob.evaluations = 0
            t, c = time.perf_counter(), time.process_time()
            rep = identify(prob, method, starts=1, progress=False)
            times[method].append(time.perf_counter() - t)
            cpu[method].append(time.process_time() - c)
            x = np.array([p["value"] for p in rep["params"]])
            err = float(np.max(np.abs(x / truth - 1)))
            runs = rep.get("sensitivity_runs", 0)
            what = f"{runs} runs with sensitivities" if runs else f"{rep['simulations']} simulations"
            print(f"{method:8s} {times[method][-1]:6.2f} s (CPU {cpu[method][-1]:5.2f} s)  "
                  f"max relative error {err:.1e}  {what}")
    g, f = np.median(times["gradient"]), np.median(times["lsq"])
    print(f"median over {args.repeats}: gradient {g:.2f} s, lsq {f:.2f} s, lsq / gradient = {f / g:.2f}x")
    g, f = np.median(cpu["gradient"]), np.median(cpu["lsq"])
    print(f"CPU time (this process, all threads): gradient {g:.2f} s, lsq {f:.2f} s, lsq / gradient = {f / g:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
