"""A fixed-step co-simulation master on fmpy's FMU2Slave (FMPy itself runs one FMU at a time).

The loop reads top to bottom, like FMPy's simulateCS:

    instantiate every FMU, apply parameters, initialize
    for k = 0 .. n-1:   t = start + k h  (time from an integer count, never accumulated)
        Gauss-Seidel: in dependency order, set each FMU's inputs from the outputs already
                      computed at t and read its outputs (direct feedthrough: tau(t_k) is
                      made from y(t_k) with no extra delay);
        Jacobi:       read every output (feedthrough outputs from the inputs of t_{k-1}),
                      then set every input: each feedthrough link is delayed by one step
                      (at t0 the chain is resolved as in Gauss-Seidel: consistent initial values);
        record every `decimation`-th point; doStep every FMU over [t, t + h]
    terminate and free every FMU (also on error)

Values are resolved to value references once; each step does one batched fmi2SetReal and one
fmi2GetReal per FMU into preallocated numpy buffers, through fmpy's raw ctypes functions (no
per-step list building or lookups). Only the outputs that feed a connection are read every step;
outputs that are only recorded are read at recording steps (every `decimation`-th). An FMU
failure stops the run with a message naming the instance, the FMI function, its status and the
time; the results up to there are kept.
"""
from __future__ import annotations

import ctypes
import math
import shutil
import sys
import time as _time
from collections import deque
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, \
    fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE
from fmpy import calloc, free

from .system import SystemSpec

STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}
ALGORITHMS = ("gauss-seidel", "jacobi")


class CoSimulationError(RuntimeError):
    """A run that could not go on; `results` holds what was computed up to there."""

    def __init__(self, message: str, results: Optional["Results"] = None):
        super().__init__(message)
        self.results = results


class ConfigurationError(CoSimulationError, ValueError):
    """A run refused before it starts (bad step, stop time, algorithm, decimation): a ValueError
    as before, and a CoSimulationError, so that callers reporting those print one line."""


@dataclass
class Results:
    """Recorded trajectories: `time` (n,), `values` (n, m) for the `names` (instance.variable)."""

    names: List[str]
    time: np.ndarray
    values: np.ndarray
    metadata: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[:, self.names.index(name)]

    def to_csv(self, path):
        header = "time," + ",".join(self.names)
        np.savetxt(path, np.column_stack([self.time, self.values]), delimiter=",", header=header,
                   comments="", fmt="%.17g")

    @classmethod
    def from_csv(cls, path) -> "Results":
        with open(path) as f:
            names = f.readline().strip().split(",")[1:]
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        return cls(names, data[:, 0], data[:, 1:])


class _Logger:
    """FMI logger callback: keeps the last messages of every instance, prints warnings and
    errors to stderr (the FMU names the variable or parameter at fault)."""

    def __init__(self, quiet: bool = False):
        self.messages: Dict[str, deque] = {}
        self.n_errors: Dict[str, int] = {}
        self.quiet = quiet
        self.callback = fmi2CallbackLoggerTYPE(self._log)

    def _log(self, env, instance, status, category, message):
        name = instance.decode(errors="replace") if instance else "?"
        text = message.decode(errors="replace") if message else ""
        self.messages.setdefault(name, deque(maxlen=20)).append((status, text))
        if status >= 3:
            self.n_errors[name] = self.n_errors.get(name, 0) + 1
        if status >= 1 and not self.quiet:
            print(f"[{STATUS.get(status, status)}] {name}: {text}", file=sys.stderr)

    def last_error(self, instance: str) -> str:
        for status, text in reversed(self.messages.get(instance, ())):
            if status >= 2:
                return text.strip().splitlines()[-1] if text.strip() else text
        return ""


