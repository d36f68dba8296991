"""A fixed-step co-simulation master on the FMU driver (orchestrator/fmu.py: fmpy's FMU2Slave;
FMPy itself runs one FMU at a time).

`CoSimulation(spec, step, stop_time).run()` reads top to bottom, like FMPy's simulateCS:

    load        read every model description, check the system, order the FMUs
    layout      one buffer of exchanged values; per FMU its value references and pointers
    initialize  instantiate, apply parameters, initialize (a refused parameter stops here)
    loop        for k = 0 .. n:  t = start + k h  (time from an integer count, never summed)
                  exchange   Gauss-Seidel: outputs without feedthrough first, then the
                             direct-feedthrough chain in dependency order (tau(t_k) is made from
                             y(t_k) with no delay), then the remaining inputs;
                             Jacobi: every output (feedthrough ones from the inputs of t_k-1),
                             then every input: each feedthrough link is delayed one step (at t_0
                             the chain is resolved as in Gauss-Seidel: consistent initial values)
                  record     every `decimation`-th point, and always the final point
                  Ctrl-C?    a SIGINT received since the last point stops the run here
                  doStep     every FMU over [t, t + h]
    free        terminate and free every FMU (also on error and on Ctrl-C)

Each FMU's outputs are read by one fmi2GetReal per step straight into its block of the value
buffer: one value-reference list per FMU, [exchanged..., record-only...], read whole at
recording steps and its exchanged prefix at the others. Its inputs are set by one fmi2SetReal
straight from the buffer when they are one run of it (in order), else gathered by one numpy
`take` first, through fmpy's raw ctypes functions, with every argument but the time built once
before the loop (`_plan`: a list of calls per kind of step). A
failing FMI call stops the run with an `FmuCallError` naming the instance, the function, its
status and the time (and the FMU's last log line); the results up to there are kept.

Ctrl-C: for the whole of `run` (loading, initialization, the loop, freeing) SIGINT only sets a
flag (`deferred_sigint`, orchestrator/interrupts.py), so no KeyboardInterrupt ever lands inside an FMU or ctypes call; the
flag is checked after each phase and once per step, and the run stops with `Interrupted` (a
KeyboardInterrupt carrying the results up to there and the time reached) after every FMU is
terminated and freed.

`CoSimulation.open` gives the same system as a `Session` (orchestrator/session.py) that a script
advances interval by interval through this loop.
"""
from __future__ import annotations

import ctypes
import math
import sys
import time as _time
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .errors import ConfigurationError, CoSimulationError, FmuCallError, Interrupted
from .fmu import STATUS, Fmu, double_pointer, vr_array
from .interrupts import _NEVER, deferred_sigint   # deferred_sigint re-exported: its old home
from .results import Results
from .session import Session, SessionState   # SessionState re-exported: its old home
from .system import SystemSpec, SystemSpecError

__all__ = ["ALGORITHMS", "CoSimulation", "CoSimulationError", "ConfigurationError", "FmuCallError", "Interrupted",
           "Session", "SessionState", "check_timing", "deferred_sigint", "execution_order", "whole_steps"]

ALGORITHMS = ("gauss-seidel", "jacobi")


def check_timing(step=None, stop_time=None, start_time: float = 0.0):
    """Refuse a communication step that is not a finite number > 0 and a stop time that is not a
    finite number after the start time.

    Parameters
    ----------
    step, stop_time : float, optional
        The values to check, s (None: not checked).
    start_time : float
        The start time the stop time must exceed, s.

    Raises
    ------
    ConfigurationError
        A bad step or stop time, the message naming the value.
    """
    if step is not None:
        try:
            ok = float(step) > 0 and math.isfinite(float(step))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ConfigurationError(f"step={step!r}: must be a finite number > 0 (s)")
    if stop_time is not None:
        try:
            ok = math.isfinite(float(stop_time)) and float(stop_time) > float(start_time)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ConfigurationError(f"stop_time={stop_time!r}: must be a finite number > the start time "
                                     f"{start_time!r} (s)")


def whole_steps(span: float, step: float) -> Optional[int]:
    """How many steps of `step` make `span` (s): a whole number >= 1 to 1e-9 relative, else None."""
    n = span / step
    k = int(round(n))
    return k if k >= 1 and abs(n - k) <= 1e-9 * max(1.0, n) else None


