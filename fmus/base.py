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
- the FMI 2.0 call sequence (one `Phase`): fixed parameters only before initialization ends,
  nothing set after fmi2Terminate, doStep only between initialization and fmi2Terminate; a
  forbidden call is logged naming the variable and the phase (`CallRefused`);
- full-state fmi2GetFMUstate/fmi2SetFMUstate, serialized to a fixed binary layout that cannot
  run code (fmus/fmu_state.py); a state is validated field by field against the instance before
  anything of it changes, and arrays are restored in place (the compiled kernels point to them).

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

import enum
import math
import struct
import traceback
from typing import Callable, Dict, Iterable, List, Optional
from xml.etree.ElementTree import Element

import numpy as np

from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.fmi2slave import Fmi2Slave
from pythonfmu.variables import Boolean, Integer, Real

from fmus import fmu_state, model_description
from fmus.fmu_state import Field, FmuState, StateError, fixed_shape
from fmus.model_description import UNIT_DEFINITIONS
from fmus.pythonfmu_compat import (FMI_ENTRY_POINTS, finalize_python_first, fmi_entry, install_entry_points,
                                   reraise_from_entry)
from plant.fmu_parameters import KERNEL_SWITCH, ParameterTable


class StepFailure(Exception):
    """A failure inside doStep that the FMU reports as fmi2Discard with an error log."""


class CallRefused(Exception):
    """An FMI call the instance refuses (forbidden in its phase, or a state that does not fit):
    logged with status error first, then raised, which pythonfmu returns as fmi2Fatal (the only
    refusal it offers from Python). The instance is unchanged and stays usable (memory-safe:
    fmus/pythonfmu_compat.py, workaround 1)."""


class Phase(enum.Enum):
    """The FMI 2.0 co-simulation state of an instance (the standard's state machine, as the
    Modelica Reference-FMUs enforce it)."""
    INSTANTIATED = "instantiated"
    INITIALIZATION_MODE = "initialization mode"
    STEP_MODE = "step mode"                 # after fmi2ExitInitializationMode (slaveInitialized)
    TERMINATED = "terminated"


_TERMINATED, _STEP_MODE = Phase.TERMINATED, Phase.STEP_MODE
_PARAMETER_PHASES = (Phase.INSTANTIATED, Phase.INITIALIZATION_MODE)