class _Instance:
    """One FMU instance with its batched value references and buffers."""

    def __init__(self, name: str, path: str, logger: _Logger):
        self.name = name
        self.path = path
        self.md = read_model_description(path)
        self.unzip = extract(path)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip,
                               modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = logger.callback
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._callbacks = callbacks
        self.instantiated = False
        self.fatal = False
        self.feedthrough = any(u.dependencies for u in self.md.outputs)
        self.outputs = [u.variable.name for u in self.md.outputs]

    def instantiate(self):
        self.slave.instantiate(callbacks=self._callbacks, loggingOn=True)
        self.instantiated = True
        # pythonfmu forwards messages only with debug logging on: ask for the status categories
        # (warnings and errors, which name the variable and time), not for chatter.
        categories = [c.name for c in self.md.logCategories if c.name.startswith("logStatus")]
        self.slave.setDebugLogging(True, categories)
        f = self.slave._functions
        self._set = f["fmi2SetReal"]
        self._get = f["fmi2GetReal"]
        self._step = f["fmi2DoStep"]
        self._component = self.slave.component

    def vr(self, name: str) -> int:
        try:
            return self.vars[name].valueReference
        except KeyError:
            raise KeyError(f"{self.name}: no variable {name!r} in {self.path}") from None

    def prepare_io(self, inputs: Sequence[str], outputs: Sequence[str], record_only: Sequence[str] = ()):
        """Batched value references and buffers: `outputs` are read every step (they feed
        connections), `record_only` only at recording steps (e.g. the plant's energy)."""
        self.in_names, self.out_names, self.rec_names = list(inputs), list(outputs), list(record_only)
        self.in_vr, self.in_buf, self.in_ptr, self.n_in = self._buffers(inputs)
        self.out_vr, self.out_buf, self.out_ptr, self.n_out = self._buffers(outputs)
        self.rec_vr, self.rec_buf, self.rec_ptr, self.n_rec = self._buffers(record_only)

    def _buffers(self, names):
        vr = (ctypes.c_uint * max(1, len(names)))(*[self.vr(n) for n in names])
        buf = np.zeros(max(1, len(names)))
        return vr, buf, buf.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), len(names)

    def free(self):
        try:
            if self.instantiated:
                if not self.fatal:      # after fmi2Fatal only fmi2FreeInstance is allowed
                    try:
                        self.slave.terminate()
                    except Exception:
                        pass
                self.slave.freeInstance()
        finally:
            self.instantiated = False
            shutil.rmtree(self.unzip, ignore_errors=True)


def _call(inst: _Instance, what: str, status: int, t: float, logger: _Logger, ok=(0, 1)):
    if status not in ok:
        if status == 4:
            inst.fatal = True
        detail = logger.last_error(inst.name)
        raise CoSimulationError(f"{inst.name}: {what} returned {STATUS.get(status, status)} at t={t:.9g}"
                                + (f": {detail}" if detail else ""))


def execution_order(spec: SystemSpec, instances: Dict[str, _Instance]) -> List[str]:
    """Order for Gauss-Seidel: FMUs without direct feedthrough first (their outputs at t are
    known), then a topological order of the direct-feedthrough graph (src before dst when a
    connection feeds an input on which an output of dst depends). A cycle is refused, naming it."""

    def feeds_output(inst: _Instance, input_name: str) -> bool:
        var = inst.vars[input_name]
        return any(u.dependencies is None or var in u.dependencies for u in inst.md.outputs)

    upstream: Dict[str, set] = {n: set() for n in spec.components}
    for c in spec.connections:
        if instances[c.dst].feedthrough and instances[c.src].feedthrough and feeds_output(instances[c.dst], c.dst_var):
            upstream[c.dst].add(c.src)
    order: List[str] = []
    state: Dict[str, str] = {}

    def visit(n: str, path: List[str]):
        if state.get(n) == "done":
            return
        if state.get(n) == "active":
            cycle = path[path.index(n):] + [n]
            raise CoSimulationError("cycle of direct feedthrough between FMUs: " + " -> ".join(cycle))
        state[n] = "active"
        for m in sorted(upstream[n]):
            visit(m, path + [n])
        state[n] = "done"
        order.append(n)

    for n in spec.components:
        if instances[n].feedthrough:
            visit(n, [])
    return [n for n in spec.components if not instances[n].feedthrough] + order


