"""Superword packing of one member's expression graph: isomorphic, independent nodes in vector lanes.

One fish is computed one member at a time, yet much of its graph repeats: three instances of one fin
block, three oscillators of the CPG, the x/y/z components of a drag law.  Their nodes do the same
operations on different values, so 2 to 4 of them can be one 256-bit AVX2 instruction (the
"superword-level parallelism" of Larsen & Amarasinghe, the idea behind LLVM's SLP vectoriser).

The generator knows where to look, the compiler does not: :func:`seed_groups` takes the elements of
the same port of every instance of one block class (``hydro1.F[0]``, ``hydro2.F[0]``, ...) and the
elements of one vector port or state.  :func:`find_packs` packs each seed whose nodes have the same
operation and extends the pack down their operands while the lanes stay isomorphic; where they stop
being so, the operands are gathered from scalars, shuffled from other packs or loaded as neighbours.
A cost model then drops each tree of packs whose gathers and extractions cost more than it saves.
Groups of three or four go before pairs (the two pectoral fins must not split the CPG's three
oscillators into a pair and a single) and instances before elements.

Nothing changes the arithmetic: a lane of ``a + b`` on vectors is the IEEE sum of its two doubles, so
a packed node has the bits of the scalar one (only the libm calls go through libmvec, as the grouped
calls of :func:`robofish.codegen.c_emit.emit_statements` do)."""
from __future__ import annotations

from .trace import LEAVES, Expr

#: operations a pack can hold: those with an exact vector form (libmvec calls: see VECTOR_CALLS)
_SIMPLE = {"add", "sub", "mul", "div", "neg", "abs", "square", "sqrt", "where", "min", "max",
           "gt", "ge", "lt", "le", "eq", "ne", "and", "or", "not"}
#: cost of one scalar operation, in simple operations (a libm call: ~20)
_COST = {"div": 4.0, "sqrt": 6.0}
_CALL_COST = 20.0
#: leaves that are arrays whose 4 neighbours can be loaded as one vector.  Not the state x: the
#: step's last scalar stores wrote it, and a wide load of narrow stores stalls (measured slower)
WINDOW_LEAVES = {"y", "par"}
#: lanes of every pack: pairs too, since AVX2 does 4 at the price of 2 and libmvec's 2-lane forms are slower
LANES = 4
#: cost of the vector form against one scalar operation
_VCOST = {"div": 8.0, "sqrt": 12.0}


class Pack:
    """2-4 nodes of one operation computed as one 4-lane vector (lanes in order, spare lanes
    repeat the first)."""

    __slots__ = ("lanes", "op", "id")

    def __init__(self, lanes, id_):
        self.lanes = tuple(lanes)
        self.op = lanes[0].op
        self.id = id_

    @property
    def is_bool(self) -> bool:
        return self.lanes[0].is_bool

    def __repr__(self):
        return f"Pack({self.op}, {[n.id for n in self.lanes]})"


#: seed tiers: the instances of one block class run the same kernel, so their graphs are isomorphic
#: deep down; the elements of one vector port only sometimes are
INSTANCES, ELEMENTS = 0, 1


def seed_groups(layout, trace) -> list[tuple]:
    """(tier, nodes) groups worth computing side by side: the same element of the same port (or
    state derivative) of every instance of one block class, and the elements of each vector port."""
    kinds: dict = {}
    for bname, b in layout.blocks.items():
        sig = (type(b), tuple((q.name, q.size) for q in b.outputs), tuple((s.name, s.size) for s in b.states))
        kinds.setdefault(sig, []).append(bname)
    groups = []

    def take(nodes, tier=INSTANCES):
        nodes = [n for n in nodes if isinstance(n, Expr) and n.op not in LEAVES]
        for i in range(0, len(nodes), 4):
            if len(nodes[i:i + 4]) > 1:
                groups.append((tier, tuple(nodes[i:i + 4])))

    for names in kinds.values():
        if len(names) < 2:
            continue
        b = layout.blocks[names[0]]
        for q in b.outputs:
            for i in range(q.size):
                take([trace.outputs.get(layout.out_offset[(n, q.name)] + i) for n in names])
        for s in b.states:
            for i in range(s.size):
                take([trace.derivs.get(layout.state_offset[(n, s.name)] + i) for n in names])
    for bname, b in layout.blocks.items():
        for q in b.outputs:
            if q.size > 1:
                take([trace.outputs.get(layout.out_offset[(bname, q.name)] + i) for i in range(q.size)], ELEMENTS)
        for s in b.states:
            if s.size > 1:
                take([trace.derivs.get(layout.state_offset[(bname, s.name)] + i) for i in range(s.size)], ELEMENTS)
    return groups


