"""The tests' single-FMU driver: the one FMU driver (orchestrator/fmu.py), instantiated.

`FmuDriver(path, name, unzip)` is `orchestrator.fmu.Fmu` instantiated at once (debug logging on
for the status categories, every message kept in `messages` as (status, text)); its `free`
turns a failing fmi2Terminate into an AssertionError. `open_fmu` yields (slave, vr by name).
"""
from __future__ import annotations

from contextlib import contextmanager

from orchestrator.fmu import Fmu


class FmuDriver(Fmu):
    """One instance of the FMU at `path`, instantiated (`initialize` to use it). `unzip`: an
    extracted copy to share between instances (then not deleted by `free`)."""

    def __init__(self, path, name="instance", unzip=None):
        super().__init__(path, name, unzip=unzip)
        self.instantiate()

    def free(self):
        """fmi2Terminate, then fmi2FreeInstance (always). Our FMUs accept fmi2Terminate in every
        phase, after any refusal (docs/robustness.md): a failing fmi2Terminate is reported, as an
        AssertionError raised once the instance is freed, never swallowed."""
        failure = super().free()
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
