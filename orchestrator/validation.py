"""Component validation kit: reference results inside every FMU, and `spacerobot validate`.

What the build puts into each FMU, under `extra/validation/` (FMI 2.0 allows an `extra/`
folder; every entry the FMU had stays byte-identical and in order, the files are appended):

    <Model>_in.csv          inputs: `time` first, then the FMU's inputs (FMU-description order),
                            one row per communication point t_k = k h (h = 1 ms)
    <Model>_ref.csv         expected outputs: `time`, then every output, read at t_k after the
                            inputs of row k were set and before doStep(t_k, h)
    <Model>_ref_after_step.csv  (direct-feedthrough FMUs) the outputs read right after
                            doStep(t_k-1, h), labelled t_k: what a host that reads outputs only
                            after doStep (fmpy.simulate_fmu, libcosim, Ecos) records
    <Model>_interface.json  the model description's interface as built (variables, value
                            references, types, causalities, variabilities, units, parameter
                            start values, output dependencies)
    <Model>_reference.json  how the files were made (signal, scenario, step, parameters, code
                            version) and the tolerances `validate` applies, with their reasons
    README.md               the same in words

Values are written with `repr` (the shortest text that reads back as the same double).

The inputs:
- SpaceRobotPlant: rectangular torque pulses (`PLANT_PULSES`) from Table 1's q(0) at rest;
- SlowController, FastController: the input history they see in a closed-loop co-simulation of
  `CLOSED_LOOP_SCENARIO` (our master, Gauss-Seidel, 1 ms): the initial transient with
  commands of +-60 N m, the dead band and both linear regions of the actuator;
- DeadZoneActuator: the same closed-loop history of tau_c, tau_f, then a designed sweep
  through every region of Eq. 21 at the default widths: deep left, the boundaries exactly
  (reached both as tau_c alone and as tau_c + tau_f), one ulp on either side of them, inside
  the band, right (`dead_zone_sweep`); Eq. 21 has no saturation, beyond the widths it is linear;
- Reference: no inputs (the file holds the time grid only).

The expected outputs come from the FMU itself at its default parameters on its numpy
reference path (`compiled_kernels` false), driven by `run_fmu` below, which is also what
`validate` runs.

Why our own driver and not `fmpy.simulate_fmu`: fmpy applies the inputs of t_k, calls
doStep(t_k, h) and only then reads the outputs, labelled t_k+1. For the plant (outputs are
states) that is the same thing; for our direct-feedthrough FMUs its row t_k+1 holds outputs for
the inputs of t_k, not of t_k+1 (docs/validation.md says what to compare in such tools).
`run_fmu` drives fmpy's FMU2Slave in the FMU's own semantics: set the inputs of t_k, read the
outputs, doStep.

Why not `fmpy.util.validate_result`: its band is 10 % of each signal's range wide and tolerates
time shifts of +-1 % of the span, made for comparing different solvers. It passes a
SlowController with c1 = 10.5 instead of 10 and a dead zone 10 % wider (0 outliers, measured).
Here the FMU under test and the reference compute the same equations on the same inputs and
time grid, so the comparison is pointwise, with the tolerances of `tolerance_for`.
"""
from __future__ import annotations

import json
import math
import shutil
import subprocess
import textwrap
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

FOLDER = "extra/validation"
STEP = 1e-3                         # s, the reference's communication step
PLANT_STEPS = 300                   # 0.3 s of torque pulses
CLOSED_LOOP_SCENARIO = "practical_wAFA"
CLOSED_LOOP_STEPS = 500             # 0.5 s of closed loop at 1 ms
# (input, first step, end step (exclusive), N m): torque pulses on the communication grid, so
# that a held input reproduces them exactly. Joint pulses of both signs, overlapping, and one
# on the base (which changes the angular momentum).
PLANT_PULSES = (("tau1", 20, 100, 2.0), ("tau2", 40, 80, -1.0), ("tau0", 120, 160, 0.5),
                ("tau1", 180, 220, -2.0), ("tau2", 220, 280, 1.5))
MODELS = ("SpaceRobotPlant", "Reference", "SlowController", "FastController", "DeadZoneActuator")


@dataclass(frozen=True)
class Tolerance:
    """|y - y_ref| <= relative * max|y_ref| + absolute, per output (absolute in its unit)."""

    relative: float
    absolute: float
    tag: str
    reason: str

    def bound(self, reference: np.ndarray) -> float:
        return self.relative * float(np.max(np.abs(reference), initial=0.0)) + self.absolute

    def as_dict(self) -> dict:
        return {"relative": self.relative, "absolute": self.absolute, "reason": self.reason}


