"""The interface of a model description that validation compares, and the comparison."""
from __future__ import annotations

from typing import List

from fmus.registry import run_settings

__all__ = ["interface", "compare_interface"]


def _start(v):
    """A variable's start value as a number (Real, Integer, Enumeration, Boolean) or its text."""
    if v.start is None:
        return None
    if v.type == "Real":
        return float(v.start)
    if v.type == "Boolean":
        return v.start.strip().lower() in ("true", "1")
    if v.type in ("Integer", "Enumeration"):
        return int(v.start)
    return v.start


def interface(md) -> dict:
    """The interface of a model description (fmpy's `read_model_description`) that validation
    compares: variables with their value references, types, causalities, variabilities, units,
    the start values of parameters; the dependencies of every output."""
    variables = [{"name": v.name, "valueReference": v.valueReference, "type": v.type, "causality": v.causality,
                  "variability": v.variability, "unit": v.unit,
                  "start": _start(v) if v.causality == "parameter" else None}
                 for v in md.modelVariables]
    deps = {u.variable.name: [d.name for d in u.dependencies] if u.dependencies is not None else None
            for u in md.outputs}
    return {"fmiVersion": md.fmiVersion, "modelName": md.modelName,
            "modelIdentifier": md.coSimulation.modelIdentifier if md.coSimulation else None,
            "variables": variables, "outputDependencies": deps}


def compare_interface(shipped: dict, actual: dict) -> List[str]:
    """Differences between the shipped interface and the FMU's, one line each (empty: same)."""
    problems = []
    for key in ("fmiVersion", "modelName", "modelIdentifier"):
        if shipped.get(key) != actual.get(key):
            problems.append(f"{key}: shipped {shipped.get(key)!r}, this FMU {actual.get(key)!r}")
    ours = {v["name"]: v for v in actual["variables"]}
    theirs = {v["name"]: v for v in shipped["variables"]}
    for name in theirs:
        if name not in ours:
            problems.append(f"variable {name}: missing (shipped as {theirs[name]['causality']})")
            continue
        for field in ("causality", "variability", "type", "unit", "valueReference", "start"):
            # A run setting's start value records the build, not the model (fmus/registry.py
            # `run_settings`): `compiled_kernels` starts true only where the build found a C
            # compiler (the switch selects a path, changing no number beyond round-off), so FMUs
            # built on two machines may differ there.
            if field == "start" and name in run_settings():
                continue
            if theirs[name][field] != ours[name][field]:
                problems.append(f"variable {name}: {field} shipped {theirs[name][field]!r}, "
                                f"this FMU {ours[name][field]!r}")
    for name in ours:
        if name not in theirs:
            problems.append(f"variable {name}: not in the shipped FMU ({ours[name]['causality']})")
    for name, deps in shipped["outputDependencies"].items():
        got = actual["outputDependencies"].get(name, "missing")
        if got != deps and name in ours:
            problems.append(f"output {name}: dependencies shipped {deps}, this FMU {got}")
    return problems
