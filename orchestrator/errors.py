"""The orchestrator's exceptions, in one place.

Each is also importable from the module that raises it (`from orchestrator.master import
CoSimulationError` keeps working). The FMU side's own errors stay where the FMUs bundle them:
plant/fmu_parameters.py `ParameterError`, fmus/base.py `StepFailure` and `CallRefused`,
fmus/fmu_state.py `StateError`, plant/native.py `CompilerError` (fmus/ and plant/ never import
orchestrator/).

    CoSimulationError (RuntimeError)        a run that could not go on, with the results so far
        ConfigurationError (+ ValueError)   a run refused before it starts
        FmuCallError                        an FMI call that returned Discard, Error or Fatal
    Interrupted (KeyboardInterrupt)         Ctrl-C stopped a co-simulation
    SystemSpecError (ValueError)            an inconsistent system description or override
        SweepSpecError                      a bad sweep spec
    OutputError (ValueError)                an output location that cannot take the results
    RunFailed (RuntimeError)                the FMU under validation refused or failed a call
    SweepEngineError (RuntimeError)         the Dask cluster cannot be used
    SweepInterrupted (KeyboardInterrupt)    Ctrl-C during a sweep, finished points saved
"""
from __future__ import annotations

from typing import Optional

__all__ = ["CoSimulationError", "ConfigurationError", "FmuCallError", "Interrupted", "SystemSpecError",
           "SweepSpecError", "OutputError", "RunFailed", "SweepEngineError", "SweepInterrupted"]


class CoSimulationError(RuntimeError):
    """A run that could not go on.

    Parameters
    ----------
    message : str
        One line naming what failed.
    results : Results, optional
        What was computed up to there.
    instance, function : str, optional
        The FMU instance and the FMI function that failed, when they apply.
    status : int, optional
        The FMI status returned.
    time : float, optional
        The communication point reached (s).
    """

    def __init__(self, message: str, results=None, *, instance: Optional[str] = None,
                 function: Optional[str] = None, status: Optional[int] = None, time: Optional[float] = None):
        super().__init__(message)
        self.results = results
        self.instance, self.function, self.status, self.time = instance, function, status, time


class ConfigurationError(CoSimulationError, ValueError):
    """A run refused before it starts (bad step, stop time, algorithm, decimation, system)."""


class FmuCallError(CoSimulationError):
    """An FMI call returned Discard, Error or Fatal (or a refusal was logged)."""


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) stopped the run at a communication point (or between two phases before
    the loop). A KeyboardInterrupt, so that code which handles run failures (CoSimulationError)
    does not take it for one.

    Parameters
    ----------
    message : str
        The line printed.
    results : Results, optional
        The rows recorded up to there.
    time : float, optional
        The last communication point reached (None before the loop).
    """

    def __init__(self, message: str, results=None, *, time: Optional[float] = None):
        super().__init__(message)
        self.results, self.time = results, time

    def __str__(self):
        return self.args[0] if self.args else "interrupted (Ctrl-C)"


class SystemSpecError(ValueError):
    """An inconsistent system description or override: the message names the culprit."""


class SweepSpecError(SystemSpecError):
    """A bad sweep spec: the message names the file, the key and the value."""


class OutputError(ValueError):
    """An output location that cannot take the results (refused before any simulation), or a
    write that failed (disk full, ...): one line naming the path."""


class RunFailed(RuntimeError):
    """The FMU under test refused or failed a call; the message has its logged reason."""


class SweepEngineError(RuntimeError):
    """The cluster cannot be used (an unreachable scheduler)."""


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C during a sweep, after the finished points were saved and the tables written.

    Parameters
    ----------
    outcome : SweepOutcome
        The finished points (orchestrator/sweeps/run.py), kept as `outcome`.
    """

    def __init__(self, outcome):
        super().__init__(f"interrupted: {outcome.done} of {outcome.total} points done, saved in {outcome.out_dir}; "
                         f"run the same command again to finish")
        self.outcome = outcome
