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
    """The block diagram (robofish.block_diagram: a layered left-to-right layout, wires named by port)."""
    from robofish.block_diagram import draw_block_diagram

    draw_block_diagram(layout, path)
