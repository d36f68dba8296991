"""One point on a worker: `evaluate(task, ssp)` runs a co-simulation through the FMUs, the
monolithic reference or the stable-step analysis and returns the point's row (status, error,
wall_s, the metric columns). This module is what the workers run: its file is part of the code
version, the cache key of every point (records.py); the package's other modules are the client's.

The metric columns of a trajectory are read from the one metrics function of the report and the
sweeps (orchestrator/metrics.py `trajectory_metrics`): a new column is one entry of COLUMNS."""
from __future__ import annotations

import math
import re
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np

from .. import loop as closed_loop
from .. import scenarios
from ..master import CoSimulation, CoSimulationError
from ..metrics import COORDS, FLEX, trajectory_metrics
from ..monolithic import MonolithicConfig, simulate
from ..stability import stable_step
from ..overrides import apply_overrides
from .records import worker_code_version

__all__ = ["RECORD", "COLUMNS", "STABLE_STEP_COLUMNS", "metric_columns", "empty_row", "evaluate", "use_ssp_folder"]

RECORD = ([f"reference.qd{i}" for i in range(len(COORDS))] + [f"plant.{c}" for c in COORDS]
          + [f"plant.{n}" for n in FLEX] + ["plant.energy"] + [f"actuator.tau{i}" for i in range(len(COORDS))])
# A trajectory's columns, in the table's order: where each is in `trajectory_metrics`'s result
# (None: `diverged`, the run's own verdict).
COLUMNS = {**{f"e_max_{c}": ("e_max", i) for i, c in enumerate(COORDS)},
           **{f"e_rms_{c}": ("e_rms", i) for i, c in enumerate(COORDS)},
           **{f"peak_{n}": ("flex", n, "peak") for n in FLEX},
           **{f"tau_max{i}": ("torque", "tau", "peak", i) for i in range(len(COORDS))},
           "energy_residual": ("energy_residual",), "diverged": None, "t_end": ("t_end",)}
STABLE_STEP_COLUMNS = ("stable_step", "rho_below", "rho_above")
_DIVERGED = re.compile(r"diverged|not finite|must be finite|beyond the small-deflection bound")
_SYSTEMS: Dict[str, tuple] = {}     # SSP token -> (SystemSpec, parameter kinds, plant instance), per process
_SSP_FOLDER: List[Path] = []        # where this process keeps the SSPs (engine.py's worker plugin sets it)
# pythonfmu runs the FMUs of a process in one interpreter: one co-simulation at a time per
# process, should a worker have been started with several threads.
_FMU_LOCK = threading.Lock()


def metric_columns(kind: str) -> List[str]:
    """The metric columns of the results table for a kind of run ("cosimulation", ...)."""
    return list(STABLE_STEP_COLUMNS) if kind == "stable-step" else list(COLUMNS)


def empty_row(kind: str, status: str = "failed", error: str = "") -> dict:
    """A row without results: its status and error, NaN wall time and metrics (`diverged` false)."""
    row = {"status": status, "error": error, "wall_s": math.nan, **{c: math.nan for c in metric_columns(kind)}}
    if "diverged" in row:
        row["diverged"] = False
    return row


def use_ssp_folder(folder) -> None:
    """Keep the SSPs of this process's co-simulation points in `folder` (a worker's own
    directory, engine.py `KeepSSPsInWorkerDirectory`; a folder of the caller's in one process)."""
    _SSP_FOLDER[:] = [Path(folder)]


def one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 600 else text[:597] + "..."


def _trajectory(t, error, flex, tau, balance, window) -> dict:
    """The metric columns of a run: `trajectory_metrics`, NaN for what it leaves empty."""
    m = trajectory_metrics(t, tuple(window), list(error), flex, {"tau": list(tau)}, balance)
    out = {}
    for column, where in COLUMNS.items():
        if where is not None:
            v = m
            for k in where:
                v = None if v is None else v[k]
            out[column] = math.nan if v is None else v
    return out


def _system(ssp: bytes, token: str, overrides):
    """The SystemSpec of the SSP bytes with the typed overrides applied. The SSP is written once
    per process into its SSP folder and read once (read_ssp unpacks its FMUs into a private
    folder of their own, kept while the cached system lives); its parameter kinds too."""
    if token not in _SYSTEMS:
        path = _SSP_FOLDER[0] / f"{token}.ssp"
        path.write_bytes(ssp)
        system = scenarios.load(str(path), _SSP_FOLDER[0])
        _SYSTEMS[token] = (system, system.parameter_kinds(), system.plant_instance())
    system, kinds, plant = _SYSTEMS[token]
    return replace(system, parameters=apply_overrides(system.parameters, overrides, kinds, plant))