def execution_order(spec: SystemSpec, instances: Dict[str, Fmu]) -> List[str]:
    """Order for Gauss-Seidel: FMUs without direct feedthrough first (their outputs at t are
    known), then a topological order of the direct-feedthrough graph (src before dst when a
    connection feeds an input on which an output of dst depends). A cycle is refused, naming it."""

    def feeds_output(inst: Fmu, input_name: str) -> bool:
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
            raise ConfigurationError("cycle of direct feedthrough between FMUs: " + " -> ".join(cycle))
        state[n] = "active"
        for m in sorted(upstream[n]):
            visit(m, path + [n])
        state[n] = "done"
        order.append(n)

    for n in spec.components:
        if instances[n].feedthrough:
            visit(n, [])
    return [n for n in spec.components if not instances[n].feedthrough] + order


@dataclass
class _Io:
    """One FMU's exchange, resolved to raw FMI arguments: one value-reference list `out_vr`,
    [exchanged..., record-only...], read into values[out_at:out_at + n_out + n_rec] at recording
    steps (n_read = n_out + n_rec) and its exchanged prefix values[out_at:out_at + n_out] at the
    others; its inputs gathered from values[sources] into in_buf (`gather`), or, when sources is
    one run of the buffer in order, read there (in_ptr points into values)."""

    inst: Fmu
    in_vr: object
    n_in: int
    in_buf: np.ndarray
    in_ptr: object
    sources: np.ndarray
    out_vr: object
    n_out: int
    out_ptr: object
    n_rec: int
    gather: bool = True


class _Layout:
    """Where every exchanged and recorded value lives, and the recording arrays."""

    def __init__(self, spec: SystemSpec, instances: Dict[str, Fmu], order: Sequence[str],
                 record: Optional[Sequence[str]], n_rows: int):
        all_outputs = {(n, var) for n in order for var in instances[n].outputs}
        if record is None:
            record = sorted(all_outputs, key=lambda r: (order.index(r[0]), instances[r[0]].outputs.index(r[1])))
        else:
            record = [tuple(r.split(".", 1)) for r in record]
        for r in record:
            if r not in all_outputs:
                raise ConfigurationError(f"cannot record {'.'.join(r)}: not an output of the system")
        exchanged = {(c.src, c.src_var) for c in spec.connections}
        recorded = set(record)
        index: Dict[Tuple[str, str], int] = {}
        blocks = {}
        for n in order:                     # each FMU's outputs contiguous: [exchanged..., record-only...]
            outs = instances[n].outputs
            ex = [v for v in outs if (n, v) in exchanged]
            ro = [v for v in outs if (n, v) in recorded and (n, v) not in exchanged]
            blocks[n] = (ex, len(index), ro)
            for v in ex + ro:
                index[(n, v)] = len(index)
        self.values = np.zeros(max(1, len(index)))
        self.io: Dict[str, _Io] = {}
        for n in order:
            inst = instances[n]
            ex, out_at, ro = blocks[n]
            conns = [c for c in spec.connections if c.dst == n]
            in_buf = np.zeros(max(1, len(conns)))
            sources = np.array([index[(c.src, c.src_var)] for c in conns], dtype=int)
            run = len(conns) > 0 and bool(np.all(sources == sources[0] + np.arange(len(conns))))
            self.io[n] = _Io(inst, vr_array([inst.vr[c.dst_var] for c in conns]), len(conns), in_buf,
                             double_pointer(self.values, int(sources[0])) if run else double_pointer(in_buf),
                             sources, vr_array([inst.vr[v] for v in ex + ro]), len(ex),
                             double_pointer(self.values, out_at), len(ro), gather=not run)
        self.record_index = np.array([index[r] for r in record], dtype=int)
        self.times = np.empty(n_rows)
        self.data = np.empty((n_rows, len(record)))
        self.n_rows = 0
        self.names = [".".join(r) for r in record]

    def results(self) -> Results:
        return Results(self.names, self.times[:self.n_rows], self.data[:self.n_rows])

    def record(self, t: float):
        self.times[self.n_rows] = t
        self.values.take(self.record_index, out=self.data[self.n_rows], mode="clip")   # (valid indices: _exchange)
        self.n_rows += 1


