"""An FMI 2 host that calls an FMU at random through fmpy's low-level API (run in a subprocess by
tests/test_fuzz_fmu.py, so that a crash of the FMU shows as a dead process, not a dead test run).

    python fmu_fuzz_host.py FMU SEED CALLS CYCLES

CALLS random calls (out of order, NaN and out-of-bounds values, zero, negative and non-finite steps,
saved and garbage states), then CYCLES reset / re-instantiate cycles with the resident memory
measured.  Prints one JSON line: counts of each call's outcome, fatal statuses, RSS figures.
"""
from __future__ import annotations

import json
import math
import os
import random
import sys
from collections import Counter

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

FATAL = 4
TRACE = bool(os.environ.get("FUZZ_TRACE"))
VALUES = (math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, -1.0, 1.0, 1e-300, 45.0, -90.5)
STEPS = (0.01, 0.01, 0.005, 0.0, -0.01, math.nan, math.inf, 1e-12)


def rss_mib() -> float:
    with open("/proc/self/statm", encoding="utf-8") as fh:
        return int(fh.read().split()[1]) * 4096 / 2**20


class Host:
    def __init__(self, path: str, seed: int):
        self.md = read_model_description(path)
        self.dir = extract(path)
        self.rng = random.Random(seed)
        self.reals = [v.valueReference for v in self.md.modelVariables if v.type == "Real"]
        self.settable = [v.valueReference for v in self.md.modelVariables
                         if v.type == "Real" and v.causality in ("input", "parameter")]
        self.inputs = [v.valueReference for v in self.md.modelVariables if v.causality == "input"]
        self.ints = [v.valueReference for v in self.md.modelVariables if v.type == "Integer"]
        self.outcomes = Counter()
        self.fatal = []
        self.slave = None
        self.new()

    def new(self):
        if self.slave is not None:
            self.call("terminate", self.slave.terminate)
            self.slave.freeInstance()
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                               modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="fuzz")
        self.slave.instantiate()
        self.t, self.states = 0.0, []

    def call(self, name, fn, *args):
        if TRACE:
            print(name, *(a if not isinstance(a, bytes) else f"<{len(a)} bytes>" for a in args), file=sys.stderr, flush=True)
        try:
            out = fn(*args)
            self.outcomes[f"{name}: ok"] += 1
            return True, out
        except FMICallException as e:
            status = getattr(e, "status", None)
            self.outcomes[f"{name}: status {status}"] += 1
            if status == FATAL:
                self.fatal.append(name)
                self.slave = None  # fatal: the instance may not be used again
                self.new()
            return False, None

    # ------------------------------------------------------------------------ random calls
    def random_call(self):
        s, rng = self.slave, self.rng
        op = rng.choice(["setup", "enter", "exit", "set", "set", "set", "get", "step", "step", "step", "step",
                         "reset", "terminate", "save", "restore", "free_state", "serialize", "garbage", "ints",
                         "new", "init", "init"])
        if op == "init":  # the legal order, so that random steps often find a running instance
            for name, fn in (("setup", lambda: s.setupExperiment(None, 0.0)), ("enter", s.enterInitializationMode),
                             ("exit", s.exitInitializationMode)):
                self.call(name, fn)
            self.t = 0.0
        elif op == "setup":
            self.call(op, s.setupExperiment, None, rng.choice((0.0, 0.0, 1.0, -1.0, math.nan)))
        elif op == "enter":
            self.call(op, s.enterInitializationMode)
        elif op == "exit":
            self.call(op, s.exitInitializationMode)
        elif op == "set":
            vrs = rng.sample(self.settable, k=min(len(self.settable), rng.randint(1, 3)))
            self.call(op, s.setReal, vrs, [rng.choice(VALUES) for _ in vrs])
        elif op == "get":
            self.call(op, s.getReal, rng.sample(self.reals, k=min(len(self.reals), 20)))
        elif op == "ints":
            vr = rng.choice(self.ints)
            self.call(op, s.setInteger, [vr], [rng.choice((0, -1, 2**31 - 1, 7))])
            self.call(op, s.getInteger, [vr])
        elif op == "step":
            t = rng.choice((self.t, self.t, self.t, self.t + 0.1, -1.0, math.nan))
            h = rng.choice(STEPS)
            ok, _ = self.call(op, s.doStep, t, h)
            if ok:
                self.t = t + h
        elif op == "reset":
            ok, _ = self.call(op, s.reset)
            if ok:
                self.t, self.states = 0.0, []
        elif op == "terminate":
            self.call(op, s.terminate)
        elif op == "save":
            ok, st = self.call(op, s.getFMUstate)
            if ok:
                self.states.append((st, self.t))
        elif op == "restore" and self.states:
            st, t = rng.choice(self.states)
            ok, _ = self.call(op, s.setFMUstate, st)
            if ok:
                self.t = t
        elif op == "free_state" and self.states:
            st, _ = self.states.pop(rng.randrange(len(self.states)))
            self.call(op, s.freeFMUstate, st)
        elif op == "serialize" and self.states:
            st, t = rng.choice(self.states)
            ok, data = self.call(op, s.serializeFMUstate, st)
            if ok:
                ok, st2 = self.call(op, s.deSerializeFMUstate, data)
                if ok:
                    self.states.append((st2, t))
        elif op == "garbage":
            self.call(op, s.deSerializeFMUstate, bytes(rng.randrange(256) for _ in range(rng.randint(1, 64))))
        elif op == "new":
            self.new()

    # ------------------------------------------------------------------------ cycles
    def cycle(self, k: int):
        s = self.slave
        if k % 10 == 0:
            self.new()
            s = self.slave
        else:
            self.call("cycle reset", s.reset)
        self.call("cycle setup", s.setupExperiment, None, 0.0)
        self.call("cycle enter", s.enterInitializationMode)
        if self.inputs:
            self.call("cycle set", s.setReal, self.inputs[:1], [1.0])
        self.call("cycle exit", s.exitInitializationMode)
        self.call("cycle step", s.doStep, 0.0, 0.002)
        self.call("cycle get", s.getReal, self.reals[:5])


def main():
    path, seed, calls, cycles = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
    h = Host(path, seed)
    for _ in range(calls):
        h.random_call()
    warm = min(100, cycles // 5)
    for k in range(warm):
        h.cycle(k)
    rss0 = rss_mib()
    for k in range(warm, cycles):
        h.cycle(k)
    rss1 = rss_mib()
    h.call("terminate", h.slave.terminate)
    h.slave.freeInstance()
    print(json.dumps({"outcomes": dict(h.outcomes), "fatal": h.fatal, "rss_after_warmup_mib": rss0,
                      "rss_end_mib": rss1, "cycles": cycles - warm}))


if __name__ == "__main__":
    main()
