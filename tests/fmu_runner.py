"""A minimal single-FMU driver for component tests (fmpy's FMU2Slave, values by name)."""
from __future__ import annotations

import shutil
from contextlib import contextmanager

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave


@contextmanager
def open_fmu(path, instance_name="instance", parameters=None, start_time=0.0):
    """Instantiate, set parameters, initialize; yields (slave, vr by name). Always cleaned up."""
    md = read_model_description(str(path))
    unzip = extract(str(path))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName=instance_name)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    types = {v.name: v.type for v in md.modelVariables}
    slave.instantiate()
    try:
        slave.setupExperiment(startTime=start_time)
        slave.enterInitializationMode()
        for name, value in (parameters or {}).items():
            kind = types[name]
            if kind == "Integer":
                slave.setInteger([vr[name]], [int(value)])
            elif kind == "Boolean":
                slave.setBoolean([vr[name]], [bool(value)])
            else:
                slave.setReal([vr[name]], [float(value)])
        slave.exitInitializationMode()
        yield slave, vr
    finally:
        try:
            slave.terminate()
        except Exception:
            pass
        slave.freeInstance()
        shutil.rmtree(unzip, ignore_errors=True)