class CoSimulation:
    """Run `spec` with a fixed communication step. See the module docstring.

    Parameters
    ----------
    spec : SystemSpec
        The system (orchestrator/system.py): FMUs, connections, parameters.
    step : float
        The communication step, s; it must divide [start_time, stop_time].
    stop_time : float
        The end of the run, s.
    start_time : float
        The start of the run, s.
    algorithm : {"gauss-seidel", "jacobi"}
        The exchange order (module docstring).
    record : sequence of str, optional
        The `instance.variable` columns to record (None: every output).
    decimation : int
        Record every `decimation`-th communication point (and always the final one).
    progress, quiet : bool
        Print progress on stderr; do not echo the FMUs' log messages (quiet).
    ticks_per_second : int, optional
        None passes every step as exactly `step`, at t = start + k step; an integer keeps time
        as an integer number of ticks, as libcosim does (nanoseconds: 1_000_000_000):
        t_k = start + k n / ticks, h_k = t_(k+1) - t_k, to reproduce its runs.

    Raises
    ------
    ConfigurationError
        A bad algorithm, step, stop time or decimation, or a step that does not divide the time
        span or is not a whole number of ticks (named).
    """

    def __init__(self, spec: SystemSpec, step: float, stop_time: float, start_time: float = 0.0,
                 algorithm: str = "gauss-seidel", record: Optional[Sequence[str]] = None,
                 decimation: int = 1, progress: bool = False, quiet: bool = False,
                 ticks_per_second: Optional[int] = None):
        if algorithm not in ALGORITHMS:
            raise ConfigurationError(f"algorithm={algorithm!r}: must be one of {ALGORITHMS}")
        check_timing(step, stop_time, start_time)
        self.n_steps = whole_steps(stop_time - start_time, step)
        if self.n_steps is None:
            raise ConfigurationError(f"step {step!r} does not divide the time span [{start_time}, {stop_time}] "
                                     f"({(stop_time - start_time) / step:.6g} steps): choose a step that does")
        if int(decimation) < 1:
            raise ConfigurationError(f"decimation={decimation!r}: must be >= 1")
        self.spec, self.step, self.start_time, self.stop_time = spec, float(step), float(start_time), float(stop_time)
        self.algorithm, self.record, self.decimation = algorithm, record, int(decimation)
        self.progress, self.quiet = progress, quiet
        self.ticks = None
        if ticks_per_second is not None:
            step_ticks = round(step * ticks_per_second)
            if step_ticks < 1 or abs(step_ticks / ticks_per_second - step) > 1e-12 * step:
                raise ConfigurationError(f"step {step!r} is not a whole number of 1/{ticks_per_second} s ticks")
            self.ticks = (int(step_ticks), int(ticks_per_second))
        self.timing: Dict[str, float] = {}
        self.order: Optional[List[str]] = None
        self._interrupt = _NEVER

    @property
    def n_rows(self) -> int:
        """Recorded points: every `decimation`-th one and the final one (also when the
        decimation does not divide the step count: the last interval is then shorter)."""
        return self.n_steps // self.decimation + 1 + (1 if self.n_steps % self.decimation else 0)

    def run(self) -> Results:
        """Load, initialize, step and free every FMU (module docstring).

        Returns
        -------
        Results
            time and the recorded columns; `timing` holds the wall time of each phase.

        Raises
        ------
        ConfigurationError
            The system refused before any FMU was stepped (a bad connection, a cycle, a
            refused parameter).
        FmuCallError
            A failing FMI call, naming the instance, function, status and time; `results` holds
            the rows up to there.
        Interrupted
            Ctrl-C, at a communication point, every FMU freed; `results` holds the rows up to there.
        """
        instances: Dict[str, Fmu] = {}
        layout = None
        wall0 = _time.perf_counter()
        with deferred_sigint() as interrupt:
            self._interrupt = interrupt
            try:
                self._check_interrupt("before loading the FMUs")
                instances = self._load()
                self.order = execution_order(self.spec, instances)
                layout = _Layout(self.spec, instances, self.order, self.record, self.n_rows)
                self._check_interrupt("while loading the FMUs")
                self._instantiate(instances)
                self._check_interrupt("while instantiating the FMUs")
                self._initialize(instances)
                self._check_interrupt("during initialization")
                self._loop(layout, wall0)
                return layout.results()
            except (CoSimulationError, Interrupted) as exc:
                exc.results = layout.results() if layout is not None else None
                raise
            except SystemSpecError as exc:
                raise ConfigurationError(str(exc)) from None
            except Exception as exc:
                t = self.timing.get("t")
                when = "before the run" if t is None else f"at t={t:.9g}"
                raise CoSimulationError(f"co-simulation failed {when}: {type(exc).__name__}: {exc}",
                                        layout.results() if layout is not None else None, time=t) from exc
            finally:
                for inst in instances.values():
                    _free(inst)
                self.timing["wall_s"] = _time.perf_counter() - wall0
                self._interrupt = _NEVER

    def _check_interrupt(self, phase: str):
        if self._interrupt.requested:
            self._interrupt.consumed = True
            raise Interrupted(f"interrupted (Ctrl-C) {phase}, before t={self.start_time:g} s: nothing recorded")

    # ------------------------------------------------------------------ load, initialize
    def _load(self) -> Dict[str, Fmu]:
        instances = {}
        try:
            for name, path in self.spec.components.items():
                instances[name] = Fmu(path, name, echo=not self.quiet, keep=20)
            self.spec.check(instances)
        except BaseException:
            for inst in instances.values():
                _free(inst)
            raise
        return instances

    @contextmanager
    def open(self, initialize: bool = True):
        """The system instantiated (and initialized) as `run` does it, as a `Session` whose loop
        advances step range by step range (for FMU-state tests and interactive use); every FMU is
        freed on leaving."""
        instances: Dict[str, Fmu] = {}
        try:
            instances = self._load()
            self.order = execution_order(self.spec, instances)
            layout = _Layout(self.spec, instances, self.order, self.record, 1)
            self._instantiate(instances)
            session = Session(self, instances, layout)
            if initialize:
                session.initialize()
            yield session
        finally:
            for inst in instances.values():
                _free(inst)

    def _instantiate(self, instances: Dict[str, Fmu]):
        for n in self.order:
            instances[n].instantiate()

    def _initialize(self, instances: Dict[str, Fmu]):
        for n in self.order:
            instances[n].enter_initialization(self.start_time)
            instances[n].set_parameters(self.spec.parameters.get(n, {}))
        for n in self.order:
            errors = instances[n].n_errors
            try:
                instances[n].slave.exitInitializationMode()
            except Exception as exc:
                status = getattr(exc, "status", None)
                instances[n].fatal = status == 4   # then only fmi2FreeInstance
                raise FmuCallError(f"{n}: initialization failed: {instances[n].last_error() or exc}", instance=n,
                                   function=instances[n].call("ExitInitializationMode"), status=status,
                                   time=self.start_time) from None
            if instances[n].n_errors > errors:
                # our FMUs refuse invalid parameters by an error log (pythonfmu could only say fmi2Fatal)
                raise FmuCallError(f"{n}: initialization failed: {instances[n].last_error()}", instance=n,
                                   function=instances[n].call("ExitInitializationMode"), status=3,
                                   time=self.start_time)

    # ------------------------------------------------------------------ the loop
    def _loop(self, layout: _Layout, wall0: float, k_from: int = 0, k_to: Optional[int] = None,
              record=None, exchanged: bool = False):
        """Communication points k_from .. k_to (exchange, record, doStep but after the last);
        `record(t)` is called at every recording point (default: into the layout's arrays);
        `exchanged`: the exchange (and recording) at k_from was done already (a Session that
        goes on from where it stopped), so the loop starts with its doStep."""
        h, start, n_steps, dec = self.step, self.start_time, self.n_steps, self.decimation
        skip = k_from if exchanged else -1
        k_to = n_steps if k_to is None else k_to
        record = layout.record if record is None else record
        io = [layout.io[n] for n in self.order]
        values = layout.values
        jacobi = self.algorithm == "jacobi"
        plan = _plan(io, jacobi)
        step_calls = [(x.inst.raw_do_step, _component(x), ctypes.c_int(1) if x.inst.fmi == "2.0" else True, x)
                      for x in io]
        ticks = self.ticks
        h_arg = ctypes.c_double(h) if ticks is None else None     # (bitwise the same double)
        interrupt = self._interrupt
        t_exchange = t_step = 0.0
        next_report = 0.1
        t = start
        try:
            for k in range(k_from, k_to + 1):
                if ticks is None:
                    t = start + k * h
                else:
                    n_ticks, tps = ticks
                    t = start + k * n_ticks / tps
                    h = start + (k + 1) * n_ticks / tps - t
                t0 = _time.perf_counter()
                recording = k % dec == 0 or k == n_steps
                if k != skip:
                    _exchange(plan[(jacobi and k > 0, recording)], values)
                    if recording:
                        record(t)
                if k == k_to:
                    break
                if interrupt.requested:       # Ctrl-C since the last point: stop here, cleanly
                    interrupt.consumed = True
                    raise Interrupted(f"interrupted (Ctrl-C) at t={t:.9g} s of {self.stop_time:g} s (step {k} of "
                                      f"{n_steps}); the results up to there are kept", time=t)
                t1 = _time.perf_counter()
                hk = h if h_arg is None else h_arg
                for do_step, c, no_set, x in step_calls:
                    status = do_step(c, t, hk, no_set)
                    if status > 1:
                        raise _CallFailed(x.inst, x.inst.call("DoStep"), status)
                t_exchange += t1 - t0
                t_step += _time.perf_counter() - t1
                if self.progress and (k + 1) / n_steps >= next_report:
                    print(f"  {100 * (k + 1) / n_steps:3.0f}%  t={t + h:.4g} s  "
                          f"wall {_time.perf_counter() - wall0:.1f} s", file=sys.stderr, flush=True)
                    next_report += 0.1
        except _CallFailed as failed:
            inst = failed.inst
            if failed.status == 4:
                inst.fatal = True
            detail = inst.last_error()
            raise FmuCallError(f"{inst.name}: {failed.function} returned {STATUS.get(failed.status, failed.status)} "
                               f"at t={t:.9g}" + (f": {detail}" if detail else ""), instance=inst.name,
                               function=failed.function, status=failed.status, time=t) from None
        finally:
            self.timing.update(exchange_s=t_exchange, do_step_s=t_step, steps=n_steps, t=t)


