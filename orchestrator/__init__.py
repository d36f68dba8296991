"""The co-simulation layer: master, scenarios, analyses, sweeps, the `spacerobot` command.

The numerical work here and in the FMUs it hosts is many small matrix products; OpenBLAS's
threads only make them slower (measured: the paper scenario's 20 s took 68 s instead of 21 s
with OpenBLAS's default thread count on this 2-core machine), so unless the user chose
otherwise, one thread. This takes effect when orchestrator is imported before numpy (the
`spacerobot` command, the sweep workers); tests/conftest.py and the benchmarks do the same.
"""
import os as _os

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_name, "1")
del _name

# The public API for scripts (docs/scripting.md). Each name is imported from its module when
# first used (PEP 562), so that `import orchestrator` (every `spacerobot` command) stays fast:
# the modules behind them load numpy, fmpy, the models, pandas or Dask.
__all__ = [
    # runs (orchestrator/api.py)
    "simulate", "open_system", "load_system", "write_ssp", "default_step", "run_metrics", "stable_step",
    "validate", "build",
    # the objects they return or take
    "Results", "Session", "SessionState", "CoSimulation", "SystemSpec", "Connection", "read_ssp",
    "ValidationReport", "trajectory_metrics", "spectral_radius",
    # sweeps (orchestrator/sweeps)
    "run_sweep", "load_spec", "parse_spec", "SweepSpec", "SweepOutcome",
    # errors (orchestrator/errors.py)
    "CoSimulationError", "ConfigurationError", "FmuCallError", "Interrupted", "SystemSpecError",
    "SweepSpecError", "SweepEngineError", "SweepInterrupted", "OutputError",
]

_HOME = {
    **{n: ("api", n) for n in ("simulate", "open_system", "load_system", "write_ssp", "default_step", "run_metrics",
                                "stable_step", "validate")},
    "build": ("runs", "build"),
    "Results": ("results", "Results"),
    "CoSimulation": ("master", "CoSimulation"),
    **{n: ("session", n) for n in ("Session", "SessionState")},
    **{n: ("system", n) for n in ("SystemSpec", "Connection")},
    "read_ssp": ("ssp", "read_ssp"),
    "ValidationReport": ("validation", "Report"),
    "trajectory_metrics": ("metrics", "trajectory_metrics"),
    "spectral_radius": ("stability", "spectral_radius"),
    **{n: ("sweeps", n) for n in ("run_sweep", "load_spec", "parse_spec", "SweepSpec", "SweepOutcome")},
    **{n: ("errors", n) for n in ("CoSimulationError", "ConfigurationError", "FmuCallError", "Interrupted",
                                  "SystemSpecError", "SweepSpecError", "SweepEngineError", "SweepInterrupted",
                                  "OutputError")},
}


def __getattr__(name):
    if name not in _HOME:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib
    module, attr = _HOME[name]
    value = getattr(importlib.import_module(f".{module}", __name__), attr)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
