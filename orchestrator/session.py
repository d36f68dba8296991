"""Scripted stepping: a `Session` is an opened system (CoSimulation.open,
`orchestrator.open_system`) that a script advances interval by interval through the master's
loop, reading and setting variables between them, saving and restoring every FMU's state
(`SessionState`).
"""
from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Dict, Optional

import numpy as np

from .errors import ConfigurationError, CoSimulationError, FmuCallError, Interrupted, SystemSpecError
from .fmu import Fmu
from .interrupts import _NEVER, deferred_sigint
from .results import Results

if TYPE_CHECKING:
    from .master import CoSimulation, _Layout

__all__ = ["Session", "SessionState"]


class Session:
    """An instantiated system (CoSimulation.open): `instances` by name (each with its fmpy
    `slave`), `initialize()`, and `advance(k_from, k_to)`: the master's loop over those
    communication points, returning the recorded variables (`names`) at each of them.

    For scripts (`orchestrator.open_system`, docs/scripting.md) it goes on from where it is:

    Attributes and methods
    ----------------------
    time : float
        The communication point reached, s.
    advance_to(t), step(n=1)
        The master's loop up to point t / n steps on; intervals of any length give the numbers
        of one `run` bitwise (the exchange where an interval ended is not repeated).
    get(name), session[name]
        Any variable `instance.variable` now.
    set(name, value)
        An input no connection drives, or a tunable parameter (FMI 2.0); a fixed parameter, a
        connected input, an output is refused (ConfigurationError). It acts from the next step.
    save_state(), restore_state(state)
        The FMU states of every instance (fmi2GetFMUstate / fmi2SetFMUstate).
    results()
        What was recorded so far (Results).
    close(), with
        Free the states and the FMUs. After an FmuCallError the FMUs may be part-stepped: close.

    Raises
    ------
    ConfigurationError
        A time that is no communication point, beyond the stop time or in the past; a refused set.
    FmuCallError
        An FMU refused a call (its `instance`, `function`, `status`, `time`).
    Interrupted
        Ctrl-C during `advance_to`: the session stays usable at the point reached.

    Examples
    --------
    >>> with orchestrator.open_system("practical_wAFA", stop_time=1.0) as system:
    ...     system.advance_to(0.5)
    ...     saved = system.save_state()
    ...     system.advance_to(1.0)
    ...     system.restore_state(saved)
    """

    def __init__(self, sim: CoSimulation, instances: Dict[str, Fmu], layout: _Layout):
        self.sim, self.instances, self.layout = sim, instances, layout
        self.names = layout.names

    def initialize(self):
        self.sim._initialize(self.instances)

    def advance(self, k_from: int, k_to: int) -> np.ndarray:
        rows = []
        sink = lambda t: rows.append(np.take(self.layout.values, self.layout.record_index))
        self.sim._loop(self.layout, _time.perf_counter(), k_from, k_to, sink)
        return np.array(rows)

    # ------------------------------------------------------------------ scripting (orchestrator.open_system)
    # A script advances the session by intervals (`advance_to`, `step`), reads any variable
    # between them (`get`, `session["plant.q1"]`), sets what FMI allows there (`set`), saves and
    # restores the FMU states of every instance, and reads what was recorded (`results`).
    _k = 0                   # the communication point reached
    _exchanged = False       # its exchange (and recording) done
    _rows: Optional[list] = None
    _stack = None            # the ExitStack that open_system entered CoSimulation.open with
    _states: Optional[list] = None

    @property
    def time(self) -> float:
        """The communication point the system is at, s."""
        return self.sim.start_time + self._k * self.sim.step

    def advance_to(self, t: float) -> "Session":
        """Run the master's loop up to the communication point `t` (start + k step, at most the
        stop time); what it records is kept for `results()`. See docs/scripting.md."""
        sim = self.sim
        try:
            n = (float(t) - sim.start_time) / sim.step
            ok = math.isfinite(n)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ConfigurationError(f"advance_to({t!r}): not a number of seconds")
        k = int(round(n))
        if abs(n - k) > 1e-9 * max(1.0, abs(n)):
            raise ConfigurationError(f"advance_to({t!r}): not a communication point (start {sim.start_time:g} s + "
                                     f"a whole number of steps of {sim.step:g} s)")
        if k > sim.n_steps:
            raise ConfigurationError(f"advance_to({t!r}): beyond the stop time {sim.stop_time:g} s given when the "
                                     f"system was opened")
        if k < self._k:
            raise ConfigurationError(f"advance_to({t!r}): the system is at t={self.time:.9g} s already; time only "
                                     f"runs forward (restore_state goes back)")
        return self._advance(k)

    def step(self, n: int = 1) -> "Session":
        """Advance `n` communication steps."""
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise ConfigurationError(f"step({n!r}): the number of steps must be an integer >= 1")
        if self._k + n > self.sim.n_steps:
            raise ConfigurationError(f"step({n}): beyond the stop time {self.sim.stop_time:g} s given when the "
                                     f"system was opened (at t={self.time:.9g} s)")
        return self._advance(self._k + n)

    def _advance(self, k: int) -> "Session":
        if self._k == k and self._exchanged:
            return self
        if self._rows is None:
            self._rows = []
        rows = self._rows
        layout = self.layout
        sink = lambda t: rows.append((t, np.take(layout.values, layout.record_index)))
        with deferred_sigint() as interrupt:
            self.sim._interrupt = interrupt
            try:
                self.sim._loop(layout, _time.perf_counter(), self._k, k, sink, exchanged=self._exchanged)
                self._k, self._exchanged = k, True
            except (CoSimulationError, Interrupted) as exc:
                t = exc.time
                if t is not None:       # where it stopped: exchanged there, not stepped
                    self._k, self._exchanged = int(round((t - self.sim.start_time) / self.sim.step)), True
                exc.results = self.results()
                raise
            finally:
                self.sim._interrupt = _NEVER
        return self

    def _variable(self, name: str):
        inst, _, var = str(name).partition(".")
        if inst not in self.instances:
            raise KeyError(f"{name!r}: no instance {inst!r} (instances: {', '.join(self.instances)})")
        v = self.instances[inst].vars.get(var)
        if v is None:
            raise KeyError(f"{name!r}: {inst} has no variable {var!r}")
        return self.instances[inst], v

    def get(self, name: str):
        """The value of `instance.variable` now (any variable, by its type's getter)."""
        inst, v = self._variable(name)
        getter, call = inst.getter(v.type), f"{inst.call('Get')}{v.type}"
        try:
            return getter([v.valueReference])[0]
        except Exception as exc:
            raise FmuCallError(f"{name}: {call} failed at t={self.time:.9g}: "
                               f"{inst.last_error() or exc}", instance=inst.name, function=call,
                               status=getattr(exc, "status", None), time=self.time) from None

    __getitem__ = get

    def set(self, name: str, value) -> None:
        """Set `instance.variable` between two intervals, as FMI 2.0 allows there: an input that
        no connection drives, or a tunable parameter; the value checked against the variable's
        type (orchestrator/overrides.py `check_value`). A connected input, a fixed parameter (our
        FMUs' parameters are all fixed: set them when opening), an output or a local is refused
        (ConfigurationError, naming it and why)."""
        from .overrides import check_value
        inst, v = self._variable(name)
        if v.causality == "input":
            for c in self.sim.spec.connections:
                if (c.dst, c.dst_var) == (inst.name, v.name):
                    raise ConfigurationError(f"cannot set {name}: the connection {c} drives it at every step; "
                                             f"free it first with SystemSpec.disconnect({name!r})")
        elif v.causality == "parameter":
            if v.variability != "tunable":
                raise ConfigurationError(
                    f"cannot set {name} at t={self.time:.9g} s: it is a {v.variability} parameter, which FMI 2.0 "
                    f"allows to set only before initialization ends; set it when opening the system "
                    f"(set={{{name!r}: ...}})")
        else:
            raise ConfigurationError(f"cannot set {name}: it is {v.causality} (only inputs and tunable "
                                     f"parameters can be set)")
        try:
            typed = check_value(inst.name, v.name, value, v.type)
        except SystemSpecError as exc:
            raise ConfigurationError(f"cannot set {name}: {exc}") from None
        setter, call = inst.setter(v.type), f"{inst.call('Set')}{v.type}"
        errors = inst.n_errors
        try:
            setter([v.valueReference], [typed])
        except Exception as exc:
            status = getattr(exc, "status", None)
            raise FmuCallError(f"{name}: {call} refused at t={self.time:.9g}: {inst.last_error() or exc}",
                               instance=inst.name, function=call, status=status,
                               time=self.time) from None
        if inst.n_errors > errors:
            raise FmuCallError(f"{name}: {call} refused at t={self.time:.9g}: {inst.last_error()}",
                               instance=inst.name, function=call, status=3, time=self.time)

    def save_state(self) -> "SessionState":
        """The FMU state of every instance (fmi2GetFMUstate) and where the session is."""
        fmu_states = {}
        for name, inst in self.instances.items():
            try:
                fmu_states[name] = inst.get_state()
            except Exception as exc:
                call = inst.call("GetFMUstate")
                raise FmuCallError(f"{name}: {call} failed at t={self.time:.9g}: {inst.last_error() or exc}",
                                   instance=name, function=call, status=getattr(exc, "status", None),
                                   time=self.time) from None
        if self._states is None:
            self._states = []
        self._states.append(fmu_states)
        return SessionState(self._k, self._exchanged, self.layout.values.copy(),
                            len(self._rows or ()), fmu_states, self)

    def restore_state(self, state: "SessionState") -> "Session":
        """Put every instance back into a state `save_state` returned (of this session); what
        was recorded after it is dropped from `results()`."""
        if not isinstance(state, SessionState) or state.session is not self:
            raise ConfigurationError("restore_state: not a state saved by this session's save_state()")
        for name, inst in self.instances.items():
            try:
                inst.set_state(state.fmu_states[name])
            except Exception as exc:
                call = inst.call("SetFMUstate")
                raise FmuCallError(f"{name}: {call} failed: {inst.last_error() or exc}", instance=name,
                                   function=call, status=getattr(exc, "status", None),
                                   time=self.time) from None
        self._k, self._exchanged = state.k, state.exchanged
        self.layout.values[:] = state.values
        if self._rows is not None:
            del self._rows[state.rows:]
        return self

    def results(self) -> Results:
        """What the session recorded so far (every `decimation`-th point it passed)."""
        rows = self._rows or []
        values = np.array([r for _, r in rows]).reshape(len(rows), len(self.names))
        return Results(list(self.names), np.array([t for t, _ in rows], dtype=float), values)

    def close(self) -> None:
        """Free the FMU states saved, terminate and free every FMU (also on leaving `with`)."""
        for fmu_states in self._states or ():
            for name, st in fmu_states.items():
                inst = self.instances[name]
                if inst.slave is not None and inst.instantiated:
                    try:
                        inst.free_state(st)
                    except Exception:
                        pass
        self._states = None
        stack, self._stack = self._stack, None
        if stack is not None:
            stack.close()
        else:
            from .master import _free    # master.py imports this module (CoSimulation.open): at call time
            for inst in self.instances.values():
                _free(inst)

    def __enter__(self) -> "Session":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class SessionState:
    """A saved state of a Session (`save_state`): every instance's FMU state and the point."""

    k: int
    exchanged: bool
    values: np.ndarray
    rows: int
    fmu_states: dict
    session: "Session"

    @property
    def time(self) -> float:
        return self.session.sim.start_time + self.k * self.session.sim.step
