"""FMI 3.0 co-simulation face of :class:`FishModel`, on pythonfmu3's Fmi3Slave (the second option).

Same model and variables as the FMI 2 face.  As with pythonfmu, a Python exception is fatal to the
instance, so refused calls log an error and return normally; a refused doStep returns False.  There
is no status shim for FMI 3: the status a host sees for a refused call is what pythonfmu3 makes of it.
"""
from __future__ import annotations

from pythonfmu3 import Fmi3Causality, Fmi3Slave, Fmi3Variability
from pythonfmu3.default_experiment import DefaultExperiment
from pythonfmu3.enums import Fmi3Initial, Fmi3Status
from pythonfmu3.unit import Unit
from pythonfmu3.variables import Float64, Int32

from . import interface
from .slave import FmiFace
from .units import base_unit

_CAUSALITY = {"input": Fmi3Causality.input, "output": Fmi3Causality.output,
              "parameter": Fmi3Causality.parameter, "local": Fmi3Causality.local}
_VARIABILITY = {"continuous": Fmi3Variability.continuous, "tunable": Fmi3Variability.tunable,
                "fixed": Fmi3Variability.fixed}


class FishFmi3(FmiFace, Fmi3Slave):
    CONFIG: dict = {}

    def __init__(self, **kwargs):
        Fmi3Slave.__init__(self, **kwargs)
        cfg = type(self).CONFIG
        self._describe(cfg, DefaultExperiment)
        self.time = 0.0
        self.register_variable(Int32("fmu_status", causality=Fmi3Causality.local, variability=Fmi3Variability.discrete,
                                     description=interface.STATUS.description,
                                     getter=self._take_status))
        self._fish_init(self.resources, cfg)
        self._check_backend()
        units = []
        for u in self._units():
            base = base_unit(u) or {}
            units.append(Unit(u, **{k: (float(x) if k == "factor" else int(x)) for k, x in base.items()}))
        self.register_units(units)
        for v in self.fish_vars:
            initial = Fmi3Initial.calculated if v.causality == "output" else None
            kw = dict(causality=_CAUSALITY[v.causality], variability=_VARIABILITY[v.variability],
                      description=v.description, initial=initial, getter=v.getter,
                      setter=self._guard(v.name, v.setter) if v.setter else None)
            if v.integer:
                var = Int32(v.name, start=v.start, **kw)
            else:
                var = Float64(v.name, start=v.start, unit=v.unit if v.unit not in ("", "1") else None, **kw)
            self.register_variable(var, nested=False)
        # last: the value references of the interface's variables are those of the native FMU (interface.numbered)
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))

    def _warn(self, msg: str):
        self.log(f"{self.instance_name}: {msg}", Fmi3Status.warning)

    def to_xml(self, model_options=dict()):
        return self._fix_description(super().to_xml(model_options), 3)

    def _refuse(self, msg: str):
        self.fish_status = 3
        self.log(f"{self.instance_name}: {msg}", Fmi3Status.error)

    def _stepped(self, t: float):
        self.time = t