ROUND_OFF = Tolerance(1e-9, 1e-12, "round-off", (
    "the FMU under test computes the reference's equations on the same inputs, driven open loop "
    "(no feedback amplifies a difference), so only round-off separates them. Measured, compiled "
    "kernels against the numpy path: 1.6e-13 of max|ref| (plant, angular_momentum after 300 "
    "steps), 7e-16 (SlowController), 5e-16 (FastController), 0 (DeadZoneActuator, Reference); "
    "the SlowController at steps down to 1 ms / 100: 7.5e-13. 1e-9 leaves a factor > 1000 for "
    "another compiler, libm or BLAS, and is 7 orders of magnitude below what a changed parameter "
    "does (c1 = 12 instead of 10: 0.2 of max|tau_c|; b_r1 = 5.5 instead of 5: 1.3e-2 of max|tau1|). "
    "The absolute 1e-12 is the floor for outputs that are ~0 in the reference"))
PLANT_OTHER_STEP = Tolerance(2e-6, 1e-12, "integration error", (
    "the plant's RK4 substep follows from the communication step (h / ceil(h / h_max)), so at a "
    "step other than the reference's its outputs differ by the integration error of both runs: "
    "measured up to 3.1e-7 of max|ref| (dxi2_2, the top mode's rate) for steps 1 ms / m, "
    "m = 4 .. 100 (round-off only when the substep stays the same: m = 2, 3, 6, 9, 18); each run's "
    "error is at most about the reference's own (3.1e-7: its substep is within 1 % of h_max), so "
    "2e-6 leaves a factor 3 over their sum"))


def tolerance_for(model: str, same_step: bool) -> Tolerance:
    """The tolerance `validate` applies to `model`'s outputs. Only the plant's numbers depend on
    the step: the SlowController's update is exact for held inputs, the other FMUs are static
    (the FastController with its default reschedule_interval 0) or functions of time."""
    return PLANT_OTHER_STEP if model == "SpaceRobotPlant" and not same_step else ROUND_OFF


# ------------------------------------------------------------------------------ tables
@dataclass
class Table:
    """Signals on a time grid: `time` (n,), `values` (n, m) for `names`."""

    names: List[str]
    time: np.ndarray
    values: np.ndarray

    def column(self, name: str) -> np.ndarray:
        return self.values[:, self.names.index(name)]

    def to_csv(self) -> str:
        """`time` first, every value as repr (round-trips the double exactly)."""
        lines = [",".join(["time"] + self.names)]
        for t, row in zip(self.time, self.values):
            lines.append(",".join([repr(float(t))] + [repr(float(v)) for v in row]))
        return "\n".join(lines) + "\n"

    @classmethod
    def from_csv(cls, text: str, origin: str) -> "Table":
        lines = [line for line in text.splitlines() if line.strip()]
        if not lines or lines[0].split(",")[0].strip() != "time":
            raise ValueError(f"{origin}: not a reference table (the first column must be 'time')")
        names = [n.strip() for n in lines[0].split(",")[1:]]
        try:
            data = np.array([[float(x) for x in line.split(",")] for line in lines[1:]], dtype=float)
        except ValueError as exc:
            raise ValueError(f"{origin}: unreadable value ({exc})") from None
        data = data.reshape(len(lines) - 1, len(names) + 1)
        return cls(names, data[:, 0], data[:, 1:])


# ------------------------------------------------------------------------------ interface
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


# Parameters whose start value records the build, not the model: `compiled_kernels` starts true
# only where the build found a C compiler (the switch selects a path, changing no number beyond
# round-off), so FMUs built on two machines may differ there.
BUILD_DEPENDENT_STARTS = frozenset({"compiled_kernels"})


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
            if field == "start" and name in BUILD_DEPENDENT_STARTS:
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


# ------------------------------------------------------------------------------ driving an FMU
def read_fmu(path) -> object:
    """fmpy's model description of an FMI 2.0 co-simulation FMU, or an error naming the file."""
    from fmpy import read_model_description
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such FMU file")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"{path}: not an FMU (not a zip archive)")
    try:
        md = read_model_description(str(path))
    except Exception as exc:
        raise ValueError(f"{path}: not an FMU ({type(exc).__name__}: {exc})") from None
    if md.fmiVersion != "2.0" or md.coSimulation is None:
        raise ValueError(f"{path}: an FMI {md.fmiVersion} FMU without co-simulation: "
                         "only FMI 2.0 co-simulation FMUs can be validated")
    return md


class RunFailed(RuntimeError):
    """The FMU under test refused or failed a call; the message has its logged reason."""


def parse_parameters(md, assignments: Sequence[str]) -> Dict[str, object]:
    """`name=value` strings -> {parameter: typed value}, checked against the model description
    (a ValueError naming an unknown name, a variable that is no parameter, a value that is not
    of the parameter's type: the one check of every override, orchestrator/system.py
    `check_value`)."""
    from .system import SystemSpecError, check_value
    variables = {v.name: v for v in md.modelVariables}
    out = {}
    for text in assignments:
        name, sep, raw = text.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ValueError(f"--set {text!r}: expected name=value")
        v = variables.get(name)
        if v is None:
            known = ", ".join(k for k, x in variables.items() if x.causality == "parameter")
            raise ValueError(f"--set {text!r}: {md.modelName} has no parameter {name!r} (parameters: {known})")
        if v.causality != "parameter":
            raise ValueError(f"--set {text!r}: {name} is an {v.causality} of {md.modelName}, not a parameter")
        try:
            out[name] = check_value(md.modelName, name, raw, v.type)
        except SystemSpecError as exc:
            raise ValueError(f"--set {text!r}: {exc}") from None
    return out


