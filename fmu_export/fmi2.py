"""FMI 2.0 co-simulation face of :class:`FishModel`, on pythonfmu's Fmi2Slave.

Travels inside the FMU with slave.py.  No exception may leave these methods: pythonfmu's C layer
turns any Python exception into fmi2Fatal *and frees the Python instance* (the next call then
crashes the host).  So a refused call logs an error naming the variable and the time, sets the
``fmu_status`` variable to 3 and returns normally; the next doStep returns False (fmi2Discard from
pythonfmu's binary, fmi2Error from robofish's status shim where it was compiled in).
"""
from __future__ import annotations

from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Initial, Fmi2Status
from pythonfmu.variables import Integer, Real

from . import interface
from .slave import FmiFace
from .units import base_unit


class _Real(Real):
    """pythonfmu's Real plus unit, min and max."""

    def __init__(self, name, unit="", vmin=None, vmax=None, **kw):
        super().__init__(name, **kw)
        self._extra = {"unit": unit if unit not in ("", "1") else None, "min": vmin, "max": vmax}

    def to_xml(self) -> Element:
        el = super().to_xml()
        real = el.find("Real")
        for k, v in self._extra.items():
            if v is not None:
                real.set(k, v if isinstance(v, str) else f"{v:.16g}")
        return el


_CAUSALITY = {"input": Fmi2Causality.input, "output": Fmi2Causality.output,
              "parameter": Fmi2Causality.parameter, "local": Fmi2Causality.local}
_VARIABILITY = {"continuous": Fmi2Variability.continuous, "tunable": Fmi2Variability.tunable,
                "fixed": Fmi2Variability.fixed}


class FishFmi2(FmiFace, Fmi2Slave):
    """Subclassed by the entry script, which sets CONFIG (and the class name = model identifier)."""

    CONFIG: dict = {}

    def __init__(self, **kwargs):
        Fmi2Slave.__init__(self, **kwargs)
        cfg = type(self).CONFIG
        self._describe(cfg, DefaultExperiment)
        self.version = cfg.get("version", "")
        self.register_variable(Integer("fmu_status", causality=Fmi2Causality.local, variability=Fmi2Variability.discrete,
                                       description=interface.STATUS.description,
                                       getter=self._take_status), nested=False)
        self._fish_init(self.resources, cfg)
        self._check_backend()
        for v in self.fish_vars:
            self._register(v)

    def _register(self, v):
        initial = Fmi2Initial.calculated if v.causality == "output" else None
        kw = dict(causality=_CAUSALITY[v.causality], variability=_VARIABILITY[v.variability],
                  description=v.description, initial=initial, getter=v.getter,
                  setter=self._guard(v.name, v.setter) if v.setter else None)
        if v.integer:
            var = Integer(v.name, start=v.start, **kw)
        else:
            var = _Real(v.name, unit=v.unit, vmin=v.min, vmax=v.max, start=v.start, **kw)
        self.register_variable(var, nested=False)

    def _warn(self, msg: str):
        self.log(f"{self.instance_name}: {msg}", Fmi2Status.warning, "logStatusWarning")

    def _refuse(self, msg: str):
        """Log with error status; the call then reports failure without raising (see module doc)."""
        self.fish_status = 3
        self.log(f"{self.instance_name}: {msg}", Fmi2Status.error, "logStatusError")

    # ------------------------------------------------------------------------------ FMI calls
    def to_xml(self, model_options=dict()):
        root = super().to_xml(model_options)
        defs = Element("UnitDefinitions")
        for u in self._units():
            node = SubElement(defs, "Unit", {"name": u})
            base = base_unit(u)
            if base:
                SubElement(node, "BaseUnit", base)
        where = list(root).index(root.find("CoSimulation")) + 1
        root.insert(where, defs)
        return self._fix_description(root, 2)

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.fish_setup(start_time)
