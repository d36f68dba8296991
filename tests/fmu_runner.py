"""The one single-FMU driver of the tests: fmpy's FMU2Slave, values by name, log kept.

Debug logging is on for the status categories, as our master does (pythonfmu forwards no
message otherwise), and every message is kept in `messages` as (status, text).
"""
from __future__ import annotations

import shutil
from contextlib import contextmanager

import numpy as np
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)


class FmuDriver:
    """One instance of the FMU at `path` (instantiated; `initialize` to use it). `unzip`: an
    extracted copy to share between instances (then not deleted by `free`)."""

    def __init__(self, path, name="instance", unzip=None):
        self.md = read_model_description(str(path))
        self.own_unzip = unzip is None
        self.unzip = extract(str(path)) if unzip is None else unzip
        variables = self.md.modelVariables
        self.vr = {v.name: v.valueReference for v in variables}
        self.type = {v.name: v.type for v in variables}
        self.inputs = [v.name for v in variables if v.causality == "input"]
        self.outputs = [v.name for v in variables if v.causality == "output"]
        self.messages = []
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(self._log)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._callbacks = cb
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip,
                               modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.slave.instantiate(callbacks=cb, loggingOn=True)
        self.slave.setDebugLogging(True, [c.name for c in self.md.logCategories if c.name.startswith("logStatus")])

    def _log(self, env, instance, status, category, message):
        self.messages.append((status, message.decode(errors="replace") if message else ""))

    def errors(self):
        return [m for s, m in self.messages if s >= 3]

    def warnings(self):
        return [m for s, m in self.messages if s == 1]

    def initialize(self, parameters=None, start_time=0.0):
        self.slave.setupExperiment(startTime=start_time)
        self.slave.enterInitializationMode()
        self.set_parameters(parameters or {})
        self.slave.exitInitializationMode()

    def set_parameters(self, parameters):
        for name, value in parameters.items():
            kind = self.type[name]
            if kind == "Integer":
                self.slave.setInteger([self.vr[name]], [int(value)])
            elif kind == "Boolean":
                self.slave.setBoolean([self.vr[name]], [bool(value)])
            else:
                self.slave.setReal([self.vr[name]], [float(value)])

    def set(self, names, values):
        self.slave.setReal([self.vr[n] for n in names], [float(v) for v in values])

    def get(self, names=None):
        return np.array(self.slave.getReal([self.vr[n] for n in (self.outputs if names is None else names)]))

    def free(self):
        """fmi2Terminate, then fmi2FreeInstance (always). Our FMUs accept fmi2Terminate in every
        phase, after any refusal (docs/robustness.md): a failing fmi2Terminate is reported, as an
        AssertionError raised once the instance is freed, never swallowed."""
        failure = None
        try:
            self.slave.terminate()
        except Exception as exc:
            failure = exc
        finally:
            self.slave.freeInstance()
            if self.own_unzip:
                shutil.rmtree(self.unzip, ignore_errors=True)
        if failure is not None:
            raise AssertionError(f"fmi2Terminate failed: {failure}; the FMU's errors: {self.errors()[-5:]}")


@contextmanager
def open_fmu(path, instance_name="instance", parameters=None, start_time=0.0):
    """Instantiate, set parameters, initialize; yields (slave, vr by name). Always cleaned up."""
    driver = FmuDriver(path, instance_name)
    try:
        driver.initialize(parameters, start_time)
        yield driver.slave, driver.vr
    finally:
        driver.free()
