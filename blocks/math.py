"""Generic signal blocks: sums, constants, gains."""
from ..framework import Block, Param, Port, register


@register
class WrenchSum(Block):
    """Sum of forces and moments: one (F_name, M_name) input pair per term."""

    summary = "Force/moment sum: F = Σ F_i, M = Σ M_i"

    def __init__(self, terms=("a", "b")):
        terms = [str(t) for t in terms]
        if not terms or len(set(terms)) != len(terms):
            raise ValueError(f"WrenchSum needs distinct term names, got {terms}")
        self.structure = {"terms": terms}
        self.inputs = tuple(Port(f"F_{t}", 3, "N", f"force of {t}") for t in terms) + tuple(
            Port(f"M_{t}", 3, "N*m", f"moment of {t}") for t in terms)
        self.outputs = (Port("F", 3, "N", "total force"), Port("M", 3, "N*m", "total moment"))

    def drop_inputs(self, ports):
        """The structure without the terms whose F_ or M_ input is in ``ports`` (their source was
        removed from the assembly); None when no term would be left."""
        terms = [t for t in self.structure["terms"] if f"F_{t}" not in ports and f"M_{t}" not in ports]
        return {"terms": terms} if terms else None

    @staticmethod
    def output(t, x, u, p, y):
        n = len(u) // 2
        for k in range(3):
            F = 0.0 * u[0][k]
            M = 0.0 * u[0][k]
            for i in range(n):
                F = F + u[i][k]
                M = M + u[n + i][k]
            y.F[k] = F
            y.M[k] = M


@register
class Sum(Block):
    """The flow rule at a node: an input wired to a list of sources gets their sum, added in the
    list's order from 0·u_0 as WrenchSum adds (so a diagram without WrenchSum sums bit for bit the
    same).  The assembly loader inserts it; ``n`` terms of a ``size``-vector in ``unit``."""

    summary = "Sum of n sources on one input, y = Σ u_i"

    def __init__(self, n: int = 2, size: int = 1, unit: str = "1"):
        n, size = int(n), int(size)
        if n < 1 or size < 1:
            raise ValueError(f"Sum needs n >= 1 terms of size >= 1, got n={n}, size={size}")
        self.structure = {"n": n, "size": size, "unit": str(unit)}
        self.inputs = tuple(Port(f"u{i}", size, str(unit), f"term {i}", vector=True) for i in range(n))
        self.outputs = (Port("y", size, str(unit), "the sum"),)

    @staticmethod
    def output(t, x, u, p, y):
        for k in range(y.y.shape[0]):
            s = 0.0 * u[0][k]
            for i in range(len(u)):
                s = s + u[i][k]
            y.y[k] = s


@register
class Parameters(Block):
    """An assembly's own ``parameters:`` (a component's modifiers set them once; block parameters
    bound to them, ``rho: = rho``, follow).  No ports, no states."""

    summary = "Parameters of an assembly (bound block parameters follow them)"

    def __init__(self, declarations=()):
        decls = [dict(d) for d in declarations]
        self.structure = {"declarations": decls}
        self.params = tuple(Param(str(d["name"]), d.get("default", 0.0), str(d.get("unit", "1")),
                                  str(d.get("description", "")), (d.get("min"), d.get("max"))) for d in decls)


@register
class Constant(Block):
    """A constant vector signal (its value is a parameter, so it can differ per batch member)."""

    summary = "Constant source y = value"

    def __init__(self, size: int = 1, unit: str = "1"):
        self.structure = {"size": int(size), "unit": str(unit)}
        self.outputs = (Port("y", int(size), str(unit), "the constant"),)
        self.params = (Param("value", [0.0] * int(size), str(unit), "output value"),)

    @staticmethod
    def output(t, x, u, p, y):
        for i in range(y.y.shape[0]):
            y.y[i] = p.value[i]
