"""The closed loop through sampled blocks, linearised: one map over a whole sampling pattern.

:mod:`robofish.linearize` holds sampled states fixed, so a sampled autopilot is open between its
hits.  Here they act: over one hyperperiod ``T`` (the least common multiple of the sampling
periods) from the operating point, the linearised state ``δx`` (every state, continuous and
discrete) goes through

* between sample hits, the continuous dynamics with the discrete states held,
  ``δx(t + Δ) = exp(F Δ) δx(t)``, ``F = ∂ẋ/∂x`` (rows of discrete states zero);
* at a hit, each due block's update in declaration order, ``δx ← G_k δx``, ``G_k`` the
  identity except for the block's states, whose rows are ``∂ update_k / ∂x`` through the
  signals it reads (themselves functions of the state, refreshed after each update);

so ``δx(t + T) = M δx(t)``.  The eigenvalues of M (the loop's multipliers) say whether the
sampled-data loop is stable (all |λ| < 1, apart from the motions it cannot see, λ = 1); ``log λ / T``
are the equivalent continuous rates.  F and every ``G_k`` are the exact derivatives of the traced
graph (:mod:`robofish.codegen.ad`), evaluated at the operating point: a frozen-time linearisation
(the fins' beat is frozen at its phase at t, as A is), with noise draws at zero.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from .errors import RobofishError


@dataclass
class SampledLoop:
    t: float
    period: float             # T, the hyperperiod [s]
    M: np.ndarray             # δx(t + T) = M δx(t), over every state
    states: list              # names of every state element, continuous and discrete
    events: list              # (time after t [s], block) of the hits in (t, t + T]

    def multipliers(self) -> np.ndarray:
        """The eigenvalues of M, largest modulus first."""
        ev = np.linalg.eigvals(self.M)
        return ev[np.lexsort((ev.imag, -np.abs(ev)))]

    def rates(self) -> np.ndarray:
        """log(λ) / T [1/s] of the multipliers that are not 0 (equivalent continuous eigenvalues)."""
        lam = self.multipliers()
        lam = lam[np.abs(lam) > 1e-12]
        return np.log(lam.astype(complex)) / self.period


def hyperperiod(periods, limit: float = 10.0) -> float:
    """The least common multiple of the sampling periods [s] (each read as a fraction of ms)."""
    fr = [Fraction(p).limit_denominator(10 ** 6) for p in periods]
    if not fr:
        raise RobofishError("the diagram has no sampled blocks: its loop is the continuous one (A)")
    lcm_num = math.lcm(*[f.numerator for f in fr])
    gcd_den = math.gcd(*[f.denominator for f in fr])
    T = float(Fraction(lcm_num, gcd_den))
    if T > limit:
        raise RobofishError(f"the sampling periods {', '.join(f'{p:g}' for p in periods)} s repeat only every "
                            f"{T:g} s (more than {limit:g} s): no short hyperperiod to linearise over")
    return T


def _jacobian(roots: dict, nx: int, values) -> np.ndarray:
    """∂roots/∂x (rows: root keys 0..len-1) at ``values(kind, i)``, in one numpy evaluation."""
    from .codegen import ad
    from .codegen.trace import evaluate, leaf

    tan = ad.forward(roots, lambda a: leaf("dir", a.args[0]) if a.op == "x" else 0.0)
    eye = np.eye(nx)

    def leaves(kind, i):
        return eye[i] if kind == "dir" else values(kind, i)
    vals = evaluate(tan, leaves)
    return np.array([np.broadcast_to(vals[k], (nx,)) for k in range(len(roots))], dtype=float)


def sampled_loop(layout, t: float, x=None, u=None, dt: float = 1e-3, seed: int = 0) -> SampledLoop:
    """M over one hyperperiod from the operating point at ``t`` (as :func:`robofish.linearize.linearize`
    finds it: simulated to t with the commands ``u`` held when ``x`` is None)."""
    from scipy.linalg import expm

    from .codegen import ad
    from .codegen.derivatives import element_names
    from .codegen.trace import extending, trace_layout
    from .linearize import derivatives, operating_point

    xx, uu, p = operating_point(layout, t, x, u, dt, seed)
    y_in = derivatives(layout, "numpy").signals(uu)
    nx = layout.x_size
    trace = trace_layout(layout)
    inputs = set(layout.input_index.values())

    def values(kind, i):
        return {"x": lambda: xx[i], "par": lambda: p[i], "y": lambda: y_in[i], "t": lambda: float(t),
                "normal": lambda: 0.0}[kind]()

    with extending(trace):
        F = _jacobian(dict(enumerate(trace.derivs.get(i, 0.0) for i in range(nx))), nx, values)
        G = []
        for up in trace.updates:  # the signals an update reads, as functions of the state
            roots = {k: v for k, v in up.states.items()}
            roots = ad.substitute(roots, lambda a: trace.outputs.get(a.args[0])
                                  if a.op == "y" and a.args[0] not in inputs else None)
            keys = sorted(roots)
            Jk = _jacobian({r: roots[k] for r, k in enumerate(keys)}, nx, values)
            Gk = np.eye(nx)
            Gk[keys] = Jk
            G.append(Gk)
    periods = [up.period for up in trace.updates]
    T = hyperperiod(periods)
    # the hits in (t, t + T], in time order, each instant's in declaration order
    hits = []
    for k, up in enumerate(trace.updates):
        n0 = math.floor((t - up.offset) / up.period + 1e-9) + 1
        n = n0
        while up.offset + n * up.period <= t + T + 1e-9 * up.period:
            hits.append((round(up.offset + n * up.period - t, 12), k))
            n += 1
    hits.sort()
    M, now = np.eye(nx), 0.0
    for when, k in hits:
        if when > now:
            M = expm(F * (when - now)) @ M
            now = when
        M = G[k] @ M
    if T > now:
        M = expm(F * (T - now)) @ M
    names = [n for (b, s), off in layout.state_offset.items()
             for decl in [layout.state_decl(f"{b}.{s}")[1]] for n in element_names(f"{b}.{s}", decl.size, decl.size == 1)]
    return SampledLoop(float(t), T, M, names, [(w, trace.updates[k].block) for w, k in hits])
