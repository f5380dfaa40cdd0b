"""Central pattern generator (eq. 1): one amplitude/offset/phase oscillator per fin."""
import numpy as np

from ..framework import Block, Param, Port, State, kernel_helper, register


@kernel_helper
def _rates(x, u, p, i):
    """(ṗ_i, ȯ_i, τ̇_i) of eq. 1a-1c for oscillator i."""
    n = x.tau.shape[0]
    coupling = 0.0 * x.tau[i]
    for j in range(n):
        coupling = coupling + p.mu[i * n + j] * (x.tau[j] - x.tau[i] - p.phi[i * n + j])
    dp = p.kappa[i] * (u.P[i] - x.p[i])  # (1a)
    do = p.nu[i] * (u.O[i] - x.o[i])  # (1b)
    dtau = 2.0 * np.pi * u.f + coupling  # (1c)
    return dp, do, dtau


@register
class CPG(Block):
    summary = "Central pattern generator, eq. 1 (n coupled oscillators, common frequency)"
    connectors = {"drive": ("zeta", "zeta_dot")}  # cpg.drive[i]: oscillator i's angle and rate

    def __init__(self, n: int = 3):
        n = int(n)
        if n < 1:
            raise ValueError("CPG needs n >= 1 oscillators")
        self.structure = {"n": n}
        self.inputs = (
            Port("f", 1, "Hz", "beat frequency f (all oscillators)"),
            Port("P", n, "rad", "amplitude commands P_i", vector=True),
            Port("O", n, "rad", "offset commands O_i", vector=True),
        )
        self.outputs = (
            Port("zeta", n, "rad", "fin angles ζ_i (1d)"),
            Port("zeta_dot", n, "rad/s", "fin angular rates ζ̇_i"),
        )
        self.states = (
            State("p", n, "rad", "oscillator amplitudes p_i"),
            State("o", n, "rad", "oscillator offsets o_i"),
            State("tau", n, "rad", "oscillator phases τ_i"),
        )
        self.params = (
            Param("kappa", [3.0] * n, "1/s", "amplitude convergence rate κ_i", (0.0, None)),
            Param("nu", [3.0] * n, "1/s", "offset convergence rate ν_i", (0.0, None)),
            Param("mu", [0.0] * (n * n), "1/s", "coupling weights μ_ij, row-major n×n", (0.0, None)),
            Param("phi", [0.0] * (n * n), "rad", "phase biases φ_ij, row-major n×n"),
        )
        # ζ depends on the state only; ζ̇ uses the state derivatives, hence the commands.
        self.feedthrough = {"zeta": (), "zeta_dot": ("f", "P", "O")}

    @staticmethod
    def output(t, x, u, p, y):
        for i in range(x.tau.shape[0]):
            dp, do, dtau = _rates(x, u, p, i)
            y.zeta[i] = x.o[i] + x.p[i] * np.sin(x.tau[i])  # (1d)
            # exact time derivative of (1d)
            y.zeta_dot[i] = do + dp * np.sin(x.tau[i]) + x.p[i] * dtau * np.cos(x.tau[i])

    @staticmethod
    def derivative(t, x, u, p, dx):
        for i in range(x.tau.shape[0]):
            dp, do, dtau = _rates(x, u, p, i)
            dx.p[i] = dp
            dx.o[i] = do
            dx.tau[i] = dtau
