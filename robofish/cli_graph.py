"""``robofish graph ASSEMBLY``: blocks, connections and evaluation order (optionally drawn)."""
from .assembly import load_layout
from .cli_params import format_table, parameter_table
from .layout import describe


def add_arguments(p):
    from .validate import output_file

    p.add_argument("assembly", help="assembly YAML file or shipped name (e.g. robofish)")
    p.add_argument("--draw", metavar="FILE.png", type=output_file(".png"), help="also draw the block graph (PNG)")
    p.add_argument("--source", nargs="?", const="python", choices=("python", "c"),
                   help="print the generated code too: the numpy/numba glue (python, the default) or the C model")
    p.add_argument("--set", nargs="*", action="extend", default=[], metavar="block.param=V",
                   help='parameter values in the YAML syntax, e.g. "hydro3.S=60 cm^2" (repeatable)')


def run(args) -> int:
    layout = load_layout(args.assembly, args.set)
    print(describe(layout))
    print("\nparameters:\n" + format_table(parameter_table(layout)))
    if args.source == "c":
        from .codegen.c import model_sources
        for name, text in model_sources(layout).items():
            print(f"\n/* ---- {name} ---- */\n{text}")
    elif args.source:
        print("\n" + layout.source)
    if args.draw:
        draw(layout, args.draw)
        print(f"\nwrote {args.draw}")
    return 0


def draw(layout, path):
    """The block diagram (robofish.block_diagram: a layered left-to-right layout, wires named by port)."""
    from .block_diagram import draw_block_diagram

    if len(component_clusters(layout, layout.blocks)) > 1:  # components: one box per fish
        return draw_clustered(layout, path)
    draw_block_diagram(layout, path)


def draw_clustered(layout, path):
    """A diagram made of components: each laid out on its own in a labelled box, stacked."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import networkx as nx

    from .io import atomic_path

    g = nx.DiGraph()
    g.add_nodes_from(layout.blocks)
    for c in layout.diagram.connections:
        g.add_edge(c.source.block, c.dest.block)
    # columns: depth in the direct-feedthrough DAG (stateful outputs start at column 1)
    depth = {}
    for b in nx.topological_sort(layout.feedthrough_graph):
        preds = list(layout.feedthrough_graph.predecessors(b))
        depth[b] = 1 + max((depth[p] for p in preds), default=0)
    for n in g.nodes:
        g.nodes[n]["layer"] = depth[n]
    for name, si in layout.diagram.inputs.items():
        g.add_node(f"[{name}]", layer=0)
        g.add_edge(f"[{name}]", si.to.block)
    clusters = component_clusters(layout, g.nodes)
    pos = clustered_positions(g, clusters) if len(clusters) > 1 else nx.multipartite_layout(g, subset_key="layer")
    fig, ax = plt.subplots(figsize=(14, 7 if len(clusters) <= 1 else 3.5 * len(clusters)))
    if len(clusters) > 1:
        _draw_clusters(ax, pos, clusters)
    blocks = [n for n in g.nodes if n in layout.blocks]
    nx.draw_networkx_nodes(g, pos, ax=ax, nodelist=blocks, node_color="#cde", node_size=1800)
    nx.draw_networkx_nodes(g, pos, ax=ax, nodelist=[n for n in g.nodes if n not in layout.blocks],
                           node_color="#fec", node_size=900)
    nx.draw_networkx_labels(g, pos, ax=ax, font_size=8)
    nx.draw_networkx_edges(g, pos, ax=ax, node_size=1800, arrowsize=12, connectionstyle="arc3,rad=0.15",
                           edge_color="#555")
    ax.set_title(f"{layout.diagram.name}: columns = depth of direct feedthrough (evaluation order left to right)")
    ax.axis("off")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)


# ----------------------------------------------------------------- components drawn as clusters
def component_clusters(layout, nodes) -> dict:
    """Nodes by the component they belong to (the first segment of a dotted name: ``fish2.body`` and
    the input ``[fish2.f]`` are ``fish2``); blocks of the top level under ""."""
    heads = {n.split(".")[0] for n in layout.blocks if "." in n}
    out: dict = {}
    for n in nodes:
        name = n.strip("[]")
        if n.startswith("["):  # a system input: the component of the block it feeds
            name = layout.diagram.inputs[name].to.block
        head = name.split(".")[0]
        out.setdefault(head if head in heads else "", []).append(n)
    return out


def clustered_positions(g, clusters: dict) -> dict:
    """Each component laid out in layers on its own, the components stacked in bands."""
    import networkx as nx

    pos = {}
    for i, (_, nodes) in enumerate(sorted(clusters.items())):
        sub = nx.multipartite_layout(g.subgraph(nodes), subset_key="layer") if len(nodes) > 1 else {nodes[0]: (0.0, 0.0)}
        for n, (x, y) in sub.items():
            pos[n] = (x, y - 2.5 * i)
    return pos


def _draw_clusters(ax, pos, clusters: dict) -> None:
    from matplotlib.patches import FancyBboxPatch

    for name, nodes in clusters.items():
        xs, ys = [pos[n][0] for n in nodes], [pos[n][1] for n in nodes]
        pad = 0.12
        ax.add_patch(FancyBboxPatch((min(xs) - pad, min(ys) - pad), max(xs) - min(xs) + 2 * pad,
                                    max(ys) - min(ys) + 2 * pad, boxstyle="round,pad=0.02", fc="#f4f4f4",
                                    ec="#999", zorder=0))
        ax.text(min(xs) - pad, max(ys) + pad + 0.03, name or "(top level)", fontsize=10, weight="bold")
