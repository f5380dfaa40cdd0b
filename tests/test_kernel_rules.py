"""Issue 23: a kernel that breaks the kernel rules is named when its assembly is loaded (by the CLI or
the API) or a simulator is built, whatever the backend (numba ran it silently, a one-member numpy run too, a numpy sweep crashed with numpy's
"truth value of an array" and only the C paths gave the good message)."""
import textwrap

import pytest

from robofish.assembly import load_layout
from robofish.cli import main
from robofish.codegen import CodegenError

from test_block_writing import _assembly
from test_core_cli import BASE

BLOCKS = textwrap.dedent('''\
    from robofish import Block, Port, register


    @register
    class RuleBreakingClamp(Block):
        inputs = (Port("u", 1, "1"),)
        outputs = (Port("y", 1, "1"),)

        @staticmethod
        def output(t, x, u, p, y):
            if u.u > 0.5:
                y.y[0] = 0.5
            else:
                y.y[0] = u.u
    ''')


@pytest.fixture
def bad_variant(tmp_path):
    (tmp_path / "rule_breaking_blocks.py").write_text(BLOCKS, encoding="utf-8")
    (tmp_path / "bad.yaml").write_text(f"extends: {BASE}\nname: bad-clamp\nimports: [rule_breaking_blocks]\n"
                                       "blocks:\n  clamp: {type: RuleBreakingClamp}\n"
                                       "connections:\n  clamp.u: \"body.q[0]\"\n", encoding='utf-8')
    return tmp_path / "bad.yaml"


@pytest.mark.parametrize("how", ["api", "simulator"])
def test_loading_names_the_block_the_kernel_and_the_line(bad_variant, how):
    import robofish
    from robofish.simulator import Simulator

    with pytest.raises(CodegenError) as e:
        robofish.load(bad_variant) if how == "api" else Simulator(load_layout(bad_variant), backend="numpy")
    msg = str(e.value)
    assert "block clamp (RuleBreakingClamp), kernel output" in msg and "rule_breaking_blocks.py:11" in msg
    assert "if u.u > 0.5" in msg and "where()" in msg and "breaks the kernel rules" in msg


@pytest.mark.parametrize("command", [["simulate", "{v}", "--backend", "numpy", "--duration", "0.01", "--out", "{d}/x.csv"],
                                     ["simulate", "{v}", "--duration", "0.01", "--out", "{d}/x.csv"],
                                     ["sweep", "{v}", "f=0.5,1", "--backend", "numpy", "--duration", "0.1",
                                      "--out", "{d}/sw"]])
def test_every_backend_gets_the_message_first(bad_variant, capsys, command):
    args = [a.format(v=bad_variant, d=bad_variant.parent) for a in command]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("robofish: error: block clamp (RuleBreakingClamp), kernel output") and err.count("\n") == 1
    assert not (bad_variant.parent / "x.csv").exists() and not (bad_variant.parent / "sw").exists()


def test_a_diagram_within_the_rules_loads_and_the_check_is_cached(monkeypatch):
    import robofish.codegen.trace as trace

    from robofish.kernel_rules import check_kernel_rules

    check_kernel_rules(load_layout("robofish"))
    calls = []
    monkeypatch.setattr(trace, "trace_layout", lambda *a, **k: calls.append(a))
    check_kernel_rules(load_layout("robofish", ["hydro3.c_L1=0.7"]))  # the same blocks: no second trace
    assert calls == []


def test_a_layout_that_passed_is_not_checked_again_until_a_block_is_another(monkeypatch):
    """Every Simulator asks; a layout whose blocks passed answers at once, one with a new block object
    (a rule-breaking one, say) is checked again."""
    import robofish.kernel_rules as rules

    layout = load_layout("robofish")
    rules.check_kernel_rules(layout)
    looked = []
    monkeypatch.setattr(rules, "check_helpers", lambda lay: looked.append(lay))
    rules.check_kernel_rules(layout)
    assert looked == []
    layout.blocks["hull"] = type(layout.blocks["hull"])()  # another object in the same place
    rules.check_kernel_rules(layout)
    assert looked == [layout]


def test_default_vectors_follow_the_diagram_and_each_simulator_gets_its_own():
    from robofish.simulator import Simulator

    layout = load_layout("robofish")
    off, _ = layout.param_decl("hull.C_D")
    a = Simulator(layout)
    a.PAR[0, off] = 99.0  # one simulator's parameters are its own
    assert Simulator(layout).PAR[0, off] == 0.672
    layout.diagram.set_param("hull", "C_D", 1.25)  # a binding made after the layout was built counts
    assert Simulator(layout).PAR[0, off] == 1.25
    xoff = layout.state_offset[("body", "position")]
    layout.diagram.set_initial("body", "position", [0.0, 0.0, 0.3])
    assert Simulator(layout).X[0, xoff + 2] == 0.3


HELPER = "from robofish import kernel_helper\n\n\n@kernel_helper\ndef half(v):\n    return 0.5 * v\n"
HALVING = textwrap.dedent('''\
    from robofish import Block, Port, register

    from halving_helper import half


    @register
    class Halving(Block):
        inputs = (Port("u", 1, "1"),)
        outputs = (Port("y", 1, "1"),)

        @staticmethod
        def output(t, x, u, p, y):
            y.y = half(u.u)
    ''')


def test_a_passed_helper_check_is_recorded_and_read_again_only_when_a_source_changes(tmp_path, monkeypatch):
    """A warm start does not parse the kernels again: the record of a passed check names the content
    of every source file it read (here the block's and its helper's), and another process trusts it
    while those files are the same."""
    import robofish.framework as framework
    import robofish.kernel_rules as rules

    monkeypatch.setenv("ROBOFISH_CACHE", str(tmp_path / "cache"))
    (tmp_path / "halving_helper.py").write_text(HELPER, encoding="utf-8")
    layout = load_layout(_assembly(tmp_path, HALVING, "Halving", "halving"))  # writes halving_blocks.py
    read = []
    real = framework.function_tree
    monkeypatch.setattr(framework, "function_tree", lambda fn: read.append(fn.__name__) or real(fn))

    def a_new_process():
        monkeypatch.setattr(rules, "_HELPERS_CHECKED", set())
        read.clear()
        rules.check_helpers(layout)
        return sorted(set(read))

    assert {"half", "output"} <= set(a_new_process())  # an empty cache: every block's sources read
    records = list((tmp_path / "cache" / "rules").iterdir())
    halving = [r for r in records if "halving_helper.py" in r.read_text(encoding="utf-8")]
    assert len(halving) == 1 and "halving_blocks.py" in halving[0].read_text(encoding="utf-8")
    assert a_new_process() == []  # the record holds: no source read
    (tmp_path / "halving_helper.py").write_text(HELPER.replace("0.5 * v", "v / 2.0"), encoding="utf-8")
    assert a_new_process() == ["half", "output"]  # the helper's file changed: read again
    assert a_new_process() == []
    for record in (tmp_path / "cache" / "rules").iterdir():
        record.write_bytes(b"\xff\xfe damaged")
    assert {"half", "output"} <= set(a_new_process())  # damaged records vouch for nothing
    assert a_new_process() == []
