"""``robofish bench``'s agreement line (issue 21): every shipped assembly gives the same trajectories
on every backend but numpy (auto, c, simd, numba), <= 1e-12 in robofish.backends.agreement's measure
(each channel's largest difference over what it moves), against the one-member C."""
from __future__ import annotations

import numpy as np

TARGET = 1e-12


def run_agreement(say, duration: float = 1.0) -> dict:
    runs = shipped_agreement(duration)
    pairs = [(d["difference"], a, k, d["bitwise"]) for a, per in runs.items() for k, d in per.items()]
    worst = max(pairs)
    bitwise = sum(p[3] for p in pairs)
    backends = sorted({k for per in runs.values() for k in per})
    say(f"agreement, every shipped assembly ({len(runs)}) swimming {duration:g} s, every channel, against c: "
        f"{', '.join(backends)} (backend/members): largest difference {worst[0]:.1e} of the channel's range "
        f"({worst[1]}, {worst[2]}); {bitwise} of {len(pairs)} runs the same to the bit; target <= {TARGET:g}")
    return {"runs": runs, "largest": worst[0], "bitwise": bitwise, "pairs": len(pairs),
            "targets": {f"every assembly the same on c, {', '.join(sorted({b.split('/')[0] for b in backends}))} "
                        f"(<= {TARGET:g} of each channel's range)": worst[0] <= TARGET}}


def swim_inputs(layout) -> dict:
    """Every fish swimming (f = 1 Hz, P1 = 10°, P3 = 15°, O3 = 5°; a school's fish2.f too)."""
    swim = {"f": 1.0, "P1": 10.0, "P3": 15.0, "O3": 5.0}
    return {n: swim[n.rsplit(".", 1)[-1]] for n in layout.diagram.inputs if n.rsplit(".", 1)[-1] in swim}


def backend_runs(layout, configs, duration: float) -> dict:
    """{(backend, members): member 0's (records, channels)} of ``layout`` swimming for ``duration`` s
    on each (backend, members) of ``configs``."""
    from ..simulator import Simulator

    runs = {}
    for backend, members in configs:
        sim = Simulator(layout, batch=members, backend=backend)
        sim.set_inputs(**swim_inputs(layout))
        res = sim.simulate(duration, record_dt=0.01)
        res.raise_for_failures()
        runs[(backend, members)] = res.data[:, 0, :]
    return runs


def shipped_agreement(duration: float = 1.0, configs=None) -> dict:
    """Every shipped assembly swimming for ``duration`` s on each backend of ``configs`` ((backend,
    members) pairs; default auto for one and two members, c, simd in a batch of 2, numba if
    installed), member 0 against ``c``: {assembly: {"backend/members": difference}} in
    robofish.backends.agreement's measure, and whether each is the same to the bit."""
    from ..assemblies import ASSEMBLY_DIR
    from ..assembly import load_layout
    from ..backends import has_numba
    from ..backends.agreement import channel_difference

    if configs is None:
        configs = [("auto", 1), ("auto", 2), ("simd", 2)] + [("numba", 1)] * has_numba()
    out = {}
    for name in sorted(p.stem for p in ASSEMBLY_DIR.glob("*.yaml")):
        runs = backend_runs(load_layout(name), [("c", 1), *configs], duration)
        ref = runs.pop(("c", 1))
        out[name] = {f"{b}/{m}": {"difference": channel_difference(v, ref), "bitwise": bool(np.array_equal(v, ref))}
                     for (b, m), v in runs.items()}
    return out
