"""One base class for all our pythonfmu slaves: what pythonfmu 0.7 leaves out.

- units on every Real and the `UnitDefinitions` they need; a description on every variable;
- `ModelStructure`: `dependencies` on every output (the real direct-feedthrough lists) and
  `InitialUnknowns` with their dependencies, so that `fmpy validate` passes;
- full-state `fmi2GetFMUstate`/`fmi2SetFMUstate` and serialization by pickle (numpy arrays
  included), returning copies;
- parameter validation when initialization ends (every Real parameter finite, then the pure
  model's checks; the message names the FMU parameter), and a `do_step` that never lets an
  exception escape: a failure is logged with status error (naming the variable or parameter
  and the time) and the step returns fmi2Discard instead of killing the host with fmi2Fatal;
- non-finite inputs caught where they are used (doStep, and direct-feedthrough outputs, which
  then keep their last value instead of becoming NaN), never at fmi2SetReal;
- output getters that never raise.

pythonfmu turns any Python exception into fmi2Fatal, the only refusal it offers from Python.
A bad parameter at `fmi2ExitInitializationMode` is therefore refused by an error log naming it
(the call itself returns fmi2OK: libcosim aborts the host process on any failure of that call),
and every later doStep returns fmi2Discard with the same message (README, Robustness).
pythonfmu 0.7's exception handler also releases the C++ side's references to the instance, its
class and its log queue, which fmi2FreeInstance then releases again: every Fatal corrupted the
host's heap (a segfault at the next garbage collection or the second Fatal in a process).
Every FMI entry point is therefore wrapped (`_fmi_entry`): an exception leaving it first gives
those three objects the one reference the handler takes (see `_give_handler_references`).
"""
from __future__ import annotations

import copy
import ctypes
import functools
import math
import pickle
import re
import sys
import traceback
from typing import Callable, Dict, Iterable, List, Optional, Sequence
from xml.etree.ElementTree import Element, SubElement

import numpy as np

from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.fmi2slave import Fmi2Slave
from pythonfmu.variables import Boolean, Integer, Real
from pythonfmu.default_experiment import DefaultExperiment

