"""The base class of our FMUs: lifecycle, refusal of bad input, and lean FMI glue.

What every FMU gets from it:
- registration of parameters, inputs (one numpy vector `self.u`) and outputs (elements of a
  numpy array, or a getter), with units and the real direct-feedthrough dependencies
  (written into the model description by fmus/model_description.py);
- parameter validation when initialization ends (every Real parameter finite, then the pure
  model's checks; the message names the FMU parameter), refused by an error log and
  fmi2Discard on every later doStep, never by an exception (see below);
- a `do_step` that never lets an exception escape: a failure is logged with status error
  (naming the variable or parameter and the time) and the step returns fmi2Discard;
- non-finite inputs caught where they are used (doStep, and direct-feedthrough outputs, which
  then keep their last finite values instead of becoming NaN), never at fmi2SetReal, where an
  exception would be fmi2Fatal and a host may still overwrite the value;
- full-state fmi2GetFMUstate/fmi2SetFMUstate, serialized by pickle, returning copies.

The FMI glue is batched: `set_real` of the whole input vector (what a master sends every
step) is one list assignment into `self.u` plus a non-finite test on the sum, and `get_real`
computes the direct-feedthrough outputs once and returns a slice of one array as a list; the
plan for a value-reference list is built once and cached. pythonfmu's C wrapper converts every
call's lists itself (1-2.5 us per call, the floor our benchmark measures); the glue adds a few
tenths of a microsecond to that.

pythonfmu turns any Python exception into fmi2Fatal, the only refusal it offers from Python,
and its exception handler mishandles references (fmus/pythonfmu_compat.py). So bad parameters
are refused by an error log naming them (fmi2ExitInitializationMode itself returns fmi2OK:
libcosim aborts the host process on any failure of that call), and every entry point hands
the handler its references before an exception can leave it.
"""
from __future__ import annotations

import copy
import math
import pickle
import struct
import traceback
from typing import Callable, Dict, Iterable, List, Optional, Sequence
from xml.etree.ElementTree import Element

import numpy as np

from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.fmi2slave import Fmi2Slave
from pythonfmu.variables import Boolean, Integer, Real

from fmus import model_description
from fmus.model_description import UNIT_DEFINITIONS
from fmus.pythonfmu_compat import (FMI_ENTRY_POINTS, finalize_python_first, fmi_entry, install_entry_points,
                                   reraise_from_entry)
from plant.fmu_parameters import ParameterTable


class StepFailure(Exception):
    """A failure inside doStep that the FMU reports as fmi2Discard with an error log."""


class _InvalidState:
    """What `_fmu_state_from_bytes` returns for bytes it cannot read (raising there could not be
    made safe: pythonfmu calls it on the class); `_set_fmu_state` refuses it."""

    def __init__(self, reason: str):
        self.reason = reason