def state_groups(layout, states) -> list[tuple]:
    """The elements of each vector state of ``states`` (x index -> node): a stage state of an RK4
    step, say."""
    groups = []
    for bname, b in layout.blocks.items():
        for s in b.states:
            off = layout.state_offset[(bname, s.name)]
            nodes = [states[off + i] for i in range(s.size)]
            nodes = [n for n in nodes if isinstance(n, Expr) and n.op not in LEAVES]
            groups += [(ELEMENTS, tuple(nodes[i:i + 4])) for i in range(0, len(nodes), 4) if len(nodes[i:i + 4]) > 1]
    return groups


def _packable(n, vector_calls) -> bool:
    return isinstance(n, Expr) and (n.op in _SIMPLE or n.op in vector_calls)


def find_packs(nodes, seeds, vector_calls, fixed=None) -> dict:
    """``{node id: (Pack, lane)}`` for the graph ``nodes`` (children before parents); ``fixed(a)``:
    whether operand ``a`` is precomputed (a gather of such operands is one load)."""
    index = {n.id: i for i, n in enumerate(nodes)}
    below: dict = {}  # node id -> bitset of the graph nodes its value depends on (itself included)
    for i, n in enumerate(nodes):
        bits = 1 << i
        for a in n.args:
            if isinstance(a, Expr) and a.id in below:
                bits |= below[a.id]
        below[n.id] = bits
    home: dict = {}
    packs: list = []

    def independent(lanes):
        for a in lanes:
            for b in lanes:
                if a is not b and below[a.id] >> index[b.id] & 1:
                    return False
        return True

    def pack(seed):
        """Pack ``seed`` and, depth first, the operands of its lanes while they stay isomorphic."""
        stack = [seed]
        while stack:
            lanes = stack.pop()
            if len(lanes) < 2 or not all(_packable(n, vector_calls) and n.id in index for n in lanes):
                continue
            if len({n.id for n in lanes}) < len(lanes) or any(n.id in home for n in lanes):
                continue
            op, arity = lanes[0].op, len(lanes[0].args)
            if any(n.op != op or len(n.args) != arity or n.is_bool != lanes[0].is_bool for n in lanes):
                continue
            if not independent(lanes):
                continue
            p = Pack(lanes, len(packs))
            packs.append(p)
            for k, n in enumerate(lanes):
                home[n.id] = (p, k)
            stack += [tuple(n.args[j] for n in lanes) for j in reversed(range(arity))]

    # groups of three or four before pairs (a pair must not split a triple), instances before elements
    for _, g in sorted(seeds, key=lambda s: (len(s[1]) < 3, s[0], -len(s[1]))):
        pack(tuple(g))
    _prune(nodes, packs, home, fixed)
    return home


def _ids(lanes) -> tuple:
    return tuple(a.id if isinstance(a, Expr) else ("c", a) for a in lanes)


def _cost(op) -> float:
    return _COST.get(op, 1.0) if op in _SIMPLE else _CALL_COST


def operand_source(lanes, home):
    """How an operand vector is made, and what that costs (in simple operations):
    ``("pack", P)`` an existing pack as it is (0); ``("const", None)`` (0); ``("broadcast", None)``
    one value in every lane (1); ``("shuffle", (packs, lane indices))`` lanes of one or two packs (1
    or 2); ``("gather", n)`` n distinct values inserted one by one (n)."""
    ids = _ids(lanes)
    homes = [home.get(a.id) if isinstance(a, Expr) else None for a in lanes]
    if homes[0] and _ids(homes[0][0].lanes) == ids:
        return ("pack", homes[0][0])
    if all(not isinstance(a, Expr) for a in lanes):
        return ("const", None)
    if len(set(ids)) == 1:
        return ("broadcast", None)
    if all(isinstance(a, Expr) and a.op in WINDOW_LEAVES and a.op == lanes[0].op for a in lanes):
        idx = [a.args[0] for a in lanes]
        if max(idx) - min(idx) < 4:  # one load of 4 neighbours, then a shuffle
            return ("window", (lanes[0].op, idx))
    if all(homes) and len({h[0].is_bool for h in homes}) == 1:
        srcs = list({h[0].id: h[0] for h in homes}.values())
        if len(srcs) <= 2:
            return ("shuffle", (srcs, [4 * srcs.index(h[0]) + h[1] for h in homes]))
    return ("gather", len(set(ids)))


