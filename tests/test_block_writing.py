"""Writing a block (issue 24): size-1 outputs written as scalars, constants that every backend treats
alike (const), state output ports copied by the framework, and the one @kernel_helper rule, each on
the numpy path, under numba and through the tracer (the C backend)."""
import textwrap

import numpy as np
import pytest

from robofish.assembly import load_layout
from robofish.codegen import CodegenError
from robofish.errors import AssemblyError
from robofish.simulator import Simulator

BACKENDS = ["numpy", "numba", "c"]

BLOCKS = '''\
    import numpy as np

    from robofish import Block, Param, Port, State, const, kernel_helper, register, where


    @register
    class _WrittenAsScalars(Block):
        """y = 2u and y3 = (u, 1, 2), the size-1 outputs stored as scalars, the vector element by element."""

        inputs = (Port("u", 1, "1"),)
        outputs = (Port("y", 1, "1"), Port("old", 1, "1"), Port("y3", 3, "1"), Port("nan_free", 1, "1"),
                   Port("nan_kept", 1, "1"), Port("s", 1, "1", state="s"), Port("h", 2, "m", state="h"))
        states = (State("s", 1, "1", start=0.5), State("h", 2, "m", start=[3.0, 4.0]))
        feedthrough = {"y": ["u"], "old": ["u"], "y3": ["u"], "nan_free": ["u"], "nan_kept": ["u"]}

        @staticmethod
        def output(t, x, u, p, y):
            y.y = 2.0 * u.u
            y.old[0] = 3.0 * u.u                      # indexing keeps working
            y.y3[0], y.y3[1], y.y3[2] = u.u, 1.0, 2.0
            nan = np.log(u.u - 10.0)                  # u < 10: NaN on every backend
            y.nan_free = const(1.5, like=nan)          # a constant never depends on what like holds
            y.nan_kept = where(nan == nan, 0.0, 7.0)   # (NaN != NaN: 7)

        @staticmethod
        def derivative(t, x, u, p, dx):
            dx.s[0] = -x.s[0]
            dx.h[0] = 0.0
            dx.h[1] = 1.0
    '''

ASSEMBLY = '''\
    name: written
    imports: [{module}]
    blocks:
      src: {{type: Constant, params: {{value: [0.25]}}}}
      w: {{type: {block}}}
    connections:
      w.u: src.y
    outputs:
      Y: {{from: w.y}}
    '''