def _cosimulation(task: dict, ssp: bytes) -> dict:
    spec = _system(ssp, task["ssp_token"], task["overrides"])
    sim = CoSimulation(spec, task["step"], task["stop_time"], algorithm=task["algorithm"], record=RECORD,
                       decimation=1, quiet=True)
    error = None
    with _FMU_LOCK:
        try:
            r = sim.run()
        except CoSimulationError as exc:
            error, r = exc, exc.results
    out = {"status": "ok", "error": "", "diverged": False}
    if error is not None:
        out.update(status="failed", error=one_line(error),
                   diverged=error.function == "fmi2DoStep" and bool(_DIVERGED.search(str(error))))
    if r is None or not len(r.time):
        return out
    n = len(COORDS)
    q = np.column_stack([r[f"plant.{c}"] for c in COORDS])
    e = q - np.column_stack([r[f"reference.qd{i}"] for i in range(n)])
    tau = np.column_stack([r[f"actuator.tau{i}"] for i in range(n)])
    # Each torque recorded at t_k is the plant's input held over [t_k, t_k+1] (both algorithms),
    # so the work over a step is exactly tau_k . (q_k+1 - q_k): recorded at every step.
    work = np.concatenate([[0.0], np.cumsum(np.sum(tau[:-1] * np.diff(q, axis=0), axis=1))])
    energy = r["plant.energy"]
    out.update(_trajectory(r.time, e.T, {m: r[f"plant.{m}"] for m in FLEX}, tau.T, energy - energy[0] - work,
                           task["window"]))
    return out


def _monolithic(task: dict, ssp: None) -> dict:
    name, overrides = task["scenario"], task["overrides"]
    comps = closed_loop.components(closed_loop.scenario_parameters(name, overrides))
    r = simulate(MonolithicConfig.from_scenario(name, overrides, t_end=task["stop_time"],
                                                output_interval=task["output_interval"]))
    out = {"status": "ok", "error": "", "diverged": False}
    # The plant FMU's divergence check (plant/setup.py bounds) on the samples: beyond them the
    # small-deflection model is invalid, and the FMU would have refused the step.
    y = np.hstack([r.x, r.v])
    bounds = comps.plant.state_bound
    bad = ~(np.abs(y) < bounds)
    n = len(r.t)
    if bad.any():
        k, j = np.argwhere(bad)[0]
        names = comps.layout.names()
        var = names[j] if j < len(names) else "d" + names[j - len(names)]
        out.update(status="failed", diverged=True,
                   error=f"{var}={y[k, j]:.4g} at t={r.t[k]:.6g}: beyond the plant's bound {bounds[j]:.3g} "
                         f"(monolithic reference: the closed loop has diverged)")
        n = k
    elif not r.success:
        out.update(status="failed", error=f"monolithic solver stopped at t={r.t[-1] if n else 0.0:.6g}: {r.message}")
    balance = r.energy - r.energy[:1] - r.work
    out.update(_trajectory(r.t[:n], r.error[:n].T, dict(zip(FLEX, r.delta[:n].T)), r.tau[:n].T, balance[:n],
                           task["window"]))
    return out


def _stable_step(task: dict, ssp: None) -> dict:
    res = stable_step(task["scenario"], task["algorithm"], overrides=task["overrides"] or None)
    nan = lambda x: math.nan if x is None else float(x)
    return {"status": "ok", "error": "", "stable_step": float(res["step"]),
            "rho_below": nan(res["rho_below"]), "rho_above": nan(res["rho_above"])}


RUNS = {"cosimulation": _cosimulation, "monolithic": _monolithic, "stable-step": _stable_step}


def evaluate(task: dict, ssp: Optional[bytes] = None) -> dict:
    """One point, on a worker (or in this process).

    A point's own failure (a bad parameter, an FMU error, divergence, a solver failure) is its
    row, never an exception.

    Parameters
    ----------
    task : dict
        The point as records.py `make_task` made it: kind, scenario, typed overrides
        ([instance, variable, value]), timing, window, code version and key.
    ssp : bytes, optional
        The SSP of a co-simulation (its token is ``task["ssp_token"]``).

    Returns
    -------
    dict
        ``status`` ("ok" or "failed"), ``error`` (one line), ``wall_s`` and the metric columns
        (`metric_columns`; NaN where not reached).

    Raises
    ------
    RuntimeError
        When this process cannot evaluate the point as the client asked (other project code, no
        SSP folder): an engine failure, which the client does not cache.
    """
    mine = worker_code_version()
    if mine != task["code"]:
        raise RuntimeError(f"this worker runs other project code (version {mine}) than the client "
                           f"({task['code']}): install the same project on every worker, and restart "
                           f"long-lived workers after changing the code")
    if ssp is not None and not _SSP_FOLDER:
        raise RuntimeError("this process has no SSP folder: run the points on a cluster from sweeps.connect() "
                           "(its worker plugin sets it), or call use_ssp_folder() first")
    t0 = time.perf_counter()
    try:
        row = RUNS[task["kind"]](task, ssp)
    except Exception as exc:
        row = {"status": "failed", "error": one_line(exc)}
    return {**empty_row(task["kind"]), **row, "wall_s": time.perf_counter() - t0}