def source_cost(kind, src) -> float:
    if kind in ("pack", "const"):
        return 0.0
    if kind in ("broadcast", "window"):
        return 1.0
    if kind == "shuffle":
        return float(len(src[0]))
    return float(src)


def _users(nodes) -> dict:
    users: dict = {}
    for n in nodes:
        for a in n.args:
            if isinstance(a, Expr):
                users.setdefault(a.id, []).append(n)
    return users


def _gain(p, home, users, fixed, paid=frozenset()):
    """(simple operations saved by pack ``p``, the packs it reads whole or shuffled, the gathers it
    makes): the scalar operations it replaces, less its vector operation, the gathers of operands
    from scalars (one that ``paid`` holds is made already: the same vector is built once) and the
    extraction of lanes that scalar code reads."""
    k = len(p.lanes)
    g = k * _cost(p.op) - (_VCOST.get(p.op, 1.0) if p.op in _SIMPLE else _CALL_COST)
    linked, gathers = [], []
    for j in range(len(p.lanes[0].args)):
        lanes = tuple(n.args[j] for n in p.lanes)
        kind, m = operand_source(lanes, home)
        if kind in ("gather", "broadcast", "window"):
            key = _ids(lanes)
            gathers.append(key)
            if key in paid:
                continue
        g -= 0.5 if kind == "gather" and fixed and all(fixed(a) for a in lanes) else source_cost(kind, m)
        if kind == "pack":
            linked.append(m)
        elif kind == "shuffle":
            linked += m[0]
    for n in p.lanes:
        if not users.get(n.id) or any(u.id not in home for u in users[n.id]):
            g -= 1.0
    return g, linked, gathers


def _prune(nodes, packs, home, fixed=None):
    """Drop each tree of packs (packs feeding one another whole) that costs more as vectors than
    as scalars (see _gain)."""
    users = _users(nodes)
    parent = list(range(len(packs)))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    gain = [0.0] * len(packs)
    paid: set = set()
    for p in packs:
        gain[p.id], linked, gathers = _gain(p, home, users, fixed, paid)
        paid.update(gathers)
        for q in linked:
            parent[find(p.id)] = find(q.id)
    total: dict = {}
    for p in packs:
        total[find(p.id)] = total.get(find(p.id), 0.0) + gain[p.id]
    for p in packs:
        if total[find(p.id)] <= 0.0:
            for n in p.lanes:
                del home[n.id]


# ------------------------------------------------------------------------------ schedule
def plan(nodes, seeds, vector_calls, fixed=None):
    """(home, items): the packs of ``nodes`` and an order to compute them in.  Items are scalar
    nodes, :class:`Pack` s, and lists of up to 4 independent scalar calls of one libm function
    (made together, as :func:`robofish.codegen.c_emit.emit_statements` does without packs)."""
    home = find_packs(nodes, seeds, vector_calls, fixed)
    while True:
        items = schedule(nodes, home, vector_calls)
        if items is not None:
            return home, items
        # two packs wait for each other (a lane of one reads a lane of the other): drop the newest
        newest = max({p.id: p for p, _ in home.values()}.values(), key=lambda p: p.id)
        for n in newest.lanes:
            del home[n.id]