def _assembly(tmp_path, source, block, name):
    module = f"{name}_blocks"
    (tmp_path / f"{module}.py").write_text(textwrap.dedent(source), encoding="utf-8")
    path = tmp_path / f"{name}.yaml"
    path.write_text(textwrap.dedent(ASSEMBLY.format(module=module, block=block)), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    return load_layout(_assembly(tmp_path_factory.mktemp("written"), BLOCKS, "_WrittenAsScalars", "written"))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.filterwarnings("ignore:invalid value encountered")
def test_scalar_outputs_constants_and_state_ports_on_every_backend(written, backend):
    sim = Simulator(written, batch=3, backend=backend)
    sim.simulate(0.2)
    out = {name: sim.output(f"w.{name}") for name in ("y", "old", "y3", "nan_free", "nan_kept", "s", "h")}
    assert np.array_equal(out["y"][:, 0], [0.5] * 3) and np.array_equal(out["old"][:, 0], [0.75] * 3)
    assert np.array_equal(out["y3"], [[0.25, 1.0, 2.0]] * 3)
    assert np.array_equal(out["nan_free"][:, 0], [1.5] * 3) and np.array_equal(out["nan_kept"][:, 0], [7.0] * 3)
    # state output ports: the states themselves, copied by the framework (s = 0.5 e^-t, h = (3, 4 + t))
    assert out["s"][:, 0] == pytest.approx(0.5 * np.exp(-0.2), rel=1e-9)
    np.testing.assert_allclose(out["h"], [[3.0, 4.2]] * 3, rtol=1e-12)


def test_the_numpy_path_gets_one_constant_per_member():
    from robofish import const

    assert const(2.0, like=np.full(4, np.nan)).tolist() == [2.0] * 4
    assert const(2.0, like=np.nan) == 2.0 and type(const(0, like=1.0)) is float


def test_state_output_ports_feed_through_no_input_and_name_a_real_state():
    from robofish import Block, Port, State
    from robofish.framework import KernelError

    class Held(Block):
        inputs = (Port("u", 1, "1"),)
        outputs = (Port("s", 2, "1", state="s"), Port("bad", 1, "1", state="nothing"))
        states = (State("s", 2, "1"),)

    b = Held()
    assert not b.feeds_through("s", "u")  # default feedthrough is ALL: the state port is exempt
    with pytest.raises(KernelError, match="output bad declares state='nothing'.*has no state 'nothing'"):
        b.state_outputs()


def test_the_shipped_bodies_and_held_blocks_copy_their_states_through_the_framework():
    from robofish.blocks.control import DepthHold
    from robofish.blocks.rigid_body import RigidBody
    from robofish.blocks.sensors import IMU

    assert RigidBody().state_outputs() == (("position", "position"), ("q", "q"), ("V", "V"), ("omega", "omega"))
    assert DepthHold().state_outputs() == (("offset", "out"),)
    assert IMU().state_outputs() == (("attitude", "attitude"), ("rate", "rate"), ("accel", "accel"))
    layout = load_layout("robofish")
    sim = Simulator(layout, batch=1, backend="numpy")
    sim.set_input("f", 1.0)
    sim.set_input("P3", 20.0)
    sim.simulate(0.3)
    x = sim.X[0]
    for port in ("position", "q", "V", "omega"):
        off, size = layout.state_offset[("body", port)], layout.blocks["body"].port("output", port).size
        assert np.array_equal(sim.output(f"body.{port}")[0], x[off:off + size])
    assert np.any(sim.output("body.V")[0] != 0)


VECTOR_STORED_AS_SCALAR = '''\
    from robofish import Block, Port, register


    @register
    class _ScalarIntoAVector(Block):
        inputs = (Port("u", 1, "1"),)
        outputs = (Port("y", 1, "1"), Port("v", 3, "1"))

        @staticmethod
        def output(t, x, u, p, y):
            y.y = u.u
            y.v = u.u
    '''


def test_a_scalar_store_into_a_vector_port_is_named_at_load(tmp_path):
    path = _assembly(tmp_path, VECTOR_STORED_AS_SCALAR, "_ScalarIntoAVector", "vector")
    with pytest.raises(AssemblyError) as e:
        load_layout(path)
    msg = str(e.value)
    assert "block w (_ScalarIntoAVector), kernel output" in msg and "vector_blocks.py:12: y.v = ..." in msg
    assert "output v has 3 elements: write y.v[i]" in msg


UNDECORATED = '''\
    from robofish import Block, Port, State, kernel_helper, register


    def _double(v):
        return 2.0 * v


    @kernel_helper
    def _decorated(v):
        return _double(v)


    @register
    class _CallsAPlainFunction(Block):
        inputs = (Port("u", 1, "1"),)
        outputs = (Port("y", 1, "1"),)

        @staticmethod
        def output(t, x, u, p, y):
            y.y = _decorated(u.u)


    @register
    class _UpdateCallsAPlainFunction(Block):
        inputs = (Port("u", 1, "1"),)
        outputs = (Port("y", 1, "1", state="held"),)
        discrete_states = (State("held", 1, "1"),)
        feedthrough = {}
        sample = (0.1, 0.0)

        def update(self, t, x, u, p, xn, rng):
            f = _double  # through a local name too
            xn.held[0] = f(u.u)
    '''


@pytest.mark.parametrize("block, kind, line", [("_CallsAPlainFunction", "output", 10),
                                               ("_UpdateCallsAPlainFunction", "update", 32)])
def test_a_kernel_calling_an_undecorated_helper_is_named_at_load(tmp_path, block, kind, line):
    path = _assembly(tmp_path, UNDECORATED, block, f"undecorated{kind}")
    with pytest.raises(CodegenError) as e:
        Simulator(load_layout(path), backend="numpy")
    msg = str(e.value)
    assert f"block w ({block}), kernel {kind}" in msg and f"_blocks.py:{line}: _double() is not a @kernel_helper" in msg


def test_switches_are_whole_numbers_with_named_choices():
    from robofish import Param
    from robofish.blocks import body, fins

    with pytest.raises(ValueError, match="mode: a switch's choices are whole numbers"):
        Param("mode", 0.0, choices=(0.0, 0.5))
    with pytest.raises(ValueError, match="mode: the default 3.0 is not one of the choices"):
        Param("mode", 3.0, choices=(0.0, 1.0))
    assert fins.PectoralFin().param("side").choices == (fins.LEFT, fins.RIGHT) == (-1, 1)
    assert body.BodyHydrodynamics().param("strike_model").choices == (
        body.STRIKE_OFF, body.STRIKE_REGULARISED, body.STRIKE_LITERAL) == (0, 1, 2)


LOWERED = '''\
    def output(t, x, u, p, y):
        y.a = 2.0 * u.u[0]
        y.b[0] = 1.0
    '''


def test_a_lowered_kernel_is_kept_between_processes_and_lowered_again_when_its_file_changes(tmp_path, monkeypatch):
    """A warm start runs the lowered output kernels from the cache (as Python runs a module from its
    bytecode) instead of parsing their sources again; an edited file is lowered afresh."""
    import importlib.util
    import linecache
    import sys
    from types import SimpleNamespace as NS

    import robofish.framework as framework

    monkeypatch.setenv("ROBOFISH_CACHE", str(tmp_path / "cache"))
    path = tmp_path / "lowered_kernels.py"

    monkeypatch.setattr(sys, "dont_write_bytecode", True)  # no stale bytecode for a same-size edit

    def a_new_process(source):
        path.write_text(textwrap.dedent(source), encoding="utf-8")
        linecache.clearcache()
        spec = importlib.util.spec_from_file_location("lowered_kernels", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        read.clear()
        fn, stored = framework._lower(module.output, (), "Written")
        y = NS(a=np.zeros(1), b=np.zeros(1))
        fn(0.0, None, NS(u=np.array([3.0])), None, y)
        return read[:], stored, (y.a[0], y.b[0]), fn.__qualname__

    read = []
    real = framework.function_tree
    monkeypatch.setattr(framework, "function_tree", lambda fn: read.append(fn.__name__) or real(fn))
    cold = a_new_process(LOWERED)
    assert cold == (["output"], {"a": f"{path}:2"}, (6.0, 1.0), "Written.output")
    warm = a_new_process(LOWERED)
    assert warm == ([], *cold[1:])  # from the record: the same function, no source read
    edited = a_new_process(LOWERED.replace("2.0 *", "3.0 *"))
    assert edited == (["output"], {"a": f"{path}:2"}, (9.0, 1.0), "Written.output")
    assert a_new_process(LOWERED.replace("2.0 *", "3.0 *"))[0] == []
    import marshal

    for damage in (b"\x00garbage", marshal.dumps(7), marshal.dumps((1, {}, "output")), b""):
        for record in (tmp_path / "cache" / "lowered").iterdir():
            record.write_bytes(damage)
        assert a_new_process(LOWERED) == cold  # a damaged record is lowered again, and rewritten
        assert a_new_process(LOWERED) == warm