# name -> exponents of SI base units (FMI 2.0 BaseUnit attributes)
UNIT_DEFINITIONS: Dict[str, Dict[str, int]] = {
    "1": {},
    "s": {"s": 1},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "1/s": {"s": -1},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "kg": {"kg": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "kg/m": {"kg": 1, "m": -1},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m.s": {"kg": 1, "m": 2, "s": -1},
    "N.m2": {"kg": 1, "m": 3, "s": -2},
    "N/m": {"kg": 1, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2},
    "kg.m2/s": {"kg": 1, "m": 2, "s": -1},
}


class StepFailure(Exception):
    """A failure inside doStep that the FMU reports as fmi2Discard with an error log."""


class _InvalidState:
    """What `_fmu_state_from_bytes` returns for bytes it cannot read (raising there could not be
    made safe: pythonfmu calls it on the class); `_set_fmu_state` refuses it."""

    def __init__(self, reason: str):
        self.reason = reason


def _give_handler_references(slave) -> None:
    """pythonfmu 0.7 (PySlaveInstance::handle_py_exception -> cleanPyObject) answers a Python
    exception with Py_XDECREF of the instance, its class and its log queue, without clearing
    the pointers; fmi2FreeInstance (the destructor) releases them again. Called just before an
    exception leaves an FMI call, this adds the one reference the handler takes, so that the
    counts stay right: the instance lives until fmi2FreeInstance, and fmi2Terminate/fmi2Reset
    after the Fatal stay harmless. (Same raw-count technique as the launcher guard in build.py.)
    Called outside pythonfmu (a pure-Python test), it only leaks these three objects."""
    for obj in (slave, type(slave), slave.log_queue):
        ctypes.c_ssize_t.from_address(id(obj)).value += 1


# Methods the C wrapper calls on the instance (PyObject_CallMethod by name).
FMI_ENTRY_POINTS = ("setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "do_step",
                    "terminate", "get_real", "get_integer", "get_boolean", "get_string", "set_real",
                    "set_integer", "set_boolean", "set_string", "_get_fmu_state", "_set_fmu_state",
                    "_get_log_queue")


def _fmi_entry(method):
    if getattr(method, "_fmi_entry", False):
        return method

    @functools.wraps(method)
    def entry(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except BaseException as exc:
            if not getattr(exc, "_handler_references_given", False):   # once, also when nested
                _give_handler_references(self)
                try:
                    exc._handler_references_given = True
                except Exception:
                    pass
            raise

    entry._fmi_entry = True
    return entry


_INDEXED_FIELD = re.compile(r"^(\w+)\[(\d+)\]=")
_PLAIN_FIELD = re.compile(r"^(\w+)=")


class SpaceRobotSlave(Fmi2Slave):
    """Base of our FMUs. Subclasses register variables with `add_parameter`, `add_input`,
    `add_output`, implement `_build` (validate parameters, build the pure model), `_reset_state`,
    `_step(t, h)` and optionally `_compute_outputs()` (direct feedthrough, on read)."""

    author = "space-robot-fmi"
    license = "MIT"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=1e-3)
    # Attributes (besides registered variables) that make up the full FMU state.
    state_attributes: Sequence[str] = ()

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        for name in FMI_ENTRY_POINTS:          # also the overrides a subclass defines
            if name in cls.__dict__:
                setattr(cls, name, _fmi_entry(cls.__dict__[name]))

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._units: Dict[str, str] = {}
        self._output_deps: Dict[str, List[str]] = {}
        self._initial_deps: Dict[str, Optional[List[str]]] = {}
        self._parameters: List[str] = []
        self._inputs: List[str] = []
        self._outputs_dirty = True
        self._preview_valid = False
        self._preview_broken = False
        self._initialized = False
        self._failed = None
        self._nonfinite_inputs = set()
        self._good_out = None           # [copy of self.out]: the last finite outputs (feedthrough FMUs)
        self.time = 0.0

    # ------------------------------------------------------------------ registration
    def _register(self, name, causality, unit, description, start=None, variability=None,
                  initial=None, getter=None, setter=None):
        if unit not in UNIT_DEFINITIONS:
            raise KeyError(f"unit {unit!r} of {name!r} is not in UNIT_DEFINITIONS")
        if not description:
            raise ValueError(f"variable {name!r} needs a description")
        var = Real(name, causality=causality, description=description, variability=variability,
                   initial=initial, getter=getter, setter=setter, start=start)
        self.register_variable(var, nested=False)
        self._units[name] = unit
        return var

    def add_parameter(self, name: str, start: float, unit: str, description: str):
        """A fixed parameter stored as attribute `name` (exact start value)."""
        setattr(self, name, float(start))
        self._parameters.append(name)
        return self._register(name, Fmi2Causality.parameter, unit, description,
                              variability=Fmi2Variability.fixed, initial=Fmi2Initial.exact,
                              getter=lambda n=name: getattr(self, n),
                              setter=lambda v, n=name: self._set_parameter(n, float(v)))

    def _set_parameter(self, name, value):
        setattr(self, name, value)
        self._preview_valid = False     # initial unknowns follow the parameters

    def add_switch(self, name: str, start, description: str, kind: str = "integer"):
        """A fixed Integer (kind "integer") or Boolean (kind "boolean") parameter."""
        cls, cast = (Integer, int) if kind == "integer" else (Boolean, bool)
        setattr(self, name, cast(start))
        self._parameters.append(name)
        var = cls(name, causality=Fmi2Causality.parameter, description=description,
                  variability=Fmi2Variability.fixed, initial=Fmi2Initial.exact,
                  getter=lambda n=name: getattr(self, n),
                  setter=lambda v, n=name, c=cast: self._set_parameter(n, c(v)), start=cast(start))
        self.register_variable(var, nested=False)
        return var

    def add_inputs(self, specs) -> List[str]:
        """Register (name, unit, description) inputs in order as self.u[0..]; their names."""
        for k, (name, unit, description) in enumerate(specs):
            self.add_input(name, unit, description, index=k)
        return [name for name, _, _ in specs]

    def add_input(self, name: str, unit: str, description: str, index: int, start: float = 0.0):
        """A continuous input stored in `self.u[index]` (a numpy array the subclass creates);
        setting it marks the direct-feedthrough outputs stale."""
        self._inputs.append(name)
        self.u[index] = start

        def set_and_mark(v, i=index):
            self.u[i] = v
            self._outputs_dirty = True
            if v - v != 0.0:            # NaN or +-inf: noted here, refused where it is used
                self._nonfinite_inputs.add(i)
            elif self._nonfinite_inputs:
                self._nonfinite_inputs.discard(i)

        return self._register(name, Fmi2Causality.input, unit, description, start=float(start),
                              variability=Fmi2Variability.continuous,
                              getter=lambda i=index: self.u[i], setter=set_and_mark)

    def add_output(self, name: str, unit: str, description: str, getter: Callable,
                   depends_on: Iterable[str] = (), initial_depends_on: Optional[Iterable[str]] = None):
        """A continuous output. `depends_on`: the inputs it depends on directly (its ModelStructure
        dependencies; empty for states). `initial_depends_on`: the knowns (inputs, exact
        parameters) it depends on at initialization; None means all parameters and its inputs."""
        self._output_deps[name] = list(depends_on)
        self._initial_deps[name] = None if initial_depends_on is None else list(initial_depends_on)
        def read(g=getter, n=name):
            self._refresh_outputs()
            if not self._initialized and self._preview_broken:
                # parameters invalid (warned once, rejected at exit init): the start value
                # where there is one, NaN only for the outputs that need the model (energy)
                try:
                    return g()
                except Exception:
                    return math.nan
            try:
                return g()
            except Exception as exc:    # an output is not computable now: say so, never Fatal
                self.log(f"{self.instance_name}: output {n} not computable at t={self.time}: "
                         f"{type(exc).__name__}: {exc}", Fmi2Status.error)
                return math.nan
        return self._register(name, Fmi2Causality.output, unit, description,
                              variability=Fmi2Variability.continuous, initial=Fmi2Initial.calculated,
                              getter=read)

    # ------------------------------------------------------------------ model description
    def to_xml(self, model_options: Dict[str, str] = dict()) -> Element:
        root = super().to_xml(model_options)
        index = {v.name: i + 1 for i, v in enumerate(self.vars.values())}
        # UnitDefinitions go right after CoSimulation (FMI 2.0 schema order).
        units = Element("UnitDefinitions")
        for name in sorted(set(self._units.values())):
            unit = SubElement(units, "Unit", {"name": name})
            if UNIT_DEFINITIONS[name]:
                SubElement(unit, "BaseUnit", {k: str(v) for k, v in UNIT_DEFINITIONS[name].items()})
        position = list(root).index(root.find("CoSimulation")) + 1
        root.insert(position, units)
        by_name = {v.name: v for v in self.vars.values()}
        for sv in root.find("ModelVariables"):
            real = sv.find("Real")
            if real is not None:
                real.set("unit", self._units[sv.get("name")])
                if real.get("start") is not None:
                    # pythonfmu writes %.16g, which does not round-trip a double (pi/2 came back
                    # 4e-16 off); repr does.
                    real.set("start", repr(float(by_name[sv.get("name")].getter())))
        structure = root.find("ModelStructure")
        for child in list(structure):
            structure.remove(child)
        outputs = SubElement(structure, "Outputs")
        initial = SubElement(structure, "InitialUnknowns")
        for name, deps in self._output_deps.items():
            SubElement(outputs, "Unknown", {"index": str(index[name]),
                                            "dependencies": " ".join(str(index[d]) for d in deps)})
        for name in self._output_deps:           # InitialUnknowns are listed in index order
            deps = self._initial_deps[name]
            if deps is None:
                deps = self._output_deps[name] + self._parameters
            SubElement(initial, "Unknown", {"index": str(index[name]),
                                            "dependencies": " ".join(str(index[d]) for d in sorted(deps, key=index.get))})
        return root

    # ------------------------------------------------------------------ lifecycle
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.time = float(start_time)

    def exit_initialization_mode(self):
        try:
            self._check_parameters_finite()
            self._build()
            self._reset_state()
        except Exception as exc:  # parameter errors name the FMU parameter
            why = self._fmu_parameter_message(str(exc))
            if not isinstance(exc, ValueError):
                why = f"{type(exc).__name__}: {why}"
            # Refused by an error log, not by an exception: pythonfmu would turn it into
            # fmi2Fatal, and libcosim does not survive any failure of this call (the exception
            # leaves its thread pool: std::terminate). Every doStep then returns fmi2Discard
            # with this message; outputs stay at their start values (no NaN into other FMUs).
            self._failed = f"initialization rejected: {why}"
            self.log(f"{self.instance_name}: {self._failed}", Fmi2Status.error)
            return
        self._initialized = True
        self._failed = None
        self._outputs_dirty = True
        self._feedthrough = any(self._output_deps.values())
        out = getattr(self, "out", None)
        self._good_out = [out.copy()] if isinstance(out, np.ndarray) and self._feedthrough else None

    # FMU parameter names of the pure models' indexed fields: {field: [name of index 0, ...]}
    def _field_aliases(self) -> Dict[str, Sequence[str]]:
        return {}

    def _check_parameters_finite(self):
        for name in self._parameters:
            v = getattr(self, name)
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"{name}={v!r}: must be finite")

    def _fmu_parameter_message(self, message: str) -> str:
        """'lengths[0]=-1.0: must be > 0' -> 'l1=-1.0: must be > 0' (the FMU's parameter)."""
        aliases = self._field_aliases()
        m = _INDEXED_FIELD.match(message)
        if m and m.group(1) in aliases and int(m.group(2)) < len(aliases[m.group(1)]):
            return f"{aliases[m.group(1)][int(m.group(2))]}={message[m.end():]}"
        m = _PLAIN_FIELD.match(message)
        if m and m.group(1) in aliases and len(aliases[m.group(1)]) == 1:
            return f"{aliases[m.group(1)][0]}={message[m.end():]}"
        return message

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._failed is not None:
            what = "refused" if not self._initialized else "after an earlier failure"
            self.log(f"{self.instance_name}: doStep {what} ({self._failed})", Fmi2Status.error)
            return False
        try:
            if not (step_size > 0.0 and math.isfinite(step_size)):
                raise StepFailure(f"communication step size {step_size!r} at t={current_time}: must be > 0 and finite")
            self._check_inputs(current_time)
            self._step(current_time, step_size)
            self.time = current_time + step_size
            self._outputs_dirty = True
            return True
        except StepFailure as exc:
            self._failed = str(exc)
        except Exception as exc:  # an unexpected bug: keep the host alive, say where
            self._failed = f"{type(exc).__name__}: {exc} at t={current_time}"
            self.log(traceback.format_exc(), Fmi2Status.error)
        self.log(f"{self.instance_name}: {self._failed}", Fmi2Status.error)
        return False

    def _input_summary(self, limit: int = 6) -> str:
        items = [f"{n}={self.u[i]:.3g}" for i, n in enumerate(self._inputs)]
        return ", ".join(items[:limit]) + (", ..." if len(items) > limit else "")

    def _check_inputs(self, t: float):
        if self._nonfinite_inputs and not np.isfinite(self.u).all():
            bad = [f"{n}={float(self.u[i])!r}" for i, n in enumerate(self._inputs) if not np.isfinite(self.u[i])]
            raise StepFailure(f"input {', '.join(bad)} at t={t}: inputs must be finite")

    def _vr(self, name: str) -> int:
        if not hasattr(self, "_vr_cache"):
            self._vr_cache = {v.name: vr for vr, v in self.vars.items()}
        return self._vr_cache[name]

    def _refresh_outputs(self):
        """Direct feedthrough, computed on read: after inputs are set, the outputs are those of
        these inputs. Before initialization ends (initial unknowns), from the current parameters."""
        if not self._initialized:
            if not self._preview_valid:     # once per parameter change (a master may iterate)
                self._preview_valid, self._preview_broken = True, False
                try:
                    self._build()
                    self._reset_state()
                except Exception as exc:    # reported again, as an error, when initialization ends
                    self._preview_broken = True
                    self.log(f"{self.instance_name}: outputs not computable yet: "
                             f"{self._fmu_parameter_message(str(exc))}", Fmi2Status.warning)
                    try:
                        self._reset_state()     # states from their start values if these are valid
                    except Exception:
                        pass
                self._outputs_dirty = True
            if self._outputs_dirty and not self._preview_broken:
                self._outputs_dirty = False
                if self._nonfinite_inputs:
                    return          # outputs keep their values; the first doStep reports the input
                try:
                    self._compute_outputs()
                except Exception as exc:
                    self.log(f"{self.instance_name}: outputs not computable yet: {exc}", Fmi2Status.warning)
        elif self._outputs_dirty and self._failed is None:
            try:
                if self._feedthrough:   # inputs used here (states, e.g. the plant's, use them in doStep only)
                    self._check_inputs(self.time)     # outputs keep their last value, never NaN
                self._compute_outputs()
                if self._good_out is not None:
                    out = self.out
                    total = out.sum()
                    if total - total != 0.0 and not np.isfinite(out).all():    # (a sum may overflow)
                        bad = int(np.argmax(~np.isfinite(out)))
                        value = out[bad]
                        out[:] = self._good_out[0]
                        raise StepFailure(f"output {list(self._output_deps)[bad]}={float(value)!r} at t={self.time}: not "
                                          f"finite (inputs {self._input_summary()}); outputs kept at their last values")
                    self._good_out[0][:] = out
            except StepFailure as exc:
                self._failed = str(exc)
                self.log(f"{self.instance_name}: {self._failed}", Fmi2Status.error)
            except Exception as exc:   # keep the host alive: logged, and the next doStep fails
                self._failed = f"computing outputs at t={self.time}: {type(exc).__name__}: {exc}"
                self.log(f"{self.instance_name}: {self._failed}", Fmi2Status.error)
            self._outputs_dirty = False

    # hooks
    def _build(self):
        """Validate the parameters (raise naming the bad one) and build the pure model."""
        raise NotImplementedError

    def _reset_state(self):
        """Set the internal state to its initial value from the parameters."""
        raise NotImplementedError

    def _step(self, t: float, h: float):
        raise NotImplementedError

    def _compute_outputs(self):
        pass

    def _after_restore(self):
        """Called after an FMU state was restored and the model rebuilt."""

    # ------------------------------------------------------------------ FMU state
    def _get_fmu_state(self):
        state = {name: getattr(self, name) for name in self._parameters}
        for name in tuple(self.state_attributes) + ("time", "_failed", "_initialized", "u"):
            state[name] = getattr(self, name, None)
        return copy.deepcopy(state)

    def _set_fmu_state(self, state):
        if isinstance(state, _InvalidState):
            self.log(f"{self.instance_name}: fmi2SetFMUstate: {state.reason}", Fmi2Status.error)
            raise ValueError(state.reason)
        for name, value in copy.deepcopy(state).items():
            setattr(self, name, value)
        self._nonfinite_inputs = {i for i in range(len(self._inputs)) if not math.isfinite(self.u[i])}
        self._feedthrough = any(self._output_deps.values())
        if self._initialized and self._good_out is None:
            out = getattr(self, "out", None)
            self._good_out = [out.copy()] if isinstance(out, np.ndarray) and self._feedthrough else None
        if self._initialized:
            self._build()       # derived objects follow the restored parameters
            self._after_restore()
        self._outputs_dirty = True

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(state: bytes):
        try:
            value = pickle.loads(state)
        except Exception as exc:
            return _InvalidState(f"not a serialized FMU state of this FMU ({type(exc).__name__}: {exc})")
        if not isinstance(value, dict):
            return _InvalidState(f"not a serialized FMU state of this FMU (a {type(value).__name__})")
        return value


# The entry points SpaceRobotSlave defines or inherits from Fmi2Slave (get_real, set_real, ...);
# subclasses' own overrides are wrapped by __init_subclass__.
for _name in FMI_ENTRY_POINTS:
    setattr(SpaceRobotSlave, _name, _fmi_entry(getattr(SpaceRobotSlave, _name)))
del _name