class _Log:
    """FMI logger callback keeping each message (the FMUs name the variable and time)."""

    def __init__(self):
        from fmpy.fmi2 import fmi2CallbackLoggerTYPE
        self.messages: List[Tuple[int, str]] = []
        self.callback = fmi2CallbackLoggerTYPE(self._log)

    def _log(self, env, instance, status, category, message):
        self.messages.append((status, message.decode(errors="replace") if message else ""))

    def errors(self) -> List[str]:
        return [text for status, text in self.messages if status >= 2]

    def warnings(self) -> List[str]:
        return [text for status, text in self.messages if status == 1]


@dataclass
class Run:
    """What `run_fmu` read: `outputs` at each t_k after setting the inputs of t_k (the FMU's own
    semantics), and `after_step`, read right after doStep(t_k-1, h) with the inputs of t_k-1
    still set (row 0: as `outputs`), which is what a host that reads outputs only after doStep
    (fmpy.simulate_fmu, libcosim, Ecos) records at t_k."""

    outputs: Table
    after_step: Table
    warnings: List[str]


def run_fmu(path, md, inputs: Table, step: float, parameters: Optional[Mapping[str, object]] = None,
            substeps: int = 1) -> Run:
    """Drive the FMU on `inputs` in its own semantics and return its outputs on the same grid.

    At every row t_k: set the inputs of row k, read every output (direct feedthrough: for those
    inputs), then doStep(t_k, step) as `substeps` equal communication steps with the inputs
    held (not set again: a zero-order hold), and read the outputs once more (`Run.after_step`).
    Parameters are set in initialization mode, with the inputs of t_0. A refused call or an
    error logged by the FMU raises RunFailed with the FMU's message."""
    from fmpy import calloc, extract, free
    from fmpy.fmi2 import FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions
    variables = {v.name: v for v in md.modelVariables}
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    for name in inputs.names:
        if name not in variables or variables[name].causality != "input":
            raise RunFailed(f"in setup: the reference input {name!r} is not an input of this FMU")
    in_vr = [variables[n].valueReference for n in inputs.names]
    out_vr = [variables[n].valueReference for n in outputs]
    log = _Log()
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = log.callback
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    unzip = extract(str(path))
    try:
        slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                          instanceName=md.modelName)      # loads the FMU's binary for this platform
    except Exception as exc:
        shutil.rmtree(unzip, ignore_errors=True)
        raise RunFailed(f"loading its binary: {type(exc).__name__}: {exc}") from None
    values = np.empty((len(inputs.time), len(outputs)))
    after = np.empty_like(values)
    instantiated, where = False, "in fmi2Instantiate"
    try:
        slave.instantiate(callbacks=callbacks, loggingOn=True)
        instantiated = True
        categories = [c.name for c in md.logCategories if c.name.startswith("logStatus")]
        if categories:
            slave.setDebugLogging(True, categories)
        where = "in initialization"
        slave.setupExperiment(startTime=float(inputs.time[0]))
        slave.enterInitializationMode()
        for name, value in (parameters or {}).items():
            vr = [variables[name].valueReference]
            kind = variables[name].type
            if kind == "Boolean":
                slave.setBoolean(vr, [value])
            elif kind == "Integer":
                slave.setInteger(vr, [value])
            else:
                slave.setReal(vr, [float(value)])
        if in_vr:
            slave.setReal(in_vr, inputs.values[0].tolist())
        slave.exitInitializationMode()
        if log.errors():
            raise RunFailed(f"{where}: {log.errors()[-1]}")
        h = step / substeps
        for k, t in enumerate(inputs.time):
            where = f"at t={t!r}"
            if in_vr:
                slave.setReal(in_vr, inputs.values[k].tolist())
            values[k] = slave.getReal(out_vr)
            if k == len(inputs.time) - 1:
                break
            for j in range(substeps):
                slave.doStep(float(t) + j * h, h)
            after[k + 1] = slave.getReal(out_vr)
            if log.errors():
                raise RunFailed(f"{where}: {log.errors()[-1]}")
    except RunFailed:
        raise
    except Exception as exc:
        detail = log.errors()[-1] if log.errors() else f"{type(exc).__name__}: {exc}"
        raise RunFailed(f"{where}: {detail}") from None
    finally:
        if instantiated:
            try:
                slave.terminate()
            except Exception:       # after a failure terminate may be refused; free anyway
                pass
            slave.freeInstance()
        else:
            slave.freeLibrary()
        shutil.rmtree(unzip, ignore_errors=True)
    after[0] = values[0]
    return Run(Table(outputs, inputs.time.copy(), values), Table(outputs, inputs.time.copy(), after),
               list(dict.fromkeys(log.warnings())))


# ------------------------------------------------------------------------------ the inputs
def grid(n_steps: int) -> np.ndarray:
    """t_k = k * STEP, k = 0 .. n_steps (from the integer count, as our master does)."""
    return np.arange(n_steps + 1) * STEP