class CoSimulation:
    """Run `spec` with a fixed communication step. See the module docstring."""

    def __init__(self, spec: SystemSpec, step: float, stop_time: float, start_time: float = 0.0,
                 algorithm: str = "gauss-seidel", record: Optional[Sequence[str]] = None,
                 decimation: int = 1, progress: bool = False, quiet: bool = False):
        if algorithm not in ALGORITHMS:
            raise ConfigurationError(f"algorithm={algorithm!r}: must be one of {ALGORITHMS}")
        if not (step > 0 and math.isfinite(step)):
            raise ConfigurationError(f"step={step!r}: must be > 0")
        n = (stop_time - start_time) / step
        self.n_steps = int(round(n))
        if self.n_steps < 1 or abs(n - self.n_steps) > 1e-9 * max(1.0, n):
            raise ConfigurationError(f"step {step!r} does not divide the time span [{start_time}, {stop_time}] "
                             f"({n:.6g} steps): choose a step that does")
        if int(decimation) < 1:
            raise ConfigurationError(f"decimation={decimation!r}: must be >= 1")
        self.spec, self.step, self.start_time, self.stop_time = spec, float(step), float(start_time), float(stop_time)
        self.algorithm, self.record, self.decimation = algorithm, record, int(decimation)
        self.progress, self.quiet = progress, quiet
        self.timing: Dict[str, float] = {}

    @staticmethod
    def _read(inst: _Instance, off: int, roff: int, values: np.ndarray, recording: bool, t: float, logger):
        """One fmi2GetReal of the exchanged outputs; at recording steps one more of the
        record-only outputs."""
        if inst.n_out:
            _call(inst, "fmi2GetReal", inst._get(inst._component, inst.out_vr, inst.n_out, inst.out_ptr), t, logger)
            values[off:off + inst.n_out] = inst.out_buf[: inst.n_out]
        if recording and inst.n_rec:
            _call(inst, "fmi2GetReal", inst._get(inst._component, inst.rec_vr, inst.n_rec, inst.rec_ptr), t, logger)
            values[roff:roff + inst.n_rec] = inst.rec_buf[: inst.n_rec]

    def run(self) -> Results:
        spec = self.spec
        logger = _Logger(quiet=self.quiet)
        instances: Dict[str, _Instance] = {}
        results = None
        t = self.start_time
        wall0 = _time.perf_counter()
        try:
            for name, path in spec.components.items():
                instances[name] = _Instance(name, str(path), logger)
            spec.check(instances)
            order = execution_order(spec, instances)
            self.order = order
            # Outputs that feed a connection are read every step; outputs only recorded are
            # read at recording steps; the others never. Each FMU's values sit contiguously in
            # one global buffer: [exchanged..., record-only...].
            all_outputs = {(n, var) for n in order for var in instances[n].outputs}
            record = sorted(all_outputs, key=lambda r: (order.index(r[0]), instances[r[0]].outputs.index(r[1]))) \
                if self.record is None else [tuple(r.split(".", 1)) for r in self.record]
            for r in record:
                if r not in all_outputs:
                    raise CoSimulationError(f"cannot record {'.'.join(r)}: not an output of the system")
            exchanged = {(c.src, c.src_var) for c in spec.connections}
            recorded = set(record)
            out_index: Dict[Tuple[str, str], int] = {}
            offsets, rec_offsets = {}, {}
            for n in order:
                inst = instances[n]
                ex = [v for v in inst.outputs if (n, v) in exchanged]
                ro = [v for v in inst.outputs if (n, v) in recorded and (n, v) not in exchanged]
                offsets[n] = len(out_index)
                for v in ex:
                    out_index[(n, v)] = len(out_index)
                rec_offsets[n] = len(out_index)
                for v in ro:
                    out_index[(n, v)] = len(out_index)
                conns = [c for c in spec.connections if c.dst == n]
                inst.prepare_io([c.dst_var for c in conns], ex, ro)
            values = np.zeros(len(out_index))
            sources = {n: np.array([out_index[(c.src, c.src_var)] for c in spec.connections if c.dst == n], dtype=int)
                       for n in order}
            rec_idx = np.array([out_index[r] for r in record], dtype=int)
            n_rec = self.n_steps // self.decimation + 1
            times = np.empty(n_rec)
            data = np.empty((n_rec, len(rec_idx)))
            results = Results([".".join(r) for r in record], times[:0], data[:0])

            # --- instantiate, parameters, initialize
            for n in order:
                inst = instances[n]
                inst.instantiate()
                inst.slave.setupExperiment(startTime=self.start_time)
                inst.slave.enterInitializationMode()
                params = spec.parameters.get(n, {})
                reals = {k: v for k, v in params.items() if inst.vars[k].type == "Real"}
                others = {k: v for k, v in params.items() if inst.vars[k].type != "Real"}
                if reals:
                    inst.slave.setReal([inst.vr(k) for k in reals], [float(v) for v in reals.values()])
                for k, v in others.items():
                    if inst.vars[k].type == "Integer":
                        inst.slave.setInteger([inst.vr(k)], [int(v)])
                    else:
                        inst.slave.setBoolean([inst.vr(k)], [bool(v)])
            for n in order:
                errors = logger.n_errors.get(n, 0)
                try:
                    instances[n].slave.exitInitializationMode()
                except Exception as exc:
                    instances[n].fatal = getattr(exc, "status", None) == 4   # then only fmi2FreeInstance
                    raise CoSimulationError(f"{n}: initialization failed: {logger.last_error(n) or exc}") from None
                if logger.n_errors.get(n, 0) > errors:
                    # our FMUs refuse invalid parameters by an error log (pythonfmu could only say fmi2Fatal)
                    raise CoSimulationError(f"{n}: initialization failed: {logger.last_error(n)}")

            # --- the loop
            h, gs = self.step, self.algorithm == "gauss-seidel"
            plan = [(instances[n], sources[n], offsets[n], rec_offsets[n]) for n in order]
            k_rec = 0
            t_io = t_step = 0.0
            next_report = 0.1
            for k in range(self.n_steps + 1):
                t = self.start_time + k * h
                t0 = _time.perf_counter()
                recording = k % self.decimation == 0
                if gs or k == 0:
                    # (Jacobi too at t0: consistent initial values through the chain, so that no
                    # FMU starts from the start values of unconnected inputs)
                    # outputs known at t first (no feedthrough), then the algebraic chain in
                    # dependency order, then the inputs of the FMUs without feedthrough
                    for inst, src, off, roff in plan:
                        if inst.feedthrough and inst.n_in:
                            np.take(values, src, out=inst.in_buf[: inst.n_in])
                            _call(inst, "fmi2SetReal", inst._set(inst._component, inst.in_vr, inst.n_in, inst.in_ptr), t, logger)
                        self._read(inst, off, roff, values, recording, t, logger)
                    for inst, src, off, roff in plan:
                        if not inst.feedthrough and inst.n_in:
                            np.take(values, src, out=inst.in_buf[: inst.n_in])
                            _call(inst, "fmi2SetReal", inst._set(inst._component, inst.in_vr, inst.n_in, inst.in_ptr), t, logger)
                else:
                    for inst, src, off, roff in plan:
                        self._read(inst, off, roff, values, recording, t, logger)
                    for inst, src, off, roff in plan:
                        if inst.n_in:
                            np.take(values, src, out=inst.in_buf[: inst.n_in])
                            _call(inst, "fmi2SetReal", inst._set(inst._component, inst.in_vr, inst.n_in, inst.in_ptr), t, logger)
                if recording:
                    times[k_rec] = t
                    np.take(values, rec_idx, out=data[k_rec])
                    k_rec += 1
                    results.time, results.values = times[:k_rec], data[:k_rec]
                if k == self.n_steps:
                    break
                t1 = _time.perf_counter()
                for inst, _, _, _ in plan:
                    _call(inst, "fmi2DoStep", inst._step(inst._component, t, h, 1), t, logger)
                t2 = _time.perf_counter()
                t_io += t1 - t0
                t_step += t2 - t1
                if self.progress and (k + 1) / self.n_steps >= next_report:
                    print(f"  {100 * (k + 1) / self.n_steps:3.0f}%  t={t + h:.4g} s  "
                          f"wall {_time.perf_counter() - wall0:.1f} s", file=sys.stderr, flush=True)
                    next_report += 0.1
            self.timing = {"exchange_s": t_io, "do_step_s": t_step, "steps": self.n_steps}
            return results
        except CoSimulationError as exc:
            exc.results = results
            raise
        except Exception as exc:
            raise CoSimulationError(f"co-simulation failed at t={t:.9g}: {type(exc).__name__}: {exc}", results) from exc
        finally:
            for inst in instances.values():
                inst.free()
            self.timing["wall_s"] = _time.perf_counter() - wall0
