"""Benchmark script (not a test): where the time of a co-simulation goes.

    .venv/bin/python benchmarks/bench.py [--quick | --full] [--fmu-dir DIR] [--skip-paper]

Prints, against the goals:
  1. plant RHS (SpaceRobotModel.accelerations, Eq. 8) cost                       goal <= 20 us
  2. plant step over 50 us and 1 ms: pure PlantIntegrator.step, and through fmpy
     (FMU2Slave.doStep and the raw fmi2DoStep the master calls)                   goal <= 30 us at 50 us
  3. plant FMU alone, fmpy.simulate_fmu over 20 s at 1 ms (zero torques)
  4. per controller FMU: fmi2SetReal + fmi2GetReal (outputs are computed on read: direct
     feedthrough) and fmi2DoStep, against the same pure calls in-process
  5. the 20 s scenarios at their default steps (paper_wAFA 50 us, practical_wAFA 1 ms), Gauss-Seidel:
     wall time split into time inside FMI calls (each instance's fmi2SetReal/GetReal/DoStep timed by
     a wrapper, its own cost calibrated and subtracted) and master overhead (the rest of the loop:
     buffers, status checks, recording), per FMU per step; and an in-process loop over the same
     pure model objects doing the same work (orchestrator/stability.SampledLoop with the real dead
     zone, which replays the master bitwise, tests/test_stability.py), the ratio wall / in-process
     and the FMU wrapper cost (inside FMI minus in-process numerics).
                                                                                  goals: paper <= 20 s,
                                                                                  practical <= 2 s,
                                                                                  master <= 5 us/FMU/step
Horizons: --quick (smoke run: paper 0.05 s, practical 1 s, plant-only 2 s), default (paper 1 s,
practical 20 s, plant-only 20 s), --full (20 s everywhere). A horizon shorter than 20 s is
extrapolated linearly to 20 s and marked "(extrapolated)".
"""
from __future__ import annotations

import argparse
import ctypes
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from plant import table1  # noqa: E402
from plant.integrator import PlantIntegrator  # noqa: E402
from plant.model import SpaceRobotModel  # noqa: E402

GOALS = {"rhs_us": 20.0, "plant_step_50us_us": 30.0, "paper_wall_s": 20.0, "practical_wall_s": 2.0,
         "master_us_per_fmu_step": 5.0}


def per_call(f, n=None, min_time=0.3):
    """Median over 5 repeats of the time per call (s), n calls per repeat (auto if None)."""
    if n is None:
        n, t = 1, 0.0
        while t < min_time / 5:
            n *= 2
            t0 = time.perf_counter()
            for _ in range(n):
                f()
            t = time.perf_counter() - t0
    res = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            f()
        res.append((time.perf_counter() - t0) / n)
    return float(np.median(res))


def goal(value, key, unit="us"):
    g = GOALS[key]
    return f"(goal <= {g:g} {unit}: {'met' if value <= g else 'MISSED x%.1f' % (value / g)})"


