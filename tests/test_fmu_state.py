"""FMU state (issue 5): fmi2GetFMUstate/SetFMUstate and their serialization cover the full
internal state, fmi2Reset returns to the initial state, instances are independent.

"Identical" means bitwise here (np.array_equal): a restored FMU runs the same code on the same
doubles, so any difference, however small, would be state that the FMU state missed.
Each FMU is driven with its own deterministic inputs (functions of the step index), with
non-default parameters where that makes a missed parameter visible, and the FastController
with gain scheduling on (reschedule_interval 5 ms), so that its scheduled gain is state too.
"""
import shutil
from contextlib import contextmanager

import numpy as np
import pytest
from fmpy import extract

from orchestrator import scenarios
from orchestrator.master import CoSimulation
from plant import table1
from tests.fmu_runner import FmuDriver

H = 1e-3
K1, K2 = 15, 40          # save at t1 = K1 h, compare the runs up to t2 = K2 h

Q0 = np.array(table1.Q_INITIAL)
QD = np.array(table1.Q_DESIRED)


def _plant_inputs(k):
    t = k * H
    return [3.0 * np.sin(20 * t), 2.0 * np.cos(30 * t) - 2.0, 0.5 * np.sin(50 * t)]


def _slow_inputs(k):
    t = k * H
    q = Q0 + 0.05 * np.sin([10 * t, 13 * t, 17 * t])
    dq = 0.5 * np.cos([10 * t, 13 * t, 17 * t])
    return list(q) + list(dq) + list(QD) + [0.0, 0.0, 0.0]


def _fast_inputs(k):
    t = k * H
    q = QD + 0.3 * np.sin([3 * t, 5 * t, 7 * t])             # moves: the scheduled gain changes
    xi = 0.01 * np.sin(np.arange(1, 6) * 40 * t)
    v = 0.2 * np.cos(np.arange(1, 9) * 11 * t)
    tau_c = 10.0 * np.sin([2 * t, 3 * t, 4 * t])
    return list(q) + list(xi) + list(v) + list(tau_c)


def _actuator_inputs(k):
    t = k * H
    return list(8.0 * np.sin([5 * t, 6 * t, 7 * t])) + list(2.0 * np.cos([5 * t, 6 * t, 7 * t]))


# name -> (non-default parameters, other parameters for the independence test, inputs of step k)
CASES = {
    "SpaceRobotPlant": ({"l1": 1.4, "rho2": 1.2, "zeta_xi1_1": 0.01}, {"l1": 1.6, "hub_inertia1": 0.05},
                        _plant_inputs),
    "Reference": ({"profile": 1, "duration": 0.03}, {"profile": 1, "duration": 0.05, "q_desired1": 0.5}, None),
    "SlowController": ({"c1": 2.0, "use_approximator": True}, {"c1": 1.0, "n_rules": 3}, _slow_inputs),
    "FastController": ({"reschedule_interval": 0.005}, {"reschedule_interval": 0.004, "R": 2.0}, _fast_inputs),
    "DeadZoneActuator": ({"b_r1": 3.0, "arrangement": 1}, {"b_r1": 4.0, "m_l2": 0.5}, _actuator_inputs),
}


class Fmu(FmuDriver):
    """The tests' driver (tests/fmu_runner.py) with a run over a range of steps."""

    def run(self, k_from, k_to, inputs):
        """Steps k_from .. k_to - 1; the outputs at every communication point (after the inputs
        of that point are set: direct feedthrough) and at the end."""
        rows = []
        for k in range(k_from, k_to):
            if inputs is not None:
                self.slave.setReal([self.vr[n] for n in self.inputs], inputs(k))
            rows.append(self.get())
            self.slave.doStep(k * H, H)
        rows.append(self.get())
        return np.array(rows)


@contextmanager
def fmus(path, n=1):
    unzip = extract(str(path))
    opened = []
    try:
        for i in range(n):
            opened.append(Fmu(path, f"instance{i}", unzip=unzip))
        yield opened
    finally:
        for f in opened:
            f.free()
        shutil.rmtree(unzip, ignore_errors=True)


@pytest.mark.parametrize("name", list(CASES))
def test_state_save_restore_and_serialize_are_bitwise(fmu_dir, name):
    """Save at t1, run to t2, restore, run to t2 again: identical outputs at every point; the
    same through serialize/deserialize, and in a second instance started with the default
    parameters (the state carries the parameters as well)."""
    params, _, inputs = CASES[name]
    with fmus(fmu_dir / f"{name}.fmu", 2) as (a, b):
        a.initialize(params)
        a.run(0, K1, inputs)
        state = a.slave.getFMUstate()
        blob = a.slave.serializeFMUstate(state)
        first = a.run(K1, K2, inputs)
        a.slave.setFMUstate(state)
        again = a.run(K1, K2, inputs)
        restored = a.slave.deSerializeFMUstate(blob)
        a.slave.setFMUstate(restored)
        from_bytes = a.run(K1, K2, inputs)
        b.initialize()                                   # defaults: differs until the state is set
        b.slave.setFMUstate(b.slave.deSerializeFMUstate(blob))
        transferred = b.run(K1, K2, inputs)
        a.slave.freeFMUstate(state)
        a.slave.freeFMUstate(restored)
    assert len(blob) > 0
    assert np.ptp(first, axis=0).max() > 0, "the outputs should move over [t1, t2]"
    assert np.array_equal(first, again), np.abs(first - again).max()
    assert np.array_equal(first, from_bytes), np.abs(first - from_bytes).max()
    assert np.array_equal(first, transferred), np.abs(first - transferred).max()