class SpaceRobotSlave(Fmi2Slave):
    """Base of our FMUs. Subclasses create `self.u` (inputs) and usually `self.out`, register
    variables with `add_parameter`, `add_switch`, `add_inputs`, `add_output`, and implement
    `_build` (validate the parameters, build the pure model), `_reset_state`, `_step(t, h)`
    and, for direct feedthrough, `_compute_outputs()` (fills `self.out` from `self.u`)."""

    author = "space-robot-fmi"
    license = "MIT"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=1e-3)
    # Attributes (besides registered variables) that make up the full FMU state.
    state_attributes: Sequence[str] = ()

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        install_entry_points(cls)           # also the overrides a subclass defines

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # every module this FMU needs is imported by now: exit() must finalize Python before
        # their C++ statics (fmus/pythonfmu_compat.py, workaround 3)
        finalize_python_first(self.resources, type(self).__name__)
        self._units: Dict[str, str] = {}
        self._output_deps: Dict[str, List[str]] = {}
        self._initial_deps: Dict[str, Optional[List[str]]] = {}
        self._parameters: List[str] = []
        self._table = ParameterTable([])
        self._inputs: List[str] = []
        self._input_vrs: List[int] = []
        self._input_index: Dict[int, int] = {}
        self._array_outputs: Dict[int, tuple] = {}      # vr -> (array attribute, index)
        self._get_plans: Dict[tuple, Callable] = {}
        self._get_last = (None, None)
        self._outputs_dirty = True
        self._preview_valid = False
        self._preview_broken = False
        self._initialized = False
        self._failed = None
        self._feedthrough = False
        self._nonfinite_inputs = set()
        self._good_out = None           # the last finite outputs (a list; feedthrough FMUs)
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
        """A fixed Real parameter stored as attribute `name` (exact start value)."""
        setattr(self, name, float(start))
        self._parameters.append(name)
        return self._register(name, Fmi2Causality.parameter, unit, description,
                              variability=Fmi2Variability.fixed, initial=Fmi2Initial.exact,
                              getter=lambda n=name: getattr(self, n),
                              setter=lambda v, n=name: self._set_parameter(n, float(v)))

    def register_table(self, table: ParameterTable):
        """Register every entry of a parameter table (plant/fmu_parameters.py) as a parameter:
        name, unit, description and start value come from the table."""
        for e in table:
            if e.kind == "real":
                self.add_parameter(e.name, e.start, e.unit, e.description)
            else:
                self.add_switch(e.name, e.start, e.description, kind=e.kind)
        self._table = self._table + table

    def parameter_values(self) -> Dict[str, object]:
        """{FMU parameter: current value} of the registered table."""
        return {name: getattr(self, name) for name in self._table.names}

    def parameter_fields(self) -> Dict[str, object]:
        """The models' keyword arguments from the current values (ParameterTable.fields)."""
        return self._table.fields(self.parameter_values())

    def compiled_library(self, library):
        """The compiled kernel library when the FMU's `compiled_kernels` is true and `library()`
        (plant/native.py) finds one for this platform; None, with a warning saying why when it
        was asked for, otherwise (the numpy path)."""
        if not getattr(self, "compiled_kernels", False):
            return None
        lib, why = library()
        if lib is None:
            self.log(f"{self.instance_name}: {why}", Fmi2Status.warning)
        return lib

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
        """Register (name, unit, description) continuous inputs as self.u[0..], in order (the
        subclass creates `self.u`, a float64 vector it never rebinds); returns their names."""
        for name, unit, description in specs:
            index = len(self._inputs)
            self._inputs.append(name)
            self.u[index] = 0.0
            var = self._register(name, Fmi2Causality.input, unit, description, start=0.0,
                                 variability=Fmi2Variability.continuous,
                                 getter=lambda i=index: self.u[i], setter=lambda v, i=index: self._set_input(i, v))
            self._input_vrs.append(var.value_reference)
            self._input_index[var.value_reference] = index
        # set_real's fast path writes the whole vector with one struct.pack_into (half the
        # time of a numpy assignment from a list)
        self._pack_inputs = struct.Struct(f"={len(self._inputs)}d").pack_into
        self._input_bytes = memoryview(self.u).cast("B")
        return [name for name, _, _ in specs]

    def _set_input(self, i: int, v: float):
        self.u[i] = v
        self._outputs_dirty = True
        if v - v != 0.0:            # NaN or +-inf: noted here, refused where it is used
            self._nonfinite_inputs.add(i)
        elif self._nonfinite_inputs:
            self._nonfinite_inputs.discard(i)

    def add_output(self, name: str, unit: str, description: str, array: Optional[str] = None, index: int = 0,
                   getter: Optional[Callable] = None, depends_on: Iterable[str] = (),
                   initial_depends_on: Optional[Iterable[str]] = None):
        """A continuous output: element `index` of the numpy array attribute `array` (the fast
        path: read as one slice), or the value of `getter()`. `depends_on`: the inputs it
        depends on directly (its ModelStructure dependencies; empty for states).
        `initial_depends_on`: the knowns (inputs, exact parameters) it depends on at
        initialization; None means all parameters and its inputs."""
        self._output_deps[name] = list(depends_on)
        self._initial_deps[name] = None if initial_depends_on is None else list(initial_depends_on)
        if array is not None:
            getter = lambda a=array, i=index: getattr(self, a)[i]

        def read(g=getter, n=name):
            try:
                return g()
            except Exception as exc:    # an output is not computable now: say so, never Fatal
                if self._initialized or not self._preview_broken:
                    self.log(f"{self.instance_name}: output {n} not computable at t={self.time}: "
                             f"{type(exc).__name__}: {exc}", Fmi2Status.error)
                return math.nan         # (parameters invalid: only outputs that need the model)

        var = self._register(name, Fmi2Causality.output, unit, description, variability=Fmi2Variability.continuous,
                             initial=Fmi2Initial.calculated, getter=read)
        if array is not None:
            self._array_outputs[var.value_reference] = (array, index)
        return var

    # ------------------------------------------------------------------ model description
    def to_xml(self, model_options: Dict[str, str] = dict()) -> Element:
        root = super().to_xml(model_options)
        variables = list(self.vars.values())
        starts = {v.name: v.getter() for v in variables if isinstance(v, Real) and v.start is not None}
        return model_description.patch(root, variables, self._units, starts, self._output_deps,
                                       self._initial_deps, self._parameters)

    # ------------------------------------------------------------------ the hot path
    def get_real(self, vrs):
        try:
            if self._outputs_dirty or not self._initialized:
                self._refresh_outputs()
            last, plan = self._get_last
            if vrs != last:
                plan = self._get_plan(vrs)
            return plan()
        except BaseException as exc:
            reraise_from_entry(self, exc)
            raise

    get_real._fmi_entry = True

    def set_real(self, vrs, values):
        try:
            if vrs == self._input_vrs:      # the whole input vector in order: what a master sends
                s = sum(values)
                if s - s == 0.0:
                    if self._nonfinite_inputs:
                        self._nonfinite_inputs.clear()
                    self._pack_inputs(self._input_bytes, 0, *values)     # into self.u, in place
                    self._outputs_dirty = True
                    return
            for vr, value in zip(vrs, values):
                var = self.vars[vr]
                if not isinstance(var, Real):
                    raise TypeError(f"Variable with valueReference={vr} is not of type Real!")
                i = self._input_index.get(vr)
                if i is not None:
                    self._set_input(i, value)
                else:
                    var.setter(value)
        except BaseException as exc:
            reraise_from_entry(self, exc)
            raise

    set_real._fmi_entry = True

    def _get_plan(self, vrs) -> Callable:
        key = tuple(vrs)
        plan = self._get_plans.get(key)
        if plan is None:
            plan = self._get_plans[key] = self._make_get_plan(key)
        self._get_last = (list(vrs), plan)
        return plan

    def _make_get_plan(self, vrs: tuple) -> Callable:
        """One slice of one array when the references are consecutive elements of it, else one
        getter per reference."""
        getters = []
        for vr in vrs:
            var = self.vars[vr]
            if not isinstance(var, Real):
                raise TypeError(f"Variable with valueReference={vr} is not of type Real!")
            getters.append(var.getter)
        located = [self._array_outputs.get(vr) for vr in vrs]
        if vrs and all(located) and len({a for a, _ in located}) == 1:
            array, first = located[0]
            if [i for _, i in located] == list(range(first, first + len(vrs))):
                stop = first + len(vrs)
                return lambda: getattr(self, array)[first:stop].tolist()
        return lambda: [float(g()) for g in getters]

    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            if self._failed is not None:
                what = "refused" if not self._initialized else "after an earlier failure"
                self.log(f"{self.instance_name}: doStep {what} ({self._failed})", Fmi2Status.error)
                return False
            try:
                if not (0.0 < step_size < math.inf):
                    raise StepFailure(f"communication step size {step_size!r} at t={current_time}: "
                                      "must be > 0 and finite")
                if self._nonfinite_inputs:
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
        except BaseException as exc:
            reraise_from_entry(self, exc)
            raise

    do_step._fmi_entry = True

    # ------------------------------------------------------------------ lifecycle
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.time = float(start_time)

    def exit_initialization_mode(self):
        try:
            self._check_parameters_finite()
            self._build()
            self._reset_state()
        except Exception as exc:  # parameter errors name the FMU parameter
            why = self._fmu_parameter_message(exc)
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
        self._after_initialization()

    def _after_initialization(self):
        self._outputs_dirty = True
        self._feedthrough = any(self._output_deps.values())
        out = getattr(self, "out", None)
        self._good_out = out.tolist() if isinstance(out, np.ndarray) and self._feedthrough else None

    def _check_parameters_finite(self):
        for name in self._parameters:
            v = getattr(self, name)
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"{name}={v!r}: must be finite")

    def _fmu_parameter_message(self, exc: Exception) -> str:
        """The error with the model's field replaced by the FMU parameter it comes from
        ('plant.lengths[0]=-1.0: must be > 0' -> 'l1=-1.0: must be > 0')."""
        return self._table.fmu_message(exc)

    def _input_summary(self, limit: int = 6) -> str:
        items = [f"{n}={self.u[i]:.3g}" for i, n in enumerate(self._inputs)]
        return ", ".join(items[:limit]) + (", ..." if len(items) > limit else "")

    def _check_inputs(self, t: float):
        if self._nonfinite_inputs and not np.isfinite(self.u).all():
            bad = [f"{n}={float(self.u[i])!r}" for i, n in enumerate(self._inputs) if not np.isfinite(self.u[i])]
            raise StepFailure(f"input {', '.join(bad)} at t={t}: inputs must be finite")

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
                             f"{self._fmu_parameter_message(exc)}", Fmi2Status.warning)
                    try:
                        self._reset_state()     # states from their start values if these are valid
                    except Exception as exc2:
                        self.log(f"{self.instance_name}: start values not usable either: {exc2}",
                                 Fmi2Status.warning)
                self._outputs_dirty = True
            if self._outputs_dirty and not self._preview_broken:
                self._outputs_dirty = False
                if self._nonfinite_inputs:
                    return          # outputs keep their values; the first doStep reports the input
                try:
                    self._compute_outputs()
                except Exception as exc:
                    self.log(f"{self.instance_name}: outputs not computable yet: {exc}", Fmi2Status.warning)
            return
        self._outputs_dirty = False
        if self._failed is not None or not self._feedthrough:
            return                  # states are outputs (the plant): nothing to compute on read
        try:
            if self._nonfinite_inputs:
                self._check_inputs(self.time)     # outputs keep their last value, never NaN
            self._compute_outputs()
            values = self.out.tolist()
            total = sum(values)
            if total - total != 0.0 and not all(map(math.isfinite, values)):    # (a sum may overflow)
                bad = next(i for i, v in enumerate(values) if not math.isfinite(v))
                self.out[:] = self._good_out
                raise StepFailure(f"output {list(self._output_deps)[bad]}={values[bad]!r} at t={self.time}: not "
                                  f"finite (inputs {self._input_summary()}); outputs kept at their last values")
            self._good_out = values
        except StepFailure as exc:
            self._failed = str(exc)
            self.log(f"{self.instance_name}: {self._failed}", Fmi2Status.error)
        except Exception as exc:   # keep the host alive: logged, and the next doStep fails
            self._failed = f"computing outputs at t={self.time}: {type(exc).__name__}: {exc}"
            self.log(f"{self.instance_name}: {self._failed}", Fmi2Status.error)

    # hooks
    def _build(self):
        """Validate the parameters (raise naming the bad one) and build the pure model."""
        raise NotImplementedError

    def _reset_state(self):
        """Set the internal state to its initial value from the parameters (in place: the
        compiled kernels hold pointers to the state arrays)."""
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
            current = getattr(self, name, None)
            if (isinstance(current, np.ndarray) and isinstance(value, np.ndarray)
                    and current.shape == value.shape and current.dtype == value.dtype):
                current[...] = value        # in place: kernels hold pointers to these arrays
            else:
                setattr(self, name, value)
        self._nonfinite_inputs = {i for i in range(len(self._inputs)) if not math.isfinite(self.u[i])}
        if self._initialized:
            self._build()       # derived objects follow the restored parameters
            self._after_restore()
            self._feedthrough = any(self._output_deps.values())
            if self._good_out is None and self._feedthrough:
                self._good_out = self.out.tolist()
        self._preview_valid = False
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


# The entry points SpaceRobotSlave inherits from Fmi2Slave (get_integer, set_boolean, ...) and
# defines without inline bookkeeping; subclasses' own overrides are wrapped by __init_subclass__.
for _name in FMI_ENTRY_POINTS:
    setattr(SpaceRobotSlave, _name, fmi_entry(getattr(SpaceRobotSlave, _name)))
del _name
