"""``robofish graph ASSEMBLY``: blocks, connections and evaluation order (optionally drawn)."""
from robofish.assembly import load_layout
from robofish.cli_params import format_table, parameter_table
from robofish.layout import describe


def add_arguments(p):
    from robofish.validate import output_file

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
        from robofish.codegen.c import model_sources
        for name, text in model_sources(layout).items():
            print(f"\n/* ---- {name} ---- */\n{text}")
    elif args.source:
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
    pos = nx.multipartite_layout(g, subset_key="layer")
    fig, ax = plt.subplots(figsize=(14, 7))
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
