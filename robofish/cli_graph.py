"""``robofish graph ASSEMBLY``: blocks, connections and evaluation order (optionally drawn)."""
from robofish.assembly import load_layout
from robofish.graph import describe


def add_arguments(p):
    p.add_argument("assembly", help="assembly YAML file or shipped name (e.g. robofish)")
    p.add_argument("--draw", metavar="FILE.png", help="also draw the block graph")
    p.add_argument("--source", action="store_true", help="print the generated glue code too")


def run(args) -> int:
    layout = load_layout(args.assembly)
    print(describe(layout))
    if args.source:
        print("\n" + layout.source)
    if args.draw:
        draw(layout, args.draw)
        print(f"\nwrote {args.draw}")
    return 0


def draw(layout, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import networkx as nx

    from robofish.io import atomic_path

    g = nx.DiGraph()
    g.add_nodes_from(layout.blocks)
    for c in layout.diagram.connections:
        g.add_edge(c.source.block, c.dest.block)
    for name, si in layout.diagram.inputs.items():
        g.add_edge(f"[{name}]", si.to.block)
    for n in g.nodes:
        g.nodes[n]["layer"] = 0
    order = {b: i for i, b in enumerate(layout.order)}
    for n in g.nodes:
        g.nodes[n]["layer"] = order.get(n, -1) + 1
    pos = nx.multipartite_layout(g, subset_key="layer")
    fig, ax = plt.subplots(figsize=(14, 7))
    nx.draw_networkx(g, pos, ax=ax, node_color=["#cde" if n in layout.blocks else "#fec" for n in g.nodes],
                     node_size=1600, font_size=8, arrowsize=12)
    ax.set_title(f"{layout.diagram.name}: blocks left to right in evaluation order")
    ax.axis("off")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
