"""``robofish bench``'s agreement line (issue 21): every shipped assembly gives the same trajectories
on every backend but numpy (auto, c, simd, numba), <= 1e-12 in robofish.backends.agreement's measure
(each channel's largest difference over what it moves), against the one-member C."""
from __future__ import annotations

TARGET = 1e-12


def run_agreement(say, duration: float = 1.0) -> dict:
    from ..backends.agreement import shipped_agreement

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