def schedule(nodes, home, vector_calls):
    """The order to compute ``nodes`` in, with the packs of ``home`` as units: every cheap unit as
    early as it can be, scalar calls only when nothing cheap is left (so that independent calls of
    one function become ready together, returned as lists of up to 4); None on a cycle of packs."""
    def unit(n):
        h = home.get(n.id)
        return ("p", h[0].id) if h else ("n", n.id)

    inside = {n.id for n in nodes}
    deps: dict = {}
    what: dict = {}
    for n in nodes:
        u = unit(n)
        what[u] = home[n.id][0] if u[0] == "p" else n
        d = deps.setdefault(u, set())
        for a in n.args:
            if isinstance(a, Expr) and a.id in inside:
                v = unit(a)
                if v != u:
                    d.add(v)
    users: dict = {}
    for u, d in deps.items():
        for v in d:
            users.setdefault(v, []).append(u)
    waiting = {u: len(d) for u, d in deps.items()}
    rank = {}
    for i, n in enumerate(nodes):
        rank.setdefault(unit(n), i)

    def is_call(u):
        return u[0] == "n" and what[u].op in vector_calls

    ready = sorted((u for u, w in waiting.items() if w == 0), key=rank.get)
    cheap = [u for u in ready if not is_call(u)]
    calls = [u for u in ready if is_call(u)]
    out, count = [], [0]

    def done(u):
        count[0] += 1
        for v in users.get(u, ()):
            waiting[v] -= 1
            if waiting[v] == 0:
                (calls if is_call(v) else cheap).append(v)

    while cheap or calls:
        while cheap:
            u = cheap.pop(0)
            out.append(what[u])
            done(u)
        by_op: dict = {}
        for u in calls:
            by_op.setdefault(what[u].op, []).append(u)
        calls = []
        for op, group in by_op.items():
            for i in range(0, len(group), 4):
                chunk = [what[u] for u in group[i:i + 4]]
                out.append(chunk if len(chunk) > 1 else chunk[0])
            for u in group:
                done(u)
    return out if count[0] == len(deps) else None


# ------------------------------------------------------------------------------ C text
#: vector types and the helpers packed code needs (GCC vector extensions; AVX for the 4-lane ones)
PRELUDE = r"""
typedef double rf_v4d __attribute__((vector_size(32)));
typedef long long rf_v4l __attribute__((vector_size(32)));
#define RF_LANES(W, D, L, SQRT) \
static inline D rf_v##W##_sel(L m, D a, D b) { return (D)(((L)a & m) | ((L)b & ~m)); } \
static inline L rf_v##W##_selm(L m, L a, L b) { return (a & m) | (b & ~m); } \
static inline D rf_v##W##_abs(D a) { return (D)((L)a & ((L){0} + 0x7fffffffffffffffLL)); } \
static inline D rf_v##W##_min(D a, D b) { return rf_v##W##_sel((a < b) | (a != a), a, b); } \
static inline D rf_v##W##_max(D a, D b) { return rf_v##W##_sel((a > b) | (a != a), a, b); } \
static inline D rf_v##W##_sqrt(D a) { return SQRT(a); } \
static inline D rf_v##W##_load(const double *p) { D v; memcpy(&v, p, sizeof v); return v; }
RF_LANES(4, rf_v4d, rf_v4l, __builtin_ia32_sqrtpd256)
"""

_VBINARY = {"add": "+", "sub": "-", "mul": "*", "div": "/", "gt": ">", "ge": ">=", "lt": "<", "le": "<=",
            "eq": "==", "ne": "!=", "and": "&", "or": "|"}


def vector_call(op: str, args) -> str:
    """The libmvec call of ``op`` on 4-lane vector arguments (x86_64 vector ABI name, AVX2 form)."""
    return f"_ZGVdN4{'v' * len(args)}_{op}({', '.join(args)})"


def call_prelude(functions) -> str:
    """Declarations of libmvec's 4-lane AVX2 forms of ``functions`` (x86_64 vector ABI names)."""
    return "".join(f"rf_v4d _ZGVdN4{'vv' if f == 'atan2' else 'v'}_{f}(rf_v4d{', rf_v4d' if f == 'atan2' else ''});\n"
                   for f in sorted(functions))


def _mask_use(p, j) -> bool:
    """Whether operand j of pack p is a mask (a vector of 0 / -1) rather than doubles."""
    return p.op in ("and", "or", "not") or (p.op == "where" and (j == 0 or p.is_bool))