class Slave:
    """One FMU through fmpy's FMU2Slave, with the raw ctypes functions the master uses."""

    def __init__(self, path: Path, name="bench", params=None, booleans=None):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        self.md = read_model_description(str(path))
        self.unzip = extract(str(path))
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip,
                               modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.slave.instantiate()
        self.slave.setupExperiment(startTime=0.0)
        self.slave.enterInitializationMode()
        if params:
            self.slave.setReal([self.vr[k] for k in params], list(map(float, params.values())))
        for k, v in (booleans or {}).items():
            self.slave.setBoolean([self.vr[k]], [bool(v)])
        self.slave.exitInitializationMode()
        f = self.slave._functions
        self._set, self._get, self._step = f["fmi2SetReal"], f["fmi2GetReal"], f["fmi2DoStep"]
        self.c = self.slave.component
        self.t = 0.0

    def io(self, inputs, outputs):
        self.in_vr = (ctypes.c_uint * max(1, len(inputs)))(*[self.vr[n] for n in inputs])
        self.n_in = len(inputs)
        self.in_buf = np.zeros(max(1, len(inputs)))
        self.in_ptr = self.in_buf.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
        self.out_vr = (ctypes.c_uint * len(outputs))(*[self.vr[n] for n in outputs])
        self.n_out = len(outputs)
        self.out_buf = np.zeros(len(outputs))
        self.out_ptr = self.out_buf.ctypes.data_as(ctypes.POINTER(ctypes.c_double))

    def set(self):
        self._set(self.c, self.in_vr, self.n_in, self.in_ptr)

    def get(self):
        self._get(self.c, self.out_vr, self.n_out, self.out_ptr)

    def step(self, h):
        s = self._step(self.c, self.t, h, 1)
        self.t += h
        return s

    def close(self):
        try:
            self.slave.terminate()
        finally:
            self.slave.freeInstance()
            shutil.rmtree(self.unzip, ignore_errors=True)


# ----------------------------------------------------------------------------------- sections
def bench_plant(fmu_dir: Path, plant_T: float):
    print("== 1-3. plant")
    model = SpaceRobotModel()
    N = model.layout.n
    x = np.zeros(N); x[:3] = table1.Q_INITIAL; x[3:N] = 1e-3
    v = np.full(N, 0.01)
    tau = np.array([1.0, -2.0, 0.5])
    rhs = per_call(lambda: model.accelerations(x, v, tau)) * 1e6
    print(f"  RHS accelerations (Eq. 8):                  {rhs:8.1f} us  {goal(rhs, 'rhs_us')}")
    integ = PlantIntegrator(model, x_ref=x)
    y = np.r_[x, v]
    out = {"rhs_us": rhs}
    for h in (5e-5, 1e-3):
        pure = per_call(lambda: integ.step(y, tau, h)) * 1e6
        out[f"pure_step_{h:g}"] = pure
        print(f"  PlantIntegrator.step h={h * 1e6:6.0f} us ({integ.substeps(h):2d} RK4 substeps): "
              f"{pure:8.1f} us" + (f"  {goal(pure, 'plant_step_50us_us')} (pure)" if h == 5e-5 else ""))
    s = Slave(fmu_dir / "SpaceRobotPlant.fmu")
    try:
        s.io(["tau0", "tau1", "tau2"], ["q0"])
        s.in_buf[:] = 0.0
        s.set()
        for h in (5e-5, 1e-3):
            raw = per_call(lambda: s.step(h)) * 1e6
            meth = per_call(lambda: s.slave.doStep(s.t, h) or setattr(s, "t", s.t + h)) * 1e6
            out[f"fmu_step_{h:g}"] = raw
            print(f"  plant FMU fmi2DoStep    h={h * 1e6:6.0f} us:                  {raw:8.1f} us raw ctypes, "
                  f"{meth:8.1f} us FMU2Slave.doStep" + (f"  {goal(raw, 'plant_step_50us_us')}" if h == 5e-5 else ""))
        st = per_call(s.set) * 1e6
        gt = per_call(s.get) * 1e6
        states = [v.variable.name for v in s.md.outputs if v.variable.name not in ("energy", "angular_momentum")]
        s.io(["tau0", "tau1", "tau2"], states)
        gs = per_call(s.get) * 1e6
        s.io(["tau0", "tau1", "tau2"], [v.variable.name for v in s.md.outputs])
        ga = per_call(s.get) * 1e6
        out["get_all_us"] = ga
        sa = per_call(lambda: (s.step(5e-5), s.get())) * 1e6
        s.io(["tau0", "tau1", "tau2"], states)
        ss = per_call(lambda: (s.step(5e-5), s.get())) * 1e6
        print(f"  plant FMU doStep(50 us) + fmi2GetReal after it: the states {ss:6.1f} us, all outputs {sa:6.1f} us "
              f"(energy and angular momentum add {sa - ss:.0f} us per step)")
        print(f"  plant FMU fmi2SetReal (3 inputs) {st:6.1f} us; fmi2GetReal: 1 output {gt:6.1f} us, "
              f"the {len(states)} states {gs:6.1f} us, all {len(s.md.outputs)} outputs (+ energy, angular "
              f"momentum, computed on every read) {ga:6.1f} us: the master reads all outputs every step")
    finally:
        s.close()
    import fmpy
    t0 = time.perf_counter()
    fmpy.simulate_fmu(str(fmu_dir / "SpaceRobotPlant.fmu"), stop_time=plant_T, step_size=1e-3, output_interval=1e-3,
                      output=["q0", "q1", "q2", "xi1_1"])
    w = time.perf_counter() - t0
    w20 = w * 20.0 / plant_T
    print(f"  fmpy.simulate_fmu plant alone, {plant_T:g} s at 1 ms: {w:.2f} s wall"
          + ("" if plant_T >= 20 else f" -> {w20:.2f} s for 20 s (extrapolated)"))
    out["plant_only_20s"] = w20
    return out


