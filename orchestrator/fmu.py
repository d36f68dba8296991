"""The one FMU driver: one FMI 2.0 or FMI 3.0 co-simulation FMU instance through fmpy's FMU2Slave
or FMU3Slave.

Every caller drives FMUs through `Fmu`: the master (orchestrator/master.py), the validation
(orchestrator/validation/run.py), the tests (tests/fmu_runner.py) and benchmarks/bench.py.

    Fmu(path, name)             the model description, the unzipped FMU, the binary loaded
      .instantiate()            fmi2Instantiate with our logger, debug logging for the status
                                categories (pythonfmu forwards no message otherwise), and the
                                raw ctypes functions fmi2SetReal/GetReal/DoStep with the
                                component, for a caller's hot loop (`vr_array`, `double_pointer`
                                make its preallocated arguments)
      .initialize(parameters)   setupExperiment, enterInitializationMode, `set_parameters`,
                                exitInitializationMode (or the three steps one by one)
      .set_parameters(values)   any variables by name, each with the setter of its type in the
                                model description (fmpy.simulation.apply_start_values)
      .set / .get               Real values by name
      .free()                   fmi2Terminate (not after Fatal), fmi2FreeInstance, unzip removed
    Fmu.messages                what the FMU logged, (status, text); `errors`, `warnings`

FMI 3.0 (the native FMUs of build/fmus/fmi3): the same calls. What differs is kept here:
`fmi` ("2.0", "3.0"), `call(name)` the standard's function name for messages ("fmi3DoStep"),
`getter`/`setter` by the model description's type (Real / Float64, Integer / Int32, Boolean),
`get_state`/`set_state`/`free_state`, and the raw hot-loop functions `raw_set_real`,
`raw_get_real`, `raw_do_step` with the FMI 2.0 arguments (component, vr, n, double*) and
(component, t, h, noSetFMUStatePriorToCurrentPoint) for both standards (for FMI 2.0 the ctypes
functions themselves, also as fmi2SetReal, fmi2GetReal, fmi2DoStep).
"""
from __future__ import annotations

import ctypes
import shutil
import sys
import zipfile
from pathlib import Path
from typing import Iterable, List, Mapping, Optional, Sequence, Tuple

import numpy as np
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.fmi3 import FMU3Slave, fmi3Boolean, fmi3Float64
from fmpy.simulation import apply_start_values

__all__ = ["STATUS", "Fmu", "read_fmu", "vr_array", "double_pointer"]

STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}
FMI_VERSIONS = ("2.0", "3.0")
# the fmpy getter/setter suffix of each model-description type (FMI 2.0 and FMI 3.0 names)
_ACCESSOR = {"2.0": {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean",
                     "String": "String"},
             "3.0": {"Float64": "Float64", "Int32": "Int32", "Enumeration": "Int64", "Boolean": "Boolean",
                     "String": "String"}}