def plant_inputs(md) -> Table:
    """The plant's torque pulses (`PLANT_PULSES`), in the FMU's input order."""
    names = [v.name for v in md.modelVariables if v.causality == "input"]
    k = np.arange(PLANT_STEPS + 1)
    values = np.zeros((len(k), len(names)))
    for name, first, end, amplitude in PLANT_PULSES:
        values[(k >= first) & (k < end), names.index(name)] += amplitude
    return Table(names, grid(PLANT_STEPS), values)


def record_closed_loop(fmu_dir: Path) -> Tuple[Dict[str, Table], dict]:
    """Co-simulate `CLOSED_LOOP_SCENARIO` on the FMUs in fmu_dir for CLOSED_LOOP_STEPS steps
    of 1 ms (our master, Gauss-Seidel) and return every FMU's input history: model -> the
    values its inputs were set to at each t_k. Also what was run (for the readme)."""
    from . import scenarios
    from .loop import INSTANCES
    from .master import CoSimulation
    spec = scenarios.system_spec(scenarios.SCENARIOS[CLOSED_LOOP_SCENARIO], fmu_dir)
    sources = {}            # instance -> [(input, "src.output")]
    for c in spec.connections:
        sources.setdefault(c.dst, []).append((c.dst_var, f"{c.src}.{c.src_var}"))
    record = sorted({src for pairs in sources.values() for _, src in pairs})
    results = CoSimulation(spec, STEP, CLOSED_LOOP_STEPS * STEP, record=record, quiet=True).run()
    histories = {}
    for inst, pairs in sources.items():
        names = [name for name, _ in pairs]
        histories[INSTANCES[inst]] = Table(names, grid(CLOSED_LOOP_STEPS),
                                           np.column_stack([results[src] for _, src in pairs]))
    made = {"scenario": CLOSED_LOOP_SCENARIO, "master": "orchestrator.master.CoSimulation, gauss-seidel",
            "step": STEP, "stop_time": CLOSED_LOOP_STEPS * STEP, "parameters": spec.parameters}
    return histories, made


def _in_fmu_order(md, table: Table) -> Table:
    names = [v.name for v in md.modelVariables if v.causality == "input"]
    return Table(names, table.time, np.column_stack([table.column(n) for n in names]))