class SpaceRobotSlave(Fmi2Slave):
    """Base of our FMUs. Subclasses create `self.u` (inputs) and usually `self.out`, register
    variables with `add_parameter`, `add_switch`, `add_inputs`, `add_output`, and implement
    `_build` (validate the parameters, build the pure model), `_reset_state`, `_step(t, h)`
    and, for direct feedthrough, `_compute_outputs()` (fills `self.out` from `self.u`)."""

    author = "space-robot-fmi"
    license = "MIT"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=1e-3)
    # Attributes (besides the parameters, inputs, time and phase) that make up the full FMU
    # state: name -> fmus.fmu_state.Field (a Field with shape None is a scalar; ARRAY: a float64
    # array of the attribute's current shape, restored in place).
    state_attributes: Dict[str, Field] = {}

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
        self.phase = Phase.INSTANTIATED
        self._initialized = False           # parameters accepted and the model built
        self._failed = None
        self._parameter_types: Dict[str, str] = {}     # name -> state type code
        self._state_spec_cache = None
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
        self._parameter_types[name] = "float64"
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
        if not getattr(self, KERNEL_SWITCH, False):
            return None
        lib, why = library()
        if lib is None:
            self.log(f"{self.instance_name}: {why}", Fmi2Status.warning)
        return lib

    def _set_parameter(self, name, value):
        if self.phase not in _PARAMETER_PHASES:
            self._refuse(f"{name} not set to {value!r} in {self.phase.value}: {name} is a fixed parameter, set only "
                         f"before fmi2ExitInitializationMode (FMI 2.0); it keeps {getattr(self, name)!r}")
        setattr(self, name, value)
        self._preview_valid = False     # initial unknowns follow the parameters

    def add_switch(self, name: str, start, description: str, kind: str = "integer"):
        """A fixed Integer (kind "integer") or Boolean (kind "boolean") parameter."""
        cls, cast = (Integer, int) if kind == "integer" else (Boolean, bool)
        setattr(self, name, cast(start))
        self._parameters.append(name)
        self._parameter_types[name] = "int64" if kind == "integer" else "bool"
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
            if self.phase is _TERMINATED:
                self._refuse_after_terminate("fmi2SetReal", vrs)
            if vrs == self._input_vrs:      # the whole input vector in order: what a master sends
                s = sum(values)
                if s - s == 0.0:
                    if self._nonfinite_inputs:
                        self._nonfinite_inputs.clear()
                    self._pack_inputs(self._input_bytes, 0, *values)     # into self.u, in place
                    self._outputs_dirty = True
                    return
            for vr, value in zip(vrs, values):      # refusals first: all or nothing is set
                var = self.vars[vr]
                if not isinstance(var, Real):
                    raise TypeError(f"Variable with valueReference={vr} is not of type Real!")
                if vr not in self._input_index:
                    if var.setter is None:
                        self._refuse(f"{var.name} not set to {value!r}: it is {var.causality.name} (only parameters "
                                     "and inputs can be set)")
                    if self.phase not in _PARAMETER_PHASES:
                        var.setter(value)               # refuses, naming the parameter and the phase
            for vr, value in zip(vrs, values):
                i = self._input_index.get(vr)
                if i is not None:
                    self._set_input(i, value)
                else:
                    self.vars[vr].setter(value)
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
        """The references in runs: consecutive elements of one array are read as one slice, any
        other reference by its getter (a master recording the plant's 16 states and its two
        invariants gets one slice and two getters, not 18 getters)."""
        runs = []       # [array, first, stop] or a getter
        for vr in vrs:
            var = self.vars[vr]
            if not isinstance(var, Real):
                raise TypeError(f"Variable with valueReference={vr} is not of type Real!")
            located = self._array_outputs.get(vr)
            if located is not None:
                array, i = located
                if runs and isinstance(runs[-1], list) and runs[-1][0] == array and runs[-1][2] == i:
                    runs[-1][2] = i + 1
                    continue
                runs.append([array, i, i + 1])
            else:
                runs.append(var.getter)
        if len(runs) == 1 and isinstance(runs[0], list):
            array, first, stop = runs[0]
            return lambda: getattr(self, array)[first:stop].tolist()
        parts = [(lambda a=r[0], f=r[1], s=r[2]: getattr(self, a)[f:s].tolist()) if isinstance(r, list)
                 else (lambda g=r: [float(g())]) for r in runs]
        if all(not isinstance(r, list) for r in runs):
            getters = runs
            return lambda: [float(g()) for g in getters]

        def plan():
            out = []
            for part in parts:
                out += part()
            return out
        return plan

    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            if self.phase is not _STEP_MODE:    # (Discard, not Fatal: the host stays alive)
                self.log(f"{self.instance_name}: doStep refused in {self.phase.value} at t={current_time}: fmi2DoStep "
                         "is allowed only after fmi2ExitInitializationMode and before fmi2Terminate (FMI 2.0)",
                         Fmi2Status.error)
                return False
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
    def _refuse(self, message: str):
        """Log `message` (status error) and raise CallRefused (fmi2Fatal); nothing changed."""
        self.log(f"{self.instance_name}: {message}", Fmi2Status.error)
        raise CallRefused(message)

    def _refuse_after_terminate(self, call: str, vrs):
        names = [self.vars[vr].name if vr in self.vars else f"valueReference {vr}" for vr in list(vrs)[:4]]
        self._refuse(f"{call} of {', '.join(names)}{', ...' if len(vrs) > 4 else ''} refused in terminated: after "
                     "fmi2Terminate only getters, fmi2Reset and fmi2FreeInstance are allowed (FMI 2.0)")

    def _require_phase(self, call: str, phase: Phase, after: str):
        if self.phase is not phase:
            self._refuse(f"{call} refused in {self.phase.value}: allowed only {after} (FMI 2.0)")

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._require_phase("fmi2SetupExperiment", Phase.INSTANTIATED, "after fmi2Instantiate")
        self.time = float(start_time)

    def enter_initialization_mode(self):
        self._require_phase("fmi2EnterInitializationMode", Phase.INSTANTIATED, "after fmi2Instantiate")
        self.phase = Phase.INITIALIZATION_MODE

    def terminate(self):
        # Lenient: accepted in every phase (FMI 2.0 allows it only after initialization), since
        # hosts terminate every instance when they clean up, initialized or not.
        self.phase = Phase.TERMINATED

    def exit_initialization_mode(self):
        self._require_phase("fmi2ExitInitializationMode", Phase.INITIALIZATION_MODE, "after fmi2EnterInitializationMode")
        self.phase = Phase.STEP_MODE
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
    def _state_spec(self):
        """(name -> fmus.fmu_state.Field of every field of this FMU's state, interface digest);
        fixed once the variables are registered, so computed once."""
        if self._state_spec_cache is None:
            spec = {name: Field((self._parameter_types[name],), finite=False)   # (finite: _check_state_fields)
                    for name in self._parameters}
            spec["time"] = Field(("float64",))
            spec["phase"] = Field(("str",))
            spec["_initialized"] = Field(("bool",))
            spec["_failed"] = Field(("str", "none"))
            spec["u"] = Field(("float64",), fixed_shape(self.u.shape), finite=False)   # refused where used
            for name, field in self.state_attributes.items():
                if field.shape is fmu_state.CURRENT:
                    field = Field(field.types, fixed_shape(getattr(self, name).shape), field.finite)
                spec[name] = field
            variables = [(vr, v.name, type(v).__name__, v.causality.name, getattr(v.variability, "name", ""))
                         for vr, v in sorted(self.vars.items())]
            self._state_spec_cache = (spec, fmu_state.interface_digest(type(self).__name__, variables, spec))
        return self._state_spec_cache

    def _state_value(self, name: str):
        """The value of state field `name` now (a hook: SlowController sizes its state)."""
        return getattr(self, name)

    def _resize_state_arrays(self, fields) -> None:
        """Before arrays are restored in place: give the arrays whose size follows a parameter the
        size `fields` needs (a hook: SlowController); the compiled kernels bound to them are
        dropped first, and `_build` binds them again."""

    def _get_fmu_state(self):
        spec, digest = self._state_spec()
        fields = {}
        for name in spec:
            value = self.phase.value if name == "phase" else self._state_value(name)
            fields[name] = np.array(value) if isinstance(value, np.ndarray) else value     # a copy
        return FmuState(type(self).__name__, digest, fields)

    def _set_fmu_state(self, state):
        """Restore `state` (what _get_fmu_state or _fmu_state_from_bytes returned) after checking
        every field against this instance; a state that does not fit is refused with an error
        naming the field (CallRefused: fmi2Fatal, the only refusal pythonfmu offers here), and the
        instance is left exactly as it was."""
        spec, digest = self._state_spec()
        try:
            fields = fmu_state.validate(state, type(self).__name__, digest, spec)
            self._check_state_fields(fields)
        except StateError as exc:
            self._refuse(f"fmi2SetFMUstate refused, the instance is unchanged: {exc}")
        previous = self._get_fmu_state().fields
        try:
            self._apply_state(fields)
        except Exception as exc:        # the state's parameters build no model (a crafted state)
            self._apply_state(previous)
            self._refuse(f"fmi2SetFMUstate refused, the instance is unchanged: the state's parameters are invalid: "
                         f"{self._fmu_parameter_message(exc)}")

    def _check_state_fields(self, fields) -> None:
        """What the field types alone do not say: a known phase, consistent with `_initialized`;
        finite Real parameters once initialized (before, exitInitializationMode refuses them)."""
        try:
            phase = Phase(fields["phase"])
        except ValueError:
            raise StateError(f"field phase: {fields['phase']!r}, not one of "
                             f"{', '.join(p.value for p in Phase)}") from None
        if fields["_initialized"] and phase in _PARAMETER_PHASES:
            raise StateError(f"field _initialized: true in {phase.value}")
        if fields["_initialized"]:
            for name in self._parameters:
                v = fields[name]
                if isinstance(v, float) and not math.isfinite(v):
                    raise StateError(f"field {name}: {v!r}, must be finite (initialized FMU)")

    def _apply_state(self, fields) -> None:
        spec, _ = self._state_spec()
        for name in self._parameters:
            setattr(self, name, fields[name])
        self.phase = Phase(fields["phase"])
        self._resize_state_arrays(fields)
        for name in spec:
            if name == "phase":
                continue
            if spec[name].shape is None:
                setattr(self, name, fields[name])
            else:
                getattr(self, name)[...] = fields[name]      # in place: kernels hold pointers to these arrays
        self._nonfinite_inputs = {i for i in range(len(self._inputs)) if not math.isfinite(self.u[i])}
        if self._initialized:
            self._build()       # derived objects follow the restored parameters
            self._after_restore()
            self._feedthrough = any(self._output_deps.values())
            if self._good_out is None and self._feedthrough:
                self._good_out = self.out.tolist()
        self._preview_valid = False
        self._outputs_dirty = True

    # pythonfmu calls these two on the class, where an exception could not be made memory-safe
    # (there is no instance to give the handler its references): they never raise.
    @classmethod
    def _fmu_state_to_bytes(cls, state) -> bytes:
        try:
            return fmu_state.encode(state)
        except Exception:           # not a state of ours: bytes that deserialize to a refusal
            return b""

    @classmethod
    def _fmu_state_from_bytes(cls, state: bytes):
        try:
            return fmu_state.decode(state)
        except StateError as exc:
            return FmuState.invalid(str(exc))
        except Exception as exc:
            return FmuState.invalid(f"not a readable FMU state ({type(exc).__name__}: {exc})")


# The entry points SpaceRobotSlave inherits from Fmi2Slave (get_integer, set_boolean, ...) and
# defines without inline bookkeeping; subclasses' own overrides are wrapped by __init_subclass__.
for _name in FMI_ENTRY_POINTS:
    setattr(SpaceRobotSlave, _name, fmi_entry(getattr(SpaceRobotSlave, _name)))
del _name