def _free(inst: Fmu):
    failure = inst.free()
    if failure is not None:
        print(f"note: {inst.name}: {inst.call('Terminate')} failed ({failure})", file=sys.stderr)


class _CallFailed(Exception):
    def __init__(self, inst: Fmu, function: str, status: int):
        self.inst, self.function, self.status = inst, function, status


def _component(x: _Io):
    """The instance's component as the c_void_p the raw functions take (converted once)."""
    return ctypes.c_void_p(x.inst.component)


def _plan(io: Sequence[_Io], jacobi: bool) -> Dict[Tuple[bool, bool], list]:
    """The exchange as lists of raw calls, {(Jacobi, recording): [(function, arguments, sources
    or None, gather buffer, _Io, call name), ...]}, every argument built once (ctypes converts
    its own instances fastest):

    Gauss-Seidel: outputs known at t first (no feedthrough), then the algebraic chain in
    dependency order, then the inputs of the FMUs without feedthrough.
    Jacobi (after t_0): every output from the state and the inputs set at the previous step,
    then every input."""

    def set_call(x):
        return (x.inst.raw_set_real, (_component(x), ctypes.cast(x.in_vr, ctypes.POINTER(ctypes.c_uint)),
                                      ctypes.c_size_t(x.n_in), x.in_ptr),
                x.sources if x.gather else None, x.in_buf, x, "SetReal")

    def get_call(x, recording):
        n = x.n_out + x.n_rec if recording else x.n_out
        if not n:
            return []
        return [(x.inst.raw_get_real, (_component(x), ctypes.cast(x.out_vr, ctypes.POINTER(ctypes.c_uint)),
                                       ctypes.c_size_t(n), x.out_ptr), None, None, x, "GetReal")]

    plan = {}
    for recording in (False, True):
        calls = []
        for x in io:
            if x.inst.feedthrough and x.n_in:
                calls.append(set_call(x))
            calls += get_call(x, recording)
        calls += [set_call(x) for x in io if not x.inst.feedthrough and x.n_in]
        plan[(False, recording)] = calls
        if jacobi:
            plan[(True, recording)] = ([c for x in io for c in get_call(x, recording)] +
                                       [set_call(x) for x in io if x.n_in])
    return plan


def _exchange(calls: list, values: np.ndarray):
    """One exchange of `_plan`: each input gathered if it must be, then the call. (The gather
    is the array's `take` with mode "clip", the indices being valid: numpy buffers `out` in
    mode "raise", and np.take's dispatch costs more than the copy of a few values.)"""
    take = values.take
    for function, args, sources, buf, x, name in calls:
        if sources is not None:
            take(sources, out=buf, mode="clip")
        status = function(*args)
        if status > 1:
            raise _CallFailed(x.inst, x.inst.call(name), status)
