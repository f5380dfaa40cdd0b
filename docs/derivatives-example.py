"""The worked example of docs/derivatives.md: the depth-hold loop linearised at a forward swim, its
eigenvalues with the autopilot held and with it acting.  Run: .venv/bin/python docs/derivatives-example.py"""
import numpy as np

import robofish
from robofish.linearize_sampled import sampled_loop

SWIM = {"f": 1.0, "P3": 15, "P1": 30, "P2": 30, "depth_ref": 0.2}  # tail and pectorals beating
T = 10.0


def depth_modes(M, states, k=4):
    """The eigenvalues of M in which the depth Z takes part most (participation factors |r_z l_z|,
    which do not depend on the states' units)."""
    lam, R = np.linalg.eig(M)
    z = states.index("body.position[2]")
    share = np.abs(R[z] * np.linalg.inv(R)[:, z])
    return [(lam[i], share[i]) for i in np.argsort(-share)[:k]]


def main():
    model = robofish.load("robofish-depth-hold")
    lin = model.linearize(T, u=SWIM)                                   # simulates 0..T, then A, B, C, D
    print(f"A is {lin.A.shape[0]}x{lin.A.shape[1]}; {len(lin.held)} sampled state elements held")
    ev = lin.eigenvalues()
    print("eigenvalues of A [1/s], largest real parts:", ", ".join(f"{z:.3f}" for z in ev[::-1][:6]))
    zero = depth_modes(lin.A, lin.states, 1)[0]
    print(f"depth Z with the autopilot held: eigenvalue {zero[0]:.3g} (share {zero[1]:.2f}): neutral")

    loop = sampled_loop(model.layout, T, u=SWIM)                       # the sampled blocks acting
    print(f"sampled loop over T = {loop.period:g} s ({len(loop.events)} sample hits)")
    for lam, share in depth_modes(loop.M, loop.states):
        rate = np.log(complex(lam)) / loop.period
        tau = -1 / rate.real
        per = 2 * np.pi / abs(rate.imag) if abs(rate.imag) > 1e-9 else np.inf
        print(f"  multiplier {lam.real:.4f}{lam.imag:+.4f}j  |λ| = {abs(lam):.4f}  share {share:.2f}  "
              f"rate {rate.real:.3f}{rate.imag:+.3f}j 1/s  time constant {tau:.2f} s"
              + (f"  period {per:.2f} s" if np.isfinite(per) else ""))
    off = sampled_loop(model.with_params({"depth.kp": 0, "depth.ki": 0, "depth.kd": 0}).layout, T, u=SWIM)
    lam, share = depth_modes(off.M, off.states, 1)[0]
    print(f"the same with the autopilot's gains at 0: depth multiplier {lam.real:.6f}{lam.imag:+.6f}j (share {share:.2f})")


if __name__ == "__main__":
    main()
