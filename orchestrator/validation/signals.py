"""The reference inputs: the plant's torque pulses, the closed-loop histories the controllers
and the actuator see, the actuator's sweep through every region of Eq. 21 (`plan`: every FMU of
the registry, fmus/registry.py, by its stimulus in `STIMULI`)."""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Dict, Mapping, Tuple

import numpy as np

from fmus.registry import FMUS, INSTANCES

from ..master import CoSimulation
from ..results import Results

__all__ = ["STEP", "MODELS", "STIMULI", "PLANT_PULSES", "CLOSED_LOOP_SCENARIO", "CLOSED_LOOP_STEPS", "input_names", "grid", "plant_inputs",
           "record_closed_loop", "in_fmu_order", "dead_zone_sweep", "regions", "plan"]

STEP = 1e-3                         # s, the reference's communication step
PLANT_STEPS = 300                   # 0.3 s of torque pulses
CLOSED_LOOP_SCENARIO = "practical_wAFA"
CLOSED_LOOP_STEPS = 500             # 0.5 s of closed loop at 1 ms
# (input, first step, end step (exclusive), N m): torque pulses on the communication grid, so
# that a held input reproduces them exactly. Joint pulses of both signs, overlapping, and one
# on the base (which changes the angular momentum).
PLANT_PULSES = (("tau1", 20, 100, 2.0), ("tau2", 40, 80, -1.0), ("tau0", 120, 160, 0.5),
                ("tau1", 180, 220, -2.0), ("tau2", 220, 280, 1.5))
MODELS = tuple(e.model for e in FMUS)


def input_names(md) -> list:
    """The FMU's inputs, in the order of its model description."""
    return [v.name for v in md.modelVariables if v.causality == "input"]


def grid(n_steps: int) -> np.ndarray:
    """t_k = k * STEP, k = 0 .. n_steps (from the integer count, as our master does)."""
    return np.arange(n_steps + 1) * STEP


def plant_inputs(md) -> Results:
    """The plant's torque pulses (`PLANT_PULSES`), in the FMU's input order."""
    names = input_names(md)
    k = np.arange(PLANT_STEPS + 1)
    values = np.zeros((len(k), len(names)))
    for name, first, end, amplitude in PLANT_PULSES:
        values[(k >= first) & (k < end), names.index(name)] += amplitude
    return Results(names, grid(PLANT_STEPS), values)


def record_closed_loop(fmu_dir: Path) -> Tuple[Dict[str, Results], dict]:
    """Co-simulate `CLOSED_LOOP_SCENARIO` on the FMUs in fmu_dir for CLOSED_LOOP_STEPS steps
    of 1 ms (our master, Gauss-Seidel) and return every FMU's input history: model -> the
    values its inputs were set to at each t_k. Also what was run (for the readme)."""
    # Here, not at the top: the scenarios import plant/ (scipy, ~1 s), which the command line's
    # start (`spacerobot --help` registers this package's command) does not need.
    from .. import scenarios
    spec = scenarios.system_spec(scenarios.SCENARIOS[CLOSED_LOOP_SCENARIO], fmu_dir)
    sources = {}            # instance -> [(input, "src.output")]
    for c in spec.connections:
        sources.setdefault(c.dst, []).append((c.dst_var, f"{c.src}.{c.src_var}"))
    record = sorted({src for pairs in sources.values() for _, src in pairs})
    results = CoSimulation(spec, STEP, CLOSED_LOOP_STEPS * STEP, record=record, quiet=True).run()
    histories = {}
    for inst, pairs in sources.items():
        names = [name for name, _ in pairs]
        histories[INSTANCES[inst]] = Results(names, grid(CLOSED_LOOP_STEPS),
                                           np.column_stack([results[src] for _, src in pairs]))
    made = {"scenario": CLOSED_LOOP_SCENARIO, "master": "orchestrator.master.CoSimulation, gauss-seidel",
            "step": STEP, "stop_time": CLOSED_LOOP_STEPS * STEP, "parameters": spec.parameters}
    return histories, made


def in_fmu_order(md, table: Results) -> Results:
    """`table`'s columns in the FMU's input order."""
    names = input_names(md)
    return Results(names, table.time, np.column_stack([table[n] for n in names]))


