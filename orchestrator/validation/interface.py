"""The interface of a model description that validation compares, and the comparison."""
from __future__ import annotations

from typing import List

from fmus.registry import run_settings

from ..overrides import KIND_NAMES, _kind, typed_value

__all__ = ["interface", "compare_interface"]

# FMI 3.0's types by their FMI 2.0 names: the FMI 3.0 FMU of a model has the interface of its FMI 2.0 one
FMI2_TYPE = {"Float64": "Real", "Int32": "Integer"}


def _start(v):
    """A variable's start value typed as a parameter value (Real, Integer, Enumeration, Boolean:
    overrides.py `typed_value`) or its text."""
    return typed_value(v.start, v.type) if v.start is not None and _kind(v.type) in KIND_NAMES else v.start


def interface(md) -> dict:
    """The interface of a model description (fmpy's `read_model_description`) that validation
    compares: variables with their value references, types, causalities, variabilities, units,
    the start values of parameters; the dependencies of every output. In FMI 2.0 terms: an FMI
    3.0 FMU's types by their FMI 2.0 names (FMI2_TYPE), without its independent variable (time)."""
    variables = [{"name": v.name, "valueReference": v.valueReference, "type": FMI2_TYPE.get(v.type, v.type),
                  "causality": v.causality, "variability": v.variability, "unit": v.unit,
                  "start": _start(v) if v.causality == "parameter" else None}
                 for v in md.modelVariables if v.causality != "independent"]
    deps = {u.variable.name: [d.name for d in u.dependencies] if u.dependencies is not None else None
            for u in md.outputs}
    return {"fmiVersion": md.fmiVersion, "modelName": md.modelName,
            "modelIdentifier": md.coSimulation.modelIdentifier if md.coSimulation else None,
            "variables": variables, "outputDependencies": deps}


def compare_interface(shipped: dict, actual: dict) -> List[str]:
    """Differences between the shipped interface and the FMU's, one line each (empty: same)."""
    problems = []
    for key in ("fmiVersion", "modelName", "modelIdentifier"):
        if key == "fmiVersion" and {shipped.get(key), actual.get(key)} <= {"2.0", "3.0"}:
            continue        # the same interface in FMI 2.0 and FMI 3.0 terms (`interface`)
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