def emit_pack(p, home, scalar_ref, c_const, prefix, hoist=None, sizes=None) -> str:
    """One C statement computing pack ``p`` into ``{prefix}p{id}``.  ``hoist(lanes, text)``, if
    given, may return the name of a precomputed vector for a gather of invariant lanes; ``sizes``
    (leaf kind -> array length) allows loading neighbouring leaves as one vector."""
    W = LANES
    D, L = (f"rf_v{W}d", f"rf_v{W}l")

    def operand(j):
        lanes = [n.args[j] for n in p.lanes]
        lanes += [lanes[0]] * (W - len(lanes))
        mask = _mask_use(p, j)
        kind, src = operand_source(tuple(n.args[j] for n in p.lanes), home)
        if kind == "pack" and src.is_bool == mask:
            return f"{prefix}p{src.id}"
        if kind == "window" and not mask and sizes and sizes.get(src[0], 0) >= W:
            base = min(min(src[1]), sizes[src[0]] - W)
            idx = [i - base for i in src[1]]
            idx += [idx[0]] * (W - len(idx))
            load = f"rf_v{W}_load(&{scalar_ref(Expr(src[0], (base,), -1))})"
            text = load if idx == list(range(W)) else f"__builtin_shuffle({load}, (rf_v{W}l){{{', '.join(map(str, idx))}}})"
            if hoist is not None and src[0] == "par":
                return hoist(lanes, text) or text
            return text
        if kind == "shuffle" and src[0][0].is_bool == mask:
            idx = src[1] + [src[1][0]] * (W - len(src[1]))
            names = ", ".join(f"{prefix}p{q.id}" for q in src[0])
            return f"__builtin_shuffle({names}, (rf_v{W}l){{{', '.join(map(str, idx))}}})"
        vals = []
        for a in lanes:
            if not isinstance(a, Expr):
                vals.append(("-1LL" if a else "0LL") if mask else c_const(a))
            elif mask:
                h = home.get(a.id)
                vals.append(f"{prefix}p{h[0].id}[{h[1]}]" if h and h[0].is_bool else f"-(long long)({scalar_ref(a)})")
            else:
                vals.append(scalar_ref(a))
        text = f"({L if mask else D}){{{', '.join(vals)}}}"
        if hoist is not None and not mask and kind != "const":
            return hoist(lanes, text) or text
        return text

    args = [operand(j) for j in range(len(p.lanes[0].args))]
    op = p.op
    if op in _VBINARY:
        e = f"{args[0]} {_VBINARY[op]} {args[1]}"
    elif op == "neg":
        e = f"-{args[0]}"
    elif op == "not":
        e = f"~{args[0]}"
    elif op == "square":
        e = f"{args[0]} * {args[0]}"
    elif op == "where":
        e = f"rf_v{W}_sel{'m' if p.is_bool else ''}({args[0]}, {args[1]}, {args[2]})"
    elif op in ("abs", "min", "max", "sqrt"):
        e = f"rf_v{W}_{op}({', '.join(args)})"
    else:  # a libmvec call
        e = vector_call(op, args)
    return f"const {L if p.is_bool else D} {prefix}p{p.id} = {e};"


class Invariants:
    """Values that depend on the parameters alone (scalars, and gathers of them into vectors):
    computed once per advance into a ``rf_inv`` by ``rf_invariants(par, inv)``, read by the
    functions :func:`robofish.codegen.c_emit.emit_statements` writes.  Shared by the calls that write one
    model, so a value both the outputs and the derivatives use is computed once."""

    def __init__(self, vector: bool):
        self.vector = vector
        self.scalars: dict = {}
        self.vectors: dict = {}
        self.lines: list = []

    def scalar(self, key, expr) -> str:
        if key not in self.scalars:
            self.scalars[key] = len(self.scalars)
            self.lines.append(f"    inv->s[{self.scalars[key]}] = {expr};")
        return f"inv->s[{self.scalars[key]}]"

    def ref(self, key):
        k = self.scalars.get(key)
        return None if k is None else f"inv->s[{k}]"

    def gather(self, key, expr) -> str:
        if key not in self.vectors:
            self.vectors[key] = len(self.vectors)
            self.lines.append(f"    inv->v[{self.vectors[key]}] = {expr};")
        return f"inv->v[{self.vectors[key]}]"

    def source(self) -> str:
        vec = f"    rf_v4d v[{max(len(self.vectors), 1)}];\n" if self.vector else ""
        return ("typedef struct rf_inv {\n" + vec + f"    double s[{max(len(self.scalars), 1)}];\n}} rf_inv;\n\n"
                "/* the values that depend on the parameters alone, once per advance */\n"
                "static void rf_invariants(const double *par, rf_inv *inv)\n{\n    (void)par; (void)inv;\n"
                + "\n".join(self.lines) + "\n}\n")