def dead_zone_sweep(md, t0_index: int) -> Results:
    """Rows after the closed loop that put each joint's tau_c + tau_f in every region of Eq. 21
    at the FMU's default widths b_l < 0 < b_r: 3 b_l, b_l - 1 ulp, b_l reached as tau_c alone
    and as (b_l - 1) + 1 (exact for the default +-5), b_l + 1 ulp, b_l / 2, 0, and the mirror
    images on the right; joint 2
    runs the sequence backwards. The base channel (no dead zone) gets a ramp of tau_c0 from -2 to
    2 N m and tau_f0 = 0.25. Every sequence is monotonic: no torque flips from row to row (the
    actuator would rightly warn about chatter)."""
    starts = {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter" and v.type == "Real"}
    names = input_names(md)
    n_joints = sum(1 for n in names if n.startswith("tau_c")) - 1

    def points(b_l, b_r):
        left = [(3 * b_l, 0.0), (np.nextafter(b_l, -np.inf), 0.0), (b_l, 0.0), (b_l - 1.0, 1.0),
                (np.nextafter(b_l, 0.0), 0.0), (b_l / 2, 0.0)]
        right = [(3 * b_r, 0.0), (np.nextafter(b_r, np.inf), 0.0), (b_r, 0.0), (b_r - 1.0, 1.0),
                 (np.nextafter(b_r, 0.0), 0.0), (b_r / 2, 0.0)]
        return left + [(0.0, 0.0)] + right[::-1]

    per_joint = [points(starts[f"b_l{j}"], starts[f"b_r{j}"]) for j in range(1, n_joints + 1)]
    per_joint = [p if j % 2 == 0 else p[::-1] for j, p in enumerate(per_joint)]
    n = len(per_joint[0])
    columns = {"tau_c0": np.linspace(-2.0, 2.0, n), "tau_f0": [0.25] * n}
    for j, pts in enumerate(per_joint, start=1):
        columns[f"tau_c{j}"] = [c for c, _ in pts]
        columns[f"tau_f{j}"] = [f for _, f in pts]
    time = (t0_index + np.arange(n)) * STEP
    return Results(names, time, np.column_stack([columns[name] for name in names]))


def regions(tau_c: np.ndarray, tau_f: np.ndarray, b_l: float, b_r: float) -> Dict[str, int]:
    """How many rows put tau_c + tau_f (the joint command, the default arrangement) in each
    region of Eq. 21."""
    s = tau_c + tau_f
    return {"left": int(np.sum(s < b_l)), "left boundary": int(np.sum(s == b_l)),
            "band": int(np.sum((s > b_l) & (s < b_r))), "right boundary": int(np.sum(s == b_r)),
            "right": int(np.sum(s > b_r))}


def _plant(mds, histories, loop):
    pulses = ", ".join(f"{name} = {a:g} N m for t in [{first * STEP:g}, {end * STEP:g}) s"
                       for name, first, end, a in PLANT_PULSES)
    return (plant_inputs(mds["SpaceRobotPlant"]),
            f"rectangular torque pulses from Table 1's q(0) at rest, held over each step: "
            f"{pulses}, otherwise 0", {"signal": "PLANT_PULSES in orchestrator/validation/signals.py"})


def _no_inputs(mds, histories, loop):
    return (Results([], grid(CLOSED_LOOP_STEPS), np.zeros((CLOSED_LOOP_STEPS + 1, 0))),
            "none (the FMU has no inputs; the file holds the time grid)", {})


def _loop_text() -> str:
    return (f"the input history recorded at every 1 ms step of a closed-loop co-simulation of "
            f"{CLOSED_LOOP_SCENARIO} (our master, Gauss-Seidel) from t = 0 to "
            f"{CLOSED_LOOP_STEPS * STEP:g} s: the initial transient and the hunting about the set-point")


def _closed_loop(model: str) -> Callable:
    def stimulus(mds, histories, loop):
        return in_fmu_order(mds[model], histories[model]), _loop_text(), loop
    return stimulus


def _actuator(mds, histories, loop):
    actuator = in_fmu_order(mds["DeadZoneActuator"], histories["DeadZoneActuator"])
    sweep = dead_zone_sweep(mds["DeadZoneActuator"], len(actuator.time))
    actuator = Results(actuator.names, np.concatenate([actuator.time, sweep.time]),
                       np.vstack([actuator.values, sweep.values]))
    return (actuator, _loop_text() + f"; then {len(sweep.time)} rows sweeping each joint's "
            "tau_c + tau_f through every region of Eq. 21 at the default widths: 3 b_l, "
            "b_l - 1 ulp, b_l (as tau_c alone and as (b_l - 1) + 1), b_l + 1 ulp, b_l/2, 0 and "
            "the mirror images on the right (dead_zone_sweep in orchestrator/validation/signals.py)", loop)


# model -> its validation stimulus: (model descriptions, the closed loop's input histories, what
# was run) -> (inputs, the words that describe them, their machine-readable source). The one
# place the validation attaches to the registry's FMUs (fmus/registry.py).
STIMULI: Dict[str, Callable] = {
    "Reference": _no_inputs,
    "SpaceRobotPlant": _plant,
    "SlowController": _closed_loop("SlowController"),
    "FastController": _closed_loop("FastController"),
    "DeadZoneActuator": _actuator,
}


def plan(fmu_dir: Path, mds: Mapping[str, object]) -> Dict[str, Tuple[Results, str, dict]]:
    """Every FMU's reference inputs (the closed loop recorded first, on the FMUs in fmu_dir).

    Parameters
    ----------
    fmu_dir : Path
        The folder holding every FMU of the registry as `<model>.fmu`.
    mds : mapping
        model -> its fmpy model description.

    Returns
    -------
    dict
        model -> (inputs, signal, source): the input table, the words and the machine-readable
        source that describe it.

    Raises
    ------
    KeyError
        An FMU of the registry without a stimulus in `STIMULI` (named).
    """
    missing = [m for m in MODELS if m not in STIMULI]
    if missing:
        raise KeyError(f"no validation stimulus for {', '.join(missing)} (orchestrator/validation/signals.py STIMULI)")
    histories, loop = record_closed_loop(fmu_dir)
    return {m: STIMULI[m](mds, histories, loop) for m in MODELS}