def bench_controllers(fmu_dir: Path):
    """Each controller FMU alone: set inputs, read outputs (computed on read), doStep; against the
    pure calls it wraps."""
    print("== 4. controller FMUs (per call, us)")
    from controllers.dead_zone import DeadZoneParameters, actuator_output
    from controllers.dsc import SlowController, SlowControllerParameters
    from controllers.lqr import FastController
    from controllers.reference import Reference
    q = np.array(table1.Q_INITIAL); dq = np.array([0.1, -0.2, 0.3]); qd = np.array(table1.Q_DESIRED)
    z3 = np.zeros(3)
    delta = np.array([1e-3, -1e-4, 2e-3, 1e-4, 1e-3]); ddelta = delta * 10
    tau_c = np.array([5.0, -10.0, 20.0]); tau_f = np.array([0.1, 2.0, -3.0])
    rows = []
    # slow controller, wAFA and woAFA
    for afa in (True, False):
        s = Slave(fmu_dir / "SlowController.fmu", booleans={"use_approximator": afa})
        ins = [f"q{i}" for i in range(3)] + [f"dq{i}" for i in range(3)] + [f"qd{i}" for i in range(3)] + [f"dqd{i}" for i in range(3)]
        s.io(ins, [f"tau_c{i}" for i in range(3)])
        s.in_buf[:] = np.r_[q, dq, qd, z3]
        pure = SlowController(SlowControllerParameters(use_approximator=afa))
        xs = pure.initial_state(q, dq, qd, z3)
        rows.append((f"SlowController {'wAFA' if afa else 'woAFA'}", s,
                     lambda pure=pure, xs=xs: pure.output(xs, q, dq, qd, z3),
                     lambda pure=pure, xs=xs: pure.update(xs, q, dq, qd, z3, 5e-5)))
    s = Slave(fmu_dir / "FastController.fmu")
    names = ["q0", "q1", "q2", "xi1_1", "xi1_2", "xi2_1", "xi2_2", "chi"]
    s.io(names + ["d" + n for n in names] + [f"tau_c{i}" for i in range(3)], [f"tau_f{i}" for i in range(3)])
    s.in_buf[:] = np.r_[q, delta, dq, ddelta, tau_c]
    fast = FastController()
    rows.append(("FastController", s, lambda: fast.output(q, dq, delta, ddelta, tau_c), None))
    s = Slave(fmu_dir / "DeadZoneActuator.fmu")
    s.io([f"tau_c{i}" for i in range(3)] + [f"tau_f{i}" for i in range(3)], [f"tau{i}" for i in range(3)])
    s.in_buf[:] = np.r_[tau_c, tau_f]
    dz = DeadZoneParameters()
    rows.append(("DeadZoneActuator", s, lambda: actuator_output(tau_c, tau_f, dz), None))
    s = Slave(fmu_dir / "Reference.fmu")
    s.io([], [f"qd{i}" for i in range(3)] + [f"dqd{i}" for i in range(3)] + [f"ddqd{i}" for i in range(3)])
    ref = Reference()
    rows.append(("Reference", s, lambda: ref.at(0.1), None))
    print(f"  {'FMU':24s} {'set+get':>9s} {'get only':>9s} {'doStep':>9s} | {'pure output':>11s} {'pure step':>9s}")
    out = {}
    for name, s, pure_out, pure_step in rows:
        try:
            def set_get():
                if s.n_in:
                    s.set()          # marks the outputs dirty: the next read recomputes them
                s.get()
            sg = per_call(set_get) * 1e6
            g = per_call(s.get) * 1e6          # cached outputs: the bare FMI read cost
            stp = per_call(lambda: s.step(5e-5)) * 1e6
            po = per_call(pure_out) * 1e6
            ps = per_call(pure_step) * 1e6 if pure_step else float("nan")
            print(f"  {name:24s} {sg:9.1f} {g:9.1f} {stp:9.1f} | {po:11.1f} {ps:9.1f}")
            out[name] = dict(set_get=sg, get=g, step=stp, pure_output=po, pure_step=ps)
        finally:
            s.close()
    return out


