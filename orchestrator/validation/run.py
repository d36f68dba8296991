"""One FMU driven on a table of inputs in its own semantics (the FMU driver, orchestrator/fmu.py):
inputs of t_k set, outputs read, then doStep. Not `fmpy.simulate_fmu`, which reads the outputs
only after doStep (docs/validation.md, "Users of other tools")."""
from __future__ import annotations

from dataclasses import dataclass
from typing import List, Mapping, Optional

import numpy as np

from ..errors import RunFailed
from ..fmu import Fmu
from ..results import Results

__all__ = ["Run", "RunFailed", "run_fmu"]


@dataclass
class Run:
    """What `run_fmu` read: `outputs` at each t_k after setting the inputs of t_k (the FMU's own
    semantics), and `after_step`, read right after doStep(t_k-1, h) with the inputs of t_k-1
    still set (row 0: as `outputs`), which is what a host that reads outputs only after doStep
    (fmpy.simulate_fmu, libcosim, Ecos) records at t_k."""

    outputs: Results
    after_step: Results
    warnings: List[str]


def run_fmu(path, md, inputs: Results, step: float, parameters: Optional[Mapping[str, object]] = None,
            substeps: int = 1) -> Run:
    """Drive the FMU on `inputs` in its own semantics and return its outputs on the same grid.

    At every row t_k: set the inputs of row k, read every output (direct feedthrough: for those
    inputs), then doStep(t_k, step) as `substeps` equal communication steps with the inputs
    held (not set again: a zero-order hold), and read the outputs once more (`Run.after_step`).
    Parameters are set in initialization mode, with the inputs of t_0.

    Parameters
    ----------
    path : str or Path
        The FMU.
    md : fmpy ModelDescription
        Its model description (orchestrator/fmu.py `read_fmu`).
    inputs : Results
        The input table: one column per input of the FMU, on the grid t_k.
    step : float
        The grid's step, s.
    parameters : mapping, optional
        {parameter: typed value}, set in initialization mode.
    substeps : int
        Communication steps per row (inputs held over them).

    Returns
    -------
    Run
        The outputs at every t_k, and read right after each doStep.

    Raises
    ------
    RunFailed
        A refused call or an error logged by the FMU, with the FMU's message.
    """
    variables = {v.name: v for v in md.modelVariables}
    for name in inputs.names:
        if name not in variables or variables[name].causality != "input":
            raise RunFailed(f"in setup: the reference input {name!r} is not an input of this FMU")
    try:
        fmu = Fmu(path, md.modelName, md=md)      # loads the FMU's binary for this platform
    except Exception as exc:
        raise RunFailed(f"loading its binary: {type(exc).__name__}: {exc}") from None
    outputs = fmu.outputs
    values = np.empty((len(inputs.time), len(outputs)))
    after = np.empty_like(values)
    where = "in fmi2Instantiate"
    try:
        fmu.instantiate()
        where = "in initialization"
        fmu.enter_initialization(float(inputs.time[0]))
        fmu.set_parameters(parameters or {})
        if inputs.names:
            fmu.set(inputs.names, inputs.values[0])
        fmu.slave.exitInitializationMode()
        if fmu.errors():
            raise RunFailed(f"{where}: {fmu.errors()[-1]}")
        h = step / substeps
        for k, t in enumerate(inputs.time):
            where = f"at t={t!r}"
            if inputs.names:
                fmu.set(inputs.names, inputs.values[k])
            values[k] = fmu.get(outputs)
            if k == len(inputs.time) - 1:
                break
            for j in range(substeps):
                fmu.slave.doStep(float(t) + j * h, h)
            after[k + 1] = fmu.get(outputs)
            if fmu.errors():
                raise RunFailed(f"{where}: {fmu.errors()[-1]}")
    except RunFailed:
        raise
    except Exception as exc:
        detail = fmu.errors()[-1] if fmu.errors() else f"{type(exc).__name__}: {exc}"
        raise RunFailed(f"{where}: {detail}") from None
    finally:
        fmu.free()          # after a failure fmi2Terminate may be refused: freed anyway
    after[0] = values[0]
    return Run(Results(outputs, inputs.time.copy(), values), Results(outputs, inputs.time.copy(), after),
               list(dict.fromkeys(fmu.warnings())))
