"""Library entry points behind the `spacerobot` command: build, run a scenario, record versions.

    build(build_dir)            FMUs -> build_dir/fmus, shipped SSPs -> build_dir/ssp
    run_scenario(name, ...)     one co-simulation of a shipped scenario or any .ssp file
    stability_warning(...)      the pre-run advice when a step is beyond the stable limit
"""
from __future__ import annotations

import json
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Optional, Sequence, Tuple

import numpy as np

from .master import CoSimulation, CoSimulationError, Results

REPO = Path(__file__).resolve().parent.parent
BUILD = Path("build")


def build(build_dir: Path = BUILD, quiet: bool = False, compile_kernels: bool = True) -> Tuple[Path, Path]:
    """Build every FMU (with its compiled kernels and, when orchestrator/validation.py provides
    it, its reference results) and pack the shipped scenarios' SSPs; (fmu_dir, ssp_dir)."""
    from fmus.build import build_all
    from . import scenarios
    fmu_dir = Path(build_dir) / "fmus"
    build_all(out_dir=fmu_dir, quiet=quiet, compile_kernels=compile_kernels)
    try:
        from . import validation
    except ImportError:
        validation = None
    if validation is not None and hasattr(validation, "attach_references"):
        validation.attach_references(fmu_dir, quiet=quiet)
    # The shipped SSDs must match the FMUs just built (same variables, units and bindings).
    for sc in scenarios.SCENARIOS.values():
        shipped = (scenarios.SSD_DIR / f"{sc.name}.ssd").read_text()
        if shipped != scenarios.ssd_text(sc, fmu_dir):
            raise SystemExit(f"orchestrator/ssd/{sc.name}.ssd is stale: run `spacerobot ssd` and commit it")
    ssps = scenarios.build_ssps(fmu_dir, Path(build_dir) / "ssp")
    if not quiet:
        for p in ssps.values():
            print(f"packed {p}")
    return fmu_dir, Path(build_dir) / "ssp"


def versions() -> dict:
    import fmpy
    import scipy
    out = {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
           "fmpy": fmpy.__version__}
    try:
        from importlib.metadata import version
        out["pythonfmu"] = version("pythonfmu")
        out["spacerobot-fmi"] = version("spacerobot-fmi")
    except Exception as exc:      # not installed as a distribution (running from a checkout)
        out["distribution"] = f"unknown ({type(exc).__name__})"
    try:
        out["git"] = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True,
                                    text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError) as exc:
        out["git"] = f"unknown ({type(exc).__name__})"
    return out


def stability_warning(name: str, step: float, algorithm: str, overrides: Sequence[str]) -> Optional[str]:
    """A warning line when the linearized sampled loop (orchestrator/stability.py) of the shipped
    scenario `name` is unstable at `step`, else None; one spectral-radius evaluation, plus the
    bisection for the limit only when it is."""
    from .stability import spectral_radius, stable_step
    rho = spectral_radius(name, step, algorithm, overrides=list(overrides) or None)
    if rho < 1.0:
        return None
    limit = stable_step(name, algorithm, overrides=list(overrides) or None)["step"]
    return (f"WARNING: step {step:g} s exceeds the largest stable step {limit:.3g} s of {name} "
            f"({algorithm}; spectral radius {rho:.4g} at {step:g} s): the sampled loop is expected to "
            f"diverge. See `spacerobot stable-step {name}`.")


def run_scenario(name: str, step=None, stop_time=None, overrides=(), algorithm="gauss-seidel", out_dir=None,
                 decimation=None, record=None, build_dir=BUILD, progress=True, check_stability=True,
                 tag=None, quiet=False) -> Results:
    """One co-simulation of a shipped scenario (by name; its packed SSP in build_dir/ssp) or of
    any .ssp file: its default step and its DefaultExperiment stop time unless given, the
    overrides applied (`instance.variable=value`), recorded every ~1 ms by default, written to
    out_dir as CSV and JSON metadata when given. Raises CoSimulationError (with the results up to
    the failure) when the run fails."""
    from . import scenarios
    spec = scenarios.load(name, Path(build_dir) / "ssp").override(list(overrides))
    sc = scenarios.SCENARIOS.get(Path(name).stem) if Path(name).suffix != ".ssp" else None
    step = step if step is not None else (sc.step if sc else 1e-3)
    stop_time = stop_time if stop_time is not None else spec.stop_time
    if decimation is None:
        decimation = max(1, int(round(1e-3 / step)))       # record every ~1 ms by default
    if check_stability and sc is not None:
        try:
            warning = stability_warning(sc.name, step, algorithm, overrides)
        except Exception as exc:  # the analysis is advice; never block a run on it
            warning = f"note: stable-step analysis unavailable ({type(exc).__name__}: {exc})"
        if warning:
            print(warning, file=sys.stderr)
    sim = CoSimulation(spec, step, stop_time, algorithm=algorithm, record=record, decimation=decimation,
                       progress=progress, quiet=quiet)
    t0 = time.perf_counter()
    error = None
    try:
        results = sim.run()
    except CoSimulationError as exc:
        error, results = exc, exc.results
    wall = time.perf_counter() - t0
    meta = {"system": spec.name, "scenario": name, "step": step, "stop_time": stop_time, "algorithm": algorithm,
            "decimation": decimation, "parameters": spec.parameters, "overrides": list(overrides),
            "components": {k: str(v) for k, v in spec.components.items()}, "versions": versions(),
            "wall_time_s": wall, "timing": sim.timing, "order": sim.order,
            "error": str(error) if error else None}
    if results is not None:
        results.metadata = meta
        if out_dir is not None:
            out_dir = Path(out_dir)
            out_dir.mkdir(parents=True, exist_ok=True)
            stem = tag or Path(name).stem
            results.to_csv(out_dir / f"{stem}.csv")
            (out_dir / f"{stem}.json").write_text(json.dumps(meta, indent=2, default=str))
            if not quiet:
                print(f"wrote {out_dir / (stem + '.csv')} ({len(results.time)} rows) and {stem}.json")
    if error is not None:
        raise error
    return results