class _Timer:
    """Wraps an FMI function, accumulating the time spent inside it."""

    def __init__(self, f):
        self.f, self.t, self.n = f, 0.0, 0

    def __call__(self, *a):
        t0 = time.perf_counter()
        r = self.f(*a)
        self.t += time.perf_counter() - t0
        self.n += 1
        return r


def _wrapper_cost():
    """Time a _Timer adds per call (outside the timed interval), to subtract from the master's
    share: measured on a no-op."""
    noop = lambda *a: 0
    w = _Timer(noop)
    t_wrapped = per_call(lambda: w(1, 2, 3, 4))
    t_bare = per_call(lambda: noop(1, 2, 3, 4))
    inside = w.t / max(1, w.n)
    return max(0.0, t_wrapped - t_bare - inside), inside


def bench_scenario(name: str, ssp_dir: Path, T: float):
    from orchestrator import master, scenarios, stability
    from orchestrator.master import CoSimulation
    sc = scenarios.SCENARIOS[name]
    h = sc.step
    n = int(round(T / h))
    T = n * h
    timers = {}
    orig = master._Instance.instantiate

    def instantiate(self):
        orig(self)
        for attr in ("_set", "_get", "_step"):
            tm = _Timer(getattr(self, attr))
            timers[(self.name, attr)] = tm
            setattr(self, attr, tm)

    master._Instance.instantiate = instantiate
    try:
        spec = scenarios.load(name, ssp_dir)
        sim = CoSimulation(spec, h, T, record=["plant.q0", "plant.q1", "plant.q2"], decimation=max(1, int(round(1e-3 / h))),
                           quiet=True)
        t0 = time.perf_counter()
        sim.run()
        wall = time.perf_counter() - t0
    finally:
        master._Instance.instantiate = orig
    loop_t = sim.timing["exchange_s"] + sim.timing["do_step_s"]       # the stepping loop only
    setup = wall - loop_t
    extra, _ = _wrapper_cost()
    n_calls = sum(tm.n for tm in timers.values())
    inside = sum(tm.t for tm in timers.values())
    master_s = loop_t - inside - extra * n_calls
    n_fmu = len(spec.components)
    per_inst = {}
    for (inst, attr), tm in timers.items():
        per_inst.setdefault(inst, {})[attr] = tm.t / n * 1e6

    # in-process: the same work on the pure objects (the map replays the master bitwise)
    comps = stability.pure_components(name)
    loop = stability.SampledLoop(comps, h, "gauss-seidel", dead_zone=True)
    z = loop.initial_state()
    n_in = min(n, max(200, int(round(0.05 / h))))       # enough steps for a stable per-step time
    t0 = time.perf_counter()
    for _ in range(n_in):
        z = loop.step(z)
    inproc = (time.perf_counter() - t0) / n_in
    ext = "" if T >= 20 - 1e-9 else " (extrapolated)"
    k20 = 20.0 / T
    key = "paper_wall_s" if name.startswith("paper") else "practical_wall_s"
    print(f"== 5. {name}: {n} steps of {h:g} s ({T:g} s), Gauss-Seidel")
    print(f"  wall {wall:.2f} s (set-up {setup:.2f} s, loop {loop_t:.2f} s); 20 s: {setup + loop_t * k20:.1f} s{ext} "
          f"{goal(setup + loop_t * k20, key, 's')}")
    print(f"  per step: loop {loop_t / n * 1e6:.0f} us = inside FMI calls {inside / n * 1e6:.0f} us "
          f"+ master {master_s / n * 1e6:.1f} us ({master_s / n / n_fmu * 1e6:.2f} us per FMU per step "
          f"{goal(master_s / n / n_fmu * 1e6, 'master_us_per_fmu_step')}); master's own split: "
          f"exchange {sim.timing['exchange_s'] / n * 1e6:.0f} us, doStep {sim.timing['do_step_s'] / n * 1e6:.0f} us")
    print(f"  inside FMI per instance (us/step): " + ", ".join(
        f"{inst} set {d.get('_set', 0):.0f} get {d.get('_get', 0):.0f} step {d.get('_step', 0):.0f}" for inst, d in per_inst.items()))
    print(f"  in-process loop over the pure objects: {inproc * 1e6:.0f} us/step -> 20 s {inproc * 20 / h:.1f} s; "
          f"co-simulation / in-process = {loop_t / n / inproc:.2f}; FMU wrappers (inside FMI - in-process) "
          f"{(inside / n - inproc) * 1e6:.0f} us/step")
    return dict(name=name, steps=n, h=h, wall=wall, setup=setup, loop=loop_t, inside_us=inside / n * 1e6,
                master_us=master_s / n * 1e6, master_us_per_fmu=master_s / n / n_fmu * 1e6, inproc_us=inproc * 1e6,
                wall20=setup + loop_t * k20, per_instance=per_inst, timing=sim.timing)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true", help="short horizons (smoke run)")
    g.add_argument("--full", action="store_true", help="20 s everywhere")
    ap.add_argument("--fmu-dir", type=Path, help="built FMUs (default: build them into a temporary folder)")
    ap.add_argument("--skip-paper", action="store_true", help="skip the 50-us paper scenario")
    ap.add_argument("--only", choices=["plant", "controllers", "scenarios"], action="append")
    args = ap.parse_args(argv)
    paper_T, practical_T, plant_T = (0.05, 1.0, 2.0) if args.quick else (20.0, 20.0, 20.0) if args.full else (1.0, 20.0, 20.0)
    tmp = Path(tempfile.mkdtemp(prefix="bench_"))
    try:
        from orchestrator import scenarios
        fmu_dir = args.fmu_dir
        if fmu_dir is None:
            from fmus.build import build_all
            fmu_dir = tmp / "fmus"
            build_all(out_dir=fmu_dir, quiet=True)
        ssp_dir = tmp / "ssp"
        scenarios.build_ssps(fmu_dir, ssp_dir)
        import platform
        print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}, "
              f"horizons: paper {paper_T:g} s, practical {practical_T:g} s, plant-only {plant_T:g} s")
        only = set(args.only or ["plant", "controllers", "scenarios"])
        if "plant" in only:
            bench_plant(fmu_dir, plant_T)
        if "controllers" in only:
            bench_controllers(fmu_dir)
        if "scenarios" in only:
            if not args.skip_paper:
                bench_scenario("paper_wAFA", ssp_dir, paper_T)
            bench_scenario("practical_wAFA", ssp_dir, practical_T)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