def test_state_covers_the_scheduled_gain(fmu_dir):
    """The FastController's gain is rescheduled along the way (every 5 ms here), so the gain in
    force is state: check that the schedule really changes the outputs within [t1, t2] (else
    the bitwise restore above would not prove that the gain is restored)."""
    params, _, inputs = CASES["FastController"]
    with fmus(fmu_dir / "FastController.fmu", 2) as (fixed, scheduled):
        fixed.initialize()
        scheduled.initialize(params)
        d = np.abs(fixed.run(0, K2, inputs) - scheduled.run(0, K2, inputs)).max(axis=1)
    assert d[0] == 0 and d[K1:].min() > 1e-6, d


@pytest.mark.parametrize("name", list(CASES))
def test_reset_returns_to_the_initial_state(fmu_dir, name):
    """fmi2Reset (pythonfmu re-creates the slave object): after it, initializing again and
    running from t = 0 repeats the first run exactly; parameters set before the reset are gone
    (back to the start values, as after fmi2Instantiate)."""
    params, _, inputs = CASES[name]
    with fmus(fmu_dir / f"{name}.fmu", 2) as (a, fresh):
        a.initialize(params)
        first = a.run(0, K2, inputs)
        a.slave.reset()
        a.initialize(params)
        again = a.run(0, K2, inputs)
        a.slave.reset()
        a.initialize()                                  # no parameters: the defaults
        defaults = a.run(0, K2, inputs)
        fresh.initialize()
        fresh_defaults = fresh.run(0, K2, inputs)
    assert np.array_equal(first, again), np.abs(first - again).max()
    assert np.array_equal(defaults, fresh_defaults), np.abs(defaults - fresh_defaults).max()
    assert not np.array_equal(first, defaults), "the parameters should have mattered"


@pytest.mark.parametrize("name", list(CASES))
def test_two_instances_are_independent(fmu_dir, name):
    """Two instances of one FMU in one process, different parameters and inputs, stepped
    alternately: each gives exactly what it gives alone (no shared module state, caches or
    buffers between instances of the same bundled code)."""
    params_a, params_b, inputs = CASES[name]
    inputs_b = None if inputs is None else (lambda k: list(0.7 * np.array(inputs(k + 3))))
    with fmus(fmu_dir / f"{name}.fmu", 2) as (a, b):
        a.initialize(params_a)
        b.initialize(params_b)
        rows_a, rows_b = [], []
        for k in range(K2):
            rows_a.append(a.run(k, k + 1, inputs)[0])
            rows_b.append(b.run(k, k + 1, inputs_b)[0])
    with fmus(fmu_dir / f"{name}.fmu", 1) as (alone,):
        alone.initialize(params_a)
        solo_a = alone.run(0, K2, inputs)[:-1]
        alone.slave.reset()
        alone.initialize(params_b)
        solo_b = alone.run(0, K2, inputs_b)[:-1]
    assert np.array_equal(np.array(rows_a), solo_a)
    assert np.array_equal(np.array(rows_b), solo_b)
    assert not np.array_equal(solo_a, solo_b)


# ---------------------------------------------------------------- the whole co-simulation
class Loop:
    """The five FMUs of a shipped scenario in the master's own session (CoSimulation.open): the
    master's sequence, step range by step range, with the instances at hand for their state."""

    def __init__(self, scenario, ssp_dir):
        spec = scenarios.load(scenario, ssp_dir)
        self._open = CoSimulation(spec, H, K2 * H, quiet=True).open(initialize=False)
        self.session = self._open.__enter__()
        self.fmus = {n: inst.slave for n, inst in self.session.instances.items()}
        self.keys = self.session.names

    def initialize(self):
        self.session.initialize()

    def run(self, k_from, k_to):
        return self.session.advance(k_from, k_to)

    def free(self):
        self._open.__exit__(None, None, None)


@pytest.fixture
def loops(ssp_dir):
    made = []

    def make():
        loop = Loop("practical_wAFA", ssp_dir)
        made.append(loop)
        return loop

    yield make
    for loop in made:
        loop.free()


def test_whole_cosimulation_state_is_bitwise(ssp_dir, loops):
    """The closed loop (practical_wAFA, 1 ms) in the master's session, run in two ranges, equals
    one uninterrupted run bitwise; all five states saved at t1 and restored give the same
    trajectory to t2 bitwise, also serialized and restored into five fresh instances; fmi2Reset
    of all five repeats the run from t = 0 bitwise."""
    loop = loops()
    loop.initialize()
    head = loop.run(0, K1)
    states = {n: f.getFMUstate() for n, f in loop.fmus.items()}
    blobs = {n: f.serializeFMUstate(states[n]) for n, f in loop.fmus.items()}
    first = loop.run(K1, K2)

    spec = scenarios.load("practical_wAFA", ssp_dir)
    master = CoSimulation(spec, H, K2 * H, quiet=True).run()
    assert master.names == loop.keys
    assert np.array_equal(master.values, np.vstack([head[:-1], first])), "ranges != one run"

    for n, f in loop.fmus.items():
        f.setFMUstate(states[n])
    again = loop.run(K1, K2)
    assert np.array_equal(first, again), np.abs(first - again).max()

    other = loops()
    other.initialize()
    for n, f in other.fmus.items():
        f.setFMUstate(f.deSerializeFMUstate(blobs[n]))
    transferred = other.run(K1, K2)
    assert np.array_equal(first, transferred), np.abs(first - transferred).max()

    for f in loop.fmus.values():
        f.reset()
    loop.initialize()
    from_reset = loop.run(0, K2)
    assert np.array_equal(np.vstack([head[:-1], first]), from_reset)
    assert np.ptp(first, axis=0).max() > 1e-3          # the robot moved


