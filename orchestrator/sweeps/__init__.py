"""Parameter sweeps and Monte Carlo studies on Dask: `spacerobot sweep SPEC.toml` (docs/sweeps.md).

A sweep is a TOML spec: a scenario, the kind of run, a design (explicit `[[points]]`, a
full-factorial `[grid]`, a `[random]` Monte Carlo table, in product) and the metric window.
Every point is one independent task on a `dask.distributed` cluster:

    load_spec(path)         the spec, checked (parse.py; its rules: spec.py)
    design(spec)            its points, in a fixed order (random draws reproducible by seed)
    run_sweep(spec, out)    evaluate the points not already cached, write the outputs (run.py)
    evaluate(task, ssp)     one point, on a worker (evaluation.py): a co-simulation through
                            the FMUs, the monolithic reference or the stable-step analysis

One job per module: spec.py (the kinds and settings, the spec, its design), parse.py (reading
and checking), evaluation.py (what the workers run), records.py (versions, cache keys, the
point cache), engine.py (Dask), run.py (the sweep and its table), summary.py, plots.py, cli.py.
"""
import importlib

# The public names, each with its module.
_HOME = {"SweepSpecError": "spec", "SweepSpec": "spec", "Point": "spec", "Distribution": "spec", "design": "spec",
         "spec_path": "spec", "APPROXIMATOR_KEY": "spec", "load_spec": "parse", "parse_spec": "parse",
         "evaluate": "evaluation", "metric_columns": "evaluation", "RECORD": "evaluation",
         "make_task": "records", "code_version": "records", "worker_code_version": "records", "ssp_version": "records",
         "SweepEngineError": "engine", "connect": "engine", "ALLOWED_FAILURES": "engine",
         "SweepInterrupted": "run", "SweepOutcome": "run", "run_sweep": "run", "Progress": "run",
         "write_summary": "summary", "write_plots": "plots", "register": "cli"}
__all__ = list(_HOME)


def __getattr__(name):
    """The public names, each imported from its module when first used (PEP 562): `spacerobot`
    imports this package on every command for its parser (cli.py), and the modules behind most
    names load the models, pandas, Dask or matplotlib (2-3 s)."""
    if name not in _HOME:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_HOME[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
