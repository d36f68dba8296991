"""Committed reference trajectories (tests/data/reference/): how they are made and compared.

Made by `scripts/regenerate_reference_data.py` (the one command; it rewrites the files from the
current sources) and checked by tests/test_reference_data.py. A commit that changes the FMUs'
numbers changes these files: the diff is visible and the commit message says why.

What is stored (CSV, `time` first, every value with 17 significant digits):
- components/<Model>.csv: each FMU alone on its validation inputs (orchestrator/validation/:
  the plant's torque pulses, the controllers' and the actuator's closed-loop input history, the
  actuator's designed sweep through Eq. 21): the inputs and the outputs, every
  COMPONENT_DECIMATION-th row (all rows of the actuator's sweep, which probes the boundaries);
- scenarios/<scenario>.csv: the first SCENARIO_TIME s of each shipped scenario in our master
  at its default step and algorithm, SCENARIO_RECORD, every SCENARIO_ROW_INTERVAL s.

Tolerance: validation.ROUND_OFF (orchestrator/validation/tolerances.py, the kit's documented
tolerance: |got - ref| <= 1e-9 max|ref| + 1e-12 per column), for every file. Measured, compiled kernels
against the numpy path (SPACEROBOT_KERNELS=numpy) on these very files: 0 (plant, Reference),
3.3e-15 to 4.2e-15 (the controllers and the actuator, whose inputs come from a 0.5 s closed
loop), 1.5e-15 to 5.6e-14 (the scenarios: 0.2 s is too short for the loop to amplify round-off
much). 1e-9 leaves a factor > 10^4 for another compiler, libm or BLAS, and is 7 orders of
magnitude below a 1 % change of a parameter.
"""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path
from typing import Dict, List, Tuple

import numpy as np

DATA = Path(__file__).resolve().parent / "data" / "reference"
COMPONENT_DECIMATION = 10
SCENARIO_TIME = 0.2
SCENARIO_ROW_INTERVAL = 0.005
SCENARIO_RECORD = ([f"plant.{v}" for v in ("q0", "q1", "q2", "xi1_1", "xi2_1", "chi", "dq1", "dxi1_1")]
                   + [f"slow_controller.tau_c{i}" for i in range(3)]
                   + [f"fast_controller.tau_f{i}" for i in range(3)]
                   + [f"actuator.tau{i}" for i in range(3)])

Table = Tuple[List[str], np.ndarray]          # (names, rows: time first)


def write_csv(path: Path, names: List[str], rows: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [",".join(["time"] + list(names))]
    lines += [",".join(f"{float(v):.17g}" for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n")


def read_csv(path: Path) -> Table:
    lines = path.read_text().splitlines()
    names = lines[0].split(",")[1:]
    return names, np.array([[float(x) for x in line.split(",")] for line in lines[1:]], dtype=float)


def component_tables(fmu_dir: Path) -> Dict[str, Table]:
    """Each FMU alone on its validation inputs (copies of fmu_dir's FMUs, references attached as
    `spacerobot build` does), decimated."""
    from orchestrator import validation
    with tempfile.TemporaryDirectory() as tmp:
        for m in validation.MODELS:
            shutil.copy2(Path(fmu_dir) / f"{m}.fmu", tmp)
        refs = validation.attach_references(Path(tmp), quiet=True)
    out = {}
    for m, ref in refs.items():
        rows = np.column_stack([ref.inputs.time, ref.inputs.values, ref.expected.values])
        keep = np.arange(len(rows)) % COMPONENT_DECIMATION == 0
        keep[validation.CLOSED_LOOP_STEPS + 1:] = True        # the actuator's designed sweep, every row
        out[m] = (list(ref.inputs.names) + list(ref.expected.names), rows[keep])
    return out


def scenario_tables(ssp_dir: Path) -> Dict[str, Table]:
    from orchestrator import scenarios
    from orchestrator.master import CoSimulation
    out = {}
    for name, sc in scenarios.SCENARIOS.items():
        decimation = int(round(SCENARIO_ROW_INTERVAL / sc.step))
        res = CoSimulation(scenarios.load(name, ssp_dir), sc.step, SCENARIO_TIME, record=SCENARIO_RECORD,
                           decimation=decimation, quiet=True).run()
        out[name] = (list(res.names), np.column_stack([res.time, res.values]))
    return out


def mismatches(got: Table, want: Table, tol=None) -> List[str]:
    """What differs: the columns out of tolerance, each with its worst time and size."""
    (gn, g), (wn, w) = got, want
    if gn != wn:
        return [f"columns differ: {gn} against {wn}"]
    if g.shape != w.shape or not np.array_equal(g[:, 0], w[:, 0]):
        return [f"time grid differs: {g.shape} against {w.shape}"]
    from orchestrator.validation import ROUND_OFF
    tol = tol or ROUND_OFF
    bad = []
    for j, name in enumerate(wn, start=1):
        bound = tol.bound(w[:, j])
        err = np.abs(g[:, j] - w[:, j])
        if not np.all(err <= bound):
            k = int(np.argmax(err))
            bad.append(f"{name}: |diff| {err[k]:.3g} at t = {w[k, 0]:g} s > {bound:.3g} "
                       f"({tol.relative:g} of max|ref| + {tol.absolute:g}, {tol.tag})")
    return bad


def generate(fmu_dir: Path, ssp_dir: Path) -> Dict[str, Dict[str, Table]]:
    return {"components": component_tables(fmu_dir), "scenarios": scenario_tables(ssp_dir)}