def dead_zone_sweep(md, t0_index: int) -> Table:
    """Rows after the closed loop that put each joint's tau_c + tau_f in every region of Eq. 21
    at the FMU's default widths b_l < 0 < b_r: 3 b_l, b_l - 1 ulp, b_l reached as tau_c alone
    and as (b_l - 1) + 1 (exact for the default +-5), b_l + 1 ulp, b_l / 2, 0, and the mirror
    images on the right; joint 2
    runs the sequence backwards. The base channel (no dead zone) gets a ramp of tau_c0 from -2 to
    2 N m and tau_f0 = 0.25. Every sequence is monotonic: no torque flips from row to row (the
    actuator would rightly warn about chatter)."""
    starts = {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter" and v.type == "Real"}
    names = [v.name for v in md.modelVariables if v.causality == "input"]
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
    return Table(names, time, np.column_stack([columns[name] for name in names]))


def regions(tau_c: np.ndarray, tau_f: np.ndarray, b_l: float, b_r: float) -> Dict[str, int]:
    """How many rows put tau_c + tau_f (the joint command, the default arrangement) in each
    region of Eq. 21."""
    s = tau_c + tau_f
    return {"left": int(np.sum(s < b_l)), "left boundary": int(np.sum(s == b_l)),
            "band": int(np.sum((s > b_l) & (s < b_r))), "right boundary": int(np.sum(s == b_r)),
            "right": int(np.sum(s > b_r))}


# ------------------------------------------------------------------------------ the reference
@dataclass
class Reference:
    """One FMU's reference: inputs, expected outputs (and, for a direct-feedthrough FMU, the
    outputs a host that reads only after doStep records), the shipped interface, how made."""

    model: str
    inputs: Table
    expected: Table
    after_step: Optional[Table]
    interface: dict
    made: dict

    @property
    def step(self) -> float:
        return float(self.made["step"])

    def files(self) -> Dict[str, str]:
        """File name -> text, as stored under extra/validation/ (and read by --reference DIR)."""
        m = self.model
        files = {f"{m}_in.csv": self.inputs.to_csv(), f"{m}_ref.csv": self.expected.to_csv()}
        if self.after_step is not None:
            files[f"{m}_ref_after_step.csv"] = self.after_step.to_csv()
        files.update({f"{m}_interface.json": json.dumps(self.interface, indent=1) + "\n",
                      f"{m}_reference.json": json.dumps(self.made, indent=1) + "\n", "README.md": readme(self)})
        return files

    @classmethod
    def load(cls, model: str, read: Callable[[str], Optional[str]], origin: str) -> "Reference":
        """From the files of `model`; read(name) gives a file's text or None."""
        texts = {}
        for kind in ("in.csv", "ref.csv", "ref_after_step.csv", "interface.json", "reference.json"):
            name = f"{model}_{kind}"
            texts[kind] = read(name)
            if texts[kind] is None and kind != "ref_after_step.csv":
                raise FileNotFoundError(f"{origin}: no {name}")
        try:
            shipped, made = json.loads(texts["interface.json"]), json.loads(texts["reference.json"])
        except json.JSONDecodeError as exc:
            raise ValueError(f"{origin}: unreadable JSON ({exc})") from None
        table = lambda kind: Table.from_csv(texts[kind], f"{origin}/{model}_{kind}")
        inputs, expected = table("in.csv"), table("ref.csv")
        after = table("ref_after_step.csv") if texts["ref_after_step.csv"] is not None else None
        for kind, t in (("ref.csv", expected), ("ref_after_step.csv", after)):
            if t is not None and not np.array_equal(t.time, inputs.time):
                raise ValueError(f"{origin}: {model}_{kind} is not on the time grid of {model}_in.csv")
        return cls(model, inputs, expected, after, shipped, made)


def _code_version() -> dict:
    """What made the references: the versions of Python and the libraries (orchestrator/runs.py
    `versions`) without the git commit; `attach_references` adds the five FMUs' GUIDs, which are
    digests of their content (fmus/build.py `content_guid`). Never the commit or the state of the
    checkout: an FMU's bytes depend on its content alone (the same sources give the same FMU in
    any clone, at any commit; the build cache and the sweep's point cache rely on it)."""
    from .runs import versions
    return {k: v for k, v in versions().items() if k != "git"}


def make_reference(path: Path, md, inputs: Table, signal: str, source: dict, code: dict) -> Reference:
    """Run the FMU at its default parameters on its numpy path (`compiled_kernels` false when it
    has the switch) on `inputs`, and describe how."""
    names = {v.name for v in md.modelVariables if v.causality == "parameter"}
    path_switch = {"compiled_kernels": False} if "compiled_kernels" in names else {}
    run = run_fmu(path, md, inputs, STEP, path_switch)
    feedthrough = any(u.dependencies for u in md.outputs)
    shipped = interface(md)
    defaults = {v["name"]: v["start"] for v in shipped["variables"] if v["causality"] == "parameter"}
    made = {"model": md.modelName, "guid": md.guid, "step": STEP, "start_time": float(inputs.time[0]),
            "stop_time": float(inputs.time[-1]), "rows": len(inputs.time), "inputs": signal,
            "input_source": source, "parameters": {**defaults, **path_switch},
            "outputs": "read at t_k after setting the inputs of row k, before doStep(t_k, step)",
            "tolerance": tolerance_for(md.modelName, True).as_dict(),
            "tolerance_at_other_steps": tolerance_for(md.modelName, False).as_dict(), "code": code,
            "warnings_logged": run.warnings}
    if feedthrough:
        made["outputs_after_step"] = ("read right after doStep(t_k-1, step), the inputs of row k-1 still set, "
                                      "labelled t_k (row 0: after initialization with the inputs of row 0)")
    return Reference(md.modelName, inputs, run.outputs, run.after_step if feedthrough else None, shipped, made)


def readme(ref: Reference) -> str:
    """The short readme that goes with the files."""
    m, made = ref.model, ref.made
    tol, code, h = made["tolerance"], made["code"], made["step"]
    switch = (" on its numpy reference path (`compiled_kernels` = false)"
              if "compiled_kernels" in made["parameters"] else "")
    if ref.after_step is not None:
        after_row = (f"| `{m}_ref_after_step.csv` | the outputs read right after doStep(t_k-1, {h}) with the "
                     f"inputs of row k-1 still set, labelled t_k: what a host that reads outputs only after "
                     f"doStep records |\n")
        hosts = (f"A host that reads outputs only after doStep (fmpy.simulate_fmu, libcosim's observers, Ecos) "
                 f"records at t_k this direct-feedthrough FMU's outputs for the inputs of row k-1: compare "
                 f"its results with `{m}_ref_after_step.csv`, same tolerance.")
    else:
        after_row = ""
        hosts = (f"This FMU's outputs do not depend on its inputs at the same instant, so a host that reads "
                 f"outputs only after doStep (fmpy.simulate_fmu, libcosim, Ecos) compares with `{m}_ref.csv` directly.")
    warned = "".join(f"\nWhile these results were made the FMU logged this warning (docs/validation.md says "
                     f"what it means here): {w}\n" for w in made["warnings_logged"])
    return f"""# Reference results of the {m} FMU

| file | what |
|---|---|
| `{m}_in.csv` | inputs at t_k = k * {h} s, k = 0 .. {made['rows'] - 1}: `time`, then each input |
| `{m}_ref.csv` | expected outputs: `time`, then every output, read at t_k **after setting the inputs of row k** and before doStep(t_k, {h}) |
{after_row}| `{m}_interface.json` | the model description's interface as built (variables, value references, causalities, variabilities, types, units, parameter start values, output dependencies) |
| `{m}_reference.json` | how they were made, machine-readable, with the tolerances |

Inputs: {made['inputs']}

Expected outputs: this FMU at its default parameters{switch}, built by spacerobot-fmi
{code.get('spacerobot-fmi')} (GUID {made['guid']}, a digest of the FMU's content) with Python
{code.get('python')}, numpy {code.get('numpy')}, scipy {code.get('scipy')}, fmpy {code.get('fmpy')}.
Full precision: every value is the shortest text that reads back as the same double.

Use: `spacerobot validate {m}.fmu` (spacerobot-fmi; `--reference DIR` reads these files from
DIR). In another tool: at each t_k set the inputs of row k, hold them over the step (no
interpolation), read the outputs, then call doStep(t_k, {h}). Pass when every output has
|y - y_ref| <= {tol['relative']:g} * max|y_ref| + {tol['absolute']:g} at every row. Why: {tol['reason']}.
{hosts}
{warned}"""


def attach(path: Path, files: Mapping[str, str]) -> None:
    """Append `files` to the FMU under extra/validation/ (the entries it has stay byte-identical
    and in order); refuse an FMU that already carries references."""
    with zipfile.ZipFile(path, "a", compression=zipfile.ZIP_DEFLATED) as zf:
        present = [n for n in zf.namelist() if n.startswith(FOLDER + "/")]
        if present:
            raise ValueError(f"{path} already carries reference results ({present[0]}): rebuild it")
        for name, text in files.items():
            zf.writestr(f"{FOLDER}/{name}", text)


def attach_references(fmu_dir, quiet: bool = False, code: Optional[dict] = None) -> Dict[str, Reference]:
    """Generate every FMU's reference (the closed-loop recording first, on the FMUs as built),
    append it to the FMU, then check the FMU: it loads, `fmpy validate` is clean and it passes
    its own reference on its default path. Called by `spacerobot build` (orchestrator/runs.py),
    which passes the code version it keys its build cache on (default `_code_version()`)."""
    fmu_dir = Path(fmu_dir)
    paths = {m: fmu_dir / f"{m}.fmu" for m in MODELS}
    mds = {m: read_fmu(p) for m, p in paths.items()}
    histories, loop = record_closed_loop(fmu_dir)
    code = {**(code if code is not None else _code_version()), "fmus": {m: mds[m].guid for m in MODELS}}
    loop_text = (f"the input history recorded at every 1 ms step of a closed-loop co-simulation of "
                 f"{CLOSED_LOOP_SCENARIO} (our master, Gauss-Seidel) from t = 0 to "
                 f"{CLOSED_LOOP_STEPS * STEP:g} s: the initial transient and the hunting about the set-point")
    pulses = ", ".join(f"{name} = {a:g} N m for t in [{first * STEP:g}, {end * STEP:g}) s"
                       for name, first, end, a in PLANT_PULSES)
    actuator = _in_fmu_order(mds["DeadZoneActuator"], histories["DeadZoneActuator"])
    sweep = dead_zone_sweep(mds["DeadZoneActuator"], len(actuator.time))
    actuator = Table(actuator.names, np.concatenate([actuator.time, sweep.time]),
                     np.vstack([actuator.values, sweep.values]))
    plan = {
        "SpaceRobotPlant": (plant_inputs(mds["SpaceRobotPlant"]),
                            f"rectangular torque pulses from Table 1's q(0) at rest, held over each step: "
                            f"{pulses}, otherwise 0", {"signal": "PLANT_PULSES in orchestrator/validation.py"}),
        "Reference": (Table([], grid(CLOSED_LOOP_STEPS), np.zeros((CLOSED_LOOP_STEPS + 1, 0))),
                      "none (the FMU has no inputs; the file holds the time grid)", {}),
        "SlowController": (_in_fmu_order(mds["SlowController"], histories["SlowController"]), loop_text, loop),
        "FastController": (_in_fmu_order(mds["FastController"], histories["FastController"]), loop_text, loop),
        "DeadZoneActuator": (actuator, loop_text + f"; then {len(sweep.time)} rows sweeping each joint's "
                             "tau_c + tau_f through every region of Eq. 21 at the default widths: 3 b_l, "
                             "b_l - 1 ulp, b_l (as tau_c alone and as (b_l - 1) + 1), b_l + 1 ulp, b_l/2, 0 and "
                             "the mirror images on the right (dead_zone_sweep in orchestrator/validation.py)",
                             loop),
    }
    refs = {m: make_reference(paths[m], mds[m], inputs, signal, source, code)
            for m, (inputs, signal, source) in plan.items()}
    for m, ref in refs.items():
        attach(paths[m], ref.files())
    for m, path in paths.items():
        report = validate(path, out=None)
        if not report.passed:
            raise SystemExit(f"{path.name} fails its own reference:\n" + "\n".join(report.lines))
        if not quiet:
            print(f"reference {path.name}: {len(refs[m].inputs.time)} points, {len(refs[m].expected.names)} "
                  f"outputs, in {FOLDER}/; the FMU passes it")
    return refs


# ------------------------------------------------------------------------------ validate
@dataclass
class OutputCheck:
    """One output against the reference: worst |y - y_ref| (inf if not finite), where, bound."""

    name: str
    worst: float
    at: float
    bound: float
    passed: bool
    floor: bool         # the absolute term dominates the bound (the reference is ~0)


@dataclass
class Report:
    """The verdict, the printed lines, and the comparison of every output."""

    passed: bool
    lines: List[str]
    checks: List[OutputCheck]


def compare_outputs(result: Table, expected: Table, tol: Tolerance) -> List[OutputCheck]:
    """Every expected output against the result at the same rows."""
    checks = []
    for name in expected.names:
        want = expected.column(name)
        dev = np.abs(result.column(name) - want)
        dev = np.where(np.isfinite(dev), dev, np.inf)
        i = int(np.argmax(dev))
        bound = tol.bound(want)
        checks.append(OutputCheck(name, float(dev[i]), float(expected.time[i]), bound, bool(np.all(dev <= bound)),
                                  tol.relative * float(np.max(np.abs(want), initial=0.0)) < tol.absolute))
    return checks


def load_reference(path: Path, md, reference_dir: Optional[Path]) -> Tuple[Reference, str]:
    """The FMU's reference from `reference_dir` when given, else from its extra/validation/."""
    model, path = md.modelName, Path(path)
    if reference_dir is not None:
        reference_dir = Path(reference_dir)
        if not reference_dir.is_dir():
            raise FileNotFoundError(f"--reference {reference_dir}: no such directory")
        read = lambda name: (reference_dir / name).read_text() if (reference_dir / name).is_file() else None
        return Reference.load(model, read, str(reference_dir)), str(reference_dir)
    with zipfile.ZipFile(path) as zf:
        texts = {n[len(FOLDER) + 1:]: zf.read(n).decode() for n in zf.namelist() if n.startswith(FOLDER + "/")}
    if not texts:
        raise ValueError(f"{path} carries no reference results ({FOLDER}/ is missing: built without them, "
                         f"or a tool dropped extra/); pass --reference DIR with {model}_in.csv, {model}_ref.csv, "
                         f"{model}_interface.json and {model}_reference.json")
    return Reference.load(model, texts.get, f"{path.name}:{FOLDER}"), f"{FOLDER}/ in the FMU"


def reference_gaps(md, ref: Reference) -> List[str]:
    """What the reference lacks to check every output of the model description: a column of
    <Model>_ref.csv and, when the FMU has direct feedthrough (or the reference says it was made
    with them), the after-step file and each of its columns. One line each (empty: complete)."""
    m = ref.model
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    gaps = []
    missing = [n for n in outputs if n not in ref.expected.names]
    if missing:
        gaps.append(f"{m}_ref.csv has no column for the output(s) {', '.join(missing)}")
    needs_after = "outputs_after_step" in ref.made or any(u.dependencies for u in md.outputs)
    if ref.after_step is None:
        if needs_after:
            gaps.append(f"{m}_ref_after_step.csv is missing (the FMU has direct feedthrough: its reference "
                        f"includes the outputs read right after each doStep)")
    else:
        missing = [n for n in outputs if n not in ref.after_step.names]
        if missing:
            gaps.append(f"{m}_ref_after_step.csv has no column for the output(s) {', '.join(missing)}")
    return gaps


def substeps_for(step: Optional[float], reference_step: float) -> int:
    """How many communication steps of `step` make one reference step (it must divide it)."""
    if step is None:
        return 1
    if not (step > 0 and math.isfinite(step)):
        raise ValueError(f"--step {step!r}: must be > 0")
    m = reference_step / step
    if round(m) < 1 or abs(m - round(m)) > 1e-9 * m:
        raise ValueError(f"--step {step!r}: must divide the reference's step {reference_step!r} "
                         f"(the inputs change at every reference point)")
    return int(round(m))


def validate(fmu, sets: Sequence[str] = (), step: Optional[float] = None, reference_dir=None,
             out: Optional[Callable[[str], None]] = print) -> Report:
    """Run the FMU on its reference inputs (fmpy's FMU2Slave, `run_fmu`) with the `name=value`
    parameters `sets`, at communication step `step` (default the reference's; it must divide
    it), compare every output with the reference, the model description with the shipped
    interface, and run `fmpy validate`. Each line of the report goes to `out` as it comes."""
    from fmpy.validation import validate_fmu
    path = Path(fmu)
    md = read_fmu(path)
    if md.modelName not in MODELS:
        raise ValueError(f"{path}: model {md.modelName!r} is not one of ours ({', '.join(MODELS)})")
    parameters = parse_parameters(md, sets)
    ref, origin = load_reference(path, md, reference_dir)
    m = substeps_for(step, ref.step)
    lines: List[str] = []

    def say(text=""):
        lines.append(text)
        if out is not None:
            out(text)

    say(f"{md.modelName}: {path}")
    say(f"reference: {origin}, {len(ref.inputs.time)} points every {ref.step:g} s "
        f"(git {ref.made.get('code', {}).get('git', '?')}, default parameters)")
    if parameters:
        say("parameters set: " + ", ".join(f"{k}={v}" for k, v in parameters.items())
            + ("" if set(parameters) <= {"compiled_kernels"} else
               "  (the reference is for the defaults: a changed value is expected to fail)"))
    if m > 1:
        say(f"communication step {ref.step / m:g} s: {m} steps per reference step, the inputs held over them")
    problems = validate_fmu(str(path))
    say("fmpy validate: " + ("clean" if not problems else f"{len(problems)} problem(s)"))
    for p in problems:
        say(f"  {p}")
    mismatches = compare_interface(ref.interface, interface(md))
    say("model description: " + (f"as shipped ({len(ref.interface['variables'])} variables: names, value "
                                 "references, types, causalities, variabilities, units, parameter starts, "
                                 "output dependencies)" if not mismatches
                                 else f"{len(mismatches)} difference(s) from the shipped interface"))
    for p in mismatches:
        say(f"  {p}")
    gaps = reference_gaps(md, ref)
    say("reference files: " + ("every output in each" if not gaps else f"{len(gaps)} problem(s)"))
    for g in gaps:
        say(f"  {g}")
    tol = tolerance_for(md.modelName, m == 1)
    checks, after, failure, run = [], [], None, None
    try:
        run = run_fmu(path, md, ref.inputs, ref.step, parameters, substeps=m)
        missing = [n for n in ref.expected.names if n not in run.outputs.names]
        if missing:
            failure = f"outputs missing from this FMU: {', '.join(missing)}"
        else:
            checks = compare_outputs(run.outputs, ref.expected, tol)
            if ref.after_step is not None:
                after = compare_outputs(run.after_step, ref.after_step, tol)
    except RunFailed as exc:
        failure = f"the FMU failed {exc}"
    if checks:
        say(f"outputs at t_k after setting the inputs of t_k, each within {tol.relative:g} * max|y_ref| + "
            f"{tol.absolute:g} ({tol.tag}):")
        say(textwrap.fill(f"why: {tol.reason}", width=100, initial_indent="  ", subsequent_indent="    "))
        width = max(len(c.name) for c in checks)
        for c in checks:
            where = f"at t={c.at:<8.6g}" if c.worst > 0 else " " * 13
            verdict = "pass" if c.passed else f"FAIL ({c.worst / c.bound:.2g} x tolerance)"
            say(f"  {c.name:<{width}}  worst {c.worst:<9.3g} {where}  tolerance {c.bound:<9.3g} "
                f"{'(absolute floor)' if c.floor else f'({tol.tag})':<19}  {verdict}")
    if after:
        bad = [c.name for c in after if not c.passed]
        say(f"outputs right after each doStep ({ref.model}_ref_after_step.csv, what fmpy.simulate_fmu, libcosim "
            f"and Ecos record): " + (f"all {len(after)} within tolerance, worst "
                                     f"{max(c.worst / c.bound for c in after):.2g} of it" if not bad
                                     else f"FAIL: {', '.join(bad)}"))
    if run is not None and run.warnings:
        say("the FMU logged (warnings do not change the verdict):")
        for w in run.warnings:
            say(textwrap.fill(w, width=100, initial_indent="  ", subsequent_indent="    "))
    if failure:
        say(failure)
    failed = [c.name for c in checks if not c.passed]
    failed_after = [c.name for c in after if not c.passed]
    why = gaps + ([failure] if failure else []) + ([f"outputs out of tolerance: {', '.join(failed)}"] if failed else []) \
        + ([f"after-step outputs out of tolerance: {', '.join(failed_after)}"] if failed_after else []) \
        + (["the model description differs from the shipped one"] if mismatches else []) \
        + (["fmpy validate found problems"] if problems else [])
    if why:
        say(f"FAIL: {md.modelName}: " + "; ".join(why))
    else:
        say(f"PASS: {md.modelName}: all {len(checks)} outputs within tolerance, model description as shipped, "
            f"fmpy validate clean")
    return Report(not why, lines, checks)


def cmd_validate(args):
    """`spacerobot validate`: the report on stdout; exit status 1 unless it passes."""
    report = validate(args.fmu, args.set, args.step, args.reference)
    if not report.passed:
        raise SystemExit(1)


def register(subparsers):
    """The `validate` command (orchestrator/cli.py)."""
    p = subparsers.add_parser("validate", help="run an FMU on its reference inputs, compare its outputs, model "
                                               "description and fmpy validate with the shipped reference")
    p.add_argument("fmu", help="an FMU file (ours, or one that went through another tool)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="set an FMU parameter (Real, Integer, Boolean true/false; repeatable)")
    p.add_argument("--step", type=float, help="communication step in s; must divide the reference's step "
                                              "(default: the reference's own, 1 ms); inputs held in between")
    p.add_argument("--reference", metavar="DIR", help="read <Model>_in.csv, _ref.csv, _ref_after_step.csv, "
                                                      "_interface.json, _reference.json from DIR instead of the "
                                                      "FMU's extra/validation/")
    p.set_defaults(func=cmd_validate)