def read_fmu(path) -> object:
    """fmpy's model description of an FMI 2.0 or 3.0 co-simulation FMU.

    Parameters
    ----------
    path : str or Path
        The .fmu file.

    Returns
    -------
    fmpy.model_description.ModelDescription
        Its model description.

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        Not an FMU, or not an FMI 2.0 or 3.0 co-simulation FMU (naming the file).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such FMU file")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"{path}: not an FMU (not a zip archive)")
    try:
        md = read_model_description(str(path))
    except Exception as exc:
        raise ValueError(f"{path}: not an FMU ({type(exc).__name__}: {exc})") from None
    if md.fmiVersion not in FMI_VERSIONS or md.coSimulation is None:
        raise ValueError(f"{path}: an FMI {md.fmiVersion} FMU without co-simulation: "
                         "only FMI 2.0 and 3.0 co-simulation FMUs can be validated")
    return md


def vr_array(vrs: Sequence[int]):
    """Value references as the fmi2ValueReference array the raw functions take (never empty)."""
    return (ctypes.c_uint * max(1, len(vrs)))(*vrs)


def double_pointer(array: np.ndarray, offset: int = 0):
    """A double* to array[offset] (a float64 array that outlives the pointer)."""
    return ctypes.cast(array.ctypes.data + 8 * offset, ctypes.POINTER(ctypes.c_double))


class Fmu:
    """One instance of the FMU at `path` on fmpy's FMU2Slave (FMI 2.0) or FMU3Slave (FMI 3.0), the
    FMU driver of the master, the validation, the tests and the benchmark.

    Parameters
    ----------
    path : str or Path
        The .fmu file.
    name : str
        The instance name.
    md : ModelDescription, optional
        Its model description when already read (`read_fmu`).
    unzip : str, optional
        An extracted copy shared between instances (then not removed by `free`).
    echo : bool
        Print warnings and errors to stderr as they come.
    keep : int, optional
        How many log messages to keep in `messages` (None: all).
    """

    def __init__(self, path, name: str = "instance", md=None, unzip=None, echo: bool = False,
                 keep: Optional[int] = None):
        self.name, self.path = name, str(path)
        self.md = read_model_description(self.path) if md is None else md
        variables = self.md.modelVariables
        self.vars = {v.name: v for v in variables}
        self.vr = {v.name: v.valueReference for v in variables}
        self.type = {v.name: v.type for v in variables}
        self.inputs = [v.name for v in variables if v.causality == "input"]
        self.outputs = [v.name for v in variables if v.causality == "output"]
        self.feedthrough = any(u.dependencies for u in self.md.outputs)
        self.fmi = self.md.fmiVersion
        if self.fmi not in FMI_VERSIONS:
            raise ValueError(f"{path}: an FMI {self.fmi} FMU: only FMI 2.0 and 3.0 co-simulation FMUs can be driven")
        self.messages: List[Tuple[int, str]] = []
        self.n_errors = 0
        self.echo, self.keep = echo, keep
        self.instantiated = False
        self.fatal = False              # after fmi2Fatal only fmi2FreeInstance is allowed
        self.own_unzip = unzip is None
        self.unzip = extract(self.path) if unzip is None else unzip
        try:
            slave = FMU2Slave if self.fmi == "2.0" else FMU3Slave
            self.slave = slave(guid=self.md.guid, unzipDirectory=self.unzip,
                               modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        except BaseException:
            self._remove_unzip()
            raise
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._callbacks = callbacks

    # ------------------------------------------------------------------ logging
    def _log3(self, env, status, category, message):
        """FMI 3.0's logger (no instance name: our FMUs' messages start with it)."""
        self._log(env, None, status, category, message)

    def _log(self, env, instance, status, category, message):
        text = message.decode(errors="replace") if message else ""
        self.messages.append((status, text))
        if self.keep is not None and len(self.messages) > self.keep:
            del self.messages[0]
        if status >= 2:
            self.n_errors += 1
        if status >= 1 and self.echo:
            who = instance.decode(errors="replace") if instance else self.name
            print(f"[{STATUS.get(status, status)}] {who}: {text}", file=sys.stderr)

    def errors(self) -> List[str]:
        """The messages logged with status Discard, Error or Fatal."""
        return [text for status, text in self.messages if status >= 2]

    def warnings(self) -> List[str]:
        return [text for status, text in self.messages if status == 1]

    def last_error(self) -> str:
        """The last line of the last error message ("" if none)."""
        for status, text in reversed(self.messages):
            if status >= 2:
                return text.strip().splitlines()[-1] if text.strip() else text
        return ""

    # ------------------------------------------------------------------ life cycle
    def call(self, name: str) -> str:
        """The standard's name of an FMI function (given in FMI 2.0 terms), for messages:
        call("DoStep") -> "fmi2DoStep" / "fmi3DoStep", call("GetReal") -> "fmi3GetFloat64"."""
        if self.fmi == "2.0":
            return "fmi2" + name
        return "fmi3" + name.replace("Real", "Float64").replace("Integer", "Int32").replace("FMUstate", "FMUState")

    def getter(self, type_: str):
        """fmpy's getter of the model-description type `type_` (getReal, getFloat64, ...)."""
        return getattr(self.slave, "get" + _ACCESSOR[self.fmi][type_])

    def setter(self, type_: str):
        return getattr(self.slave, "set" + _ACCESSOR[self.fmi][type_])

    def get_state(self):
        """A new FMU state of the instance (fmi2GetFMUstate / fmi3GetFMUState)."""
        return self.slave.getFMUstate() if self.fmi == "2.0" else self.slave.getFMUState()

    def set_state(self, state):
        return self.slave.setFMUstate(state) if self.fmi == "2.0" else self.slave.setFMUState(state)

    def free_state(self, state):
        return self.slave.freeFMUstate(state) if self.fmi == "2.0" else self.slave.freeFMUState(state)

    def instantiate(self) -> "Fmu":
        if self.fmi == "2.0":
            self.slave.instantiate(callbacks=self._callbacks, loggingOn=True)
        else:
            self.slave.instantiate(loggingOn=True, logMessage=self._log3)
        self.instantiated = True
        # ask for the status categories (warnings and errors, which name the variable and
        # time), not for chatter
        categories = [c.name for c in self.md.logCategories if c.name.startswith("logStatus")]
        if categories:
            self.slave.setDebugLogging(True, categories)
        f = self.slave._functions
        self.component = self.slave.component
        if self.fmi == "2.0":
            self.fmi2SetReal, self.fmi2GetReal, self.fmi2DoStep = f["fmi2SetReal"], f["fmi2GetReal"], f["fmi2DoStep"]
            self.raw_set_real, self.raw_get_real, self.raw_do_step = self.fmi2SetReal, self.fmi2GetReal, self.fmi2DoStep
        else:       # the FMI 2.0 arguments onto fmi3SetFloat64 / GetFloat64 / DoStep (nValues = n; out arguments kept)
            set64, get64, step = f["fmi3SetFloat64"], f["fmi3GetFloat64"], f["fmi3DoStep"]
            flags = [fmi3Boolean(), fmi3Boolean(), fmi3Boolean(), fmi3Float64()]
            refs = [ctypes.byref(x) for x in flags]
            self._step_out = flags, refs
            self.raw_set_real = lambda c, vr, n, values: set64(c, vr, n, values, n)
            self.raw_get_real = lambda c, vr, n, values: get64(c, vr, n, values, n)
            self.raw_do_step = lambda c, t, h, no_set: step(c, t, h, no_set, *refs)
        return self

    def enter_initialization(self, start_time: float = 0.0):
        if self.fmi == "2.0":
            self.slave.setupExperiment(startTime=start_time)
            self.slave.enterInitializationMode()
        else:
            self.slave.enterInitializationMode(startTime=start_time)

    def set_parameters(self, values: Mapping[str, object]):
        """Set variables by name, each with its type's setter (Real, Integer, Boolean,
        Enumeration: fmpy.simulation.apply_start_values).

        Parameters
        ----------
        values : mapping
            {variable: value}, typed already (orchestrator/overrides.py `check_value`).

        Raises
        ------
        KeyError
            An unknown variable, naming it.
        """
        unknown = [name for name in values if name not in self.vars]
        if unknown:
            raise KeyError(f"{self.name}: no variable {unknown[0]!r} in {self.path}")
        if values:
            apply_start_values(self.slave, self.md, dict(values))

    def initialize(self, parameters: Optional[Mapping[str, object]] = None, start_time: float = 0.0):
        """Set up the experiment at `start_time`, set `parameters` (`set_parameters`) in
        initialization mode and leave it."""
        self.enter_initialization(start_time)
        self.set_parameters(parameters or {})
        self.slave.exitInitializationMode()

    def set(self, names: Iterable[str], values: Iterable[float]):
        vrs = [self.vr[n] for n in names]
        values = [float(v) for v in values]
        self.slave.setReal(vrs, values) if self.fmi == "2.0" else self.slave.setFloat64(vrs, values)

    def get(self, names: Optional[Iterable[str]] = None) -> np.ndarray:
        """Real (Float64) values by name (default: every output)."""
        vrs = [self.vr[n] for n in (self.outputs if names is None else names)]
        return np.array(self.slave.getReal(vrs) if self.fmi == "2.0" else self.slave.getFloat64(vrs))

    def free(self) -> Optional[Exception]:
        """fmi2Terminate (unless after fmi2Fatal), then fmi2FreeInstance, always (the library
        only, when never instantiated); the unzipped FMU removed if it is this instance's own.
        Returns the exception of a failed fmi2Terminate (None: none)."""
        failure = None
        try:
            if self.instantiated:
                if not self.fatal:
                    try:
                        self.slave.terminate()
                    except Exception as exc:
                        failure = exc
                self.slave.freeInstance()
            elif self.slave is not None:
                self.slave.freeLibrary()
        finally:
            self.instantiated = False
            self.slave = None
            self._remove_unzip()
        return failure

    def _remove_unzip(self):
        if self.own_unzip:
            shutil.rmtree(self.unzip, ignore_errors=True)
