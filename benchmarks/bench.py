"""Benchmark script (not a test): where the time of a co-simulation goes, side by side.

    .venv/bin/python benchmarks/bench.py [--quick | --full] [--repeats N] [--fmu-dir DIR] [--native-dir DIR]
                                         [--json FILE] [--only SECTION ...]

One run reports:
  1. kernels, in-process, per call: the numpy reference and the compiled kernel of the plant's
     right-hand side (Eq. 8), one plant step over 50 us and 1 ms (paper; practical: hubs), the
     slow controller's output and update, the fast controller's tau_f, the dead zone;
  2. FMU calls through fmpy's raw ctypes functions (what the master calls), per call: set the
     inputs, read the outputs (direct feedthrough: computed on read), doStep, for each of our
     FMUs and for two twins built on the fly, pythonfmu FMUs with the same variables and
     dependencies that compute nothing: the bare twin does no Python work per call (the
     floor: pythonfmu's C++ wrapper alone), the default twin uses pythonfmu's own
     per-variable getters and setters; the plant's doStep at 50 us and 1 ms on both of its
     paths (compiled, numpy);
  3. the 20 s scenarios at their default steps (paper 50 us, practical 1 ms), Gauss-Seidel:
     the floor (the five bare twins driven by a bare loop of the same raw calls with no master
     around it, and by our master), the default twins in our master, our FMUs, per step and as
     a ratio to the floor; our FMUs with minimal recording (3 variables every ~1 ms) and as
     `spacerobot run` runs them (every output, every ~1 ms: every step at 1 ms), and without
     the plant's two invariants (energy, angular momentum, computed by the FMU when read) to
     show which share of the recording cost is the master's and which the FMU's;
  4. the monolithic reference (orchestrator/monolithic.py, BDF) over 20 s on the compiled
     kernels and on numpy, and co-simulation / monolithic;
  5. the native C FMUs (fmus/native_build.py, built on the fly unless --native-dir): per call
     beside a trivial native FMU (`TRIVIAL_C`, every fmi2 function doing nothing: the native
     floor) and the bare pythonfmu twin (the pythonfmu floor); the native plant's doStep at 50 us
     and 1 ms; the paper and practical scenarios per step, interleaved: the trivial native FMUs
     in a bare loop and in our master, the native FMUs in our master (Gauss-Seidel, default step)
     and on the native SSPs in libcosim (Jacobi: the paper at 10 us, its 50 us being beyond the
     Jacobi limit), against the pythonfmu floor, with where the time goes (ctypes calls, the
     master's Python, the models' own work); co-simulation on native FMUs / monolithic.
The FMUs are the registry's (fmus/registry.py), in its order.
Every figure is the minimum over `--repeats` repeats (the machine is shared: the minimum is
the least disturbed). Horizons: --quick (paper 0.2 s, practical 2 s, monolithic 2 s), default
(paper 2 s, practical and monolithic 20 s), --full (20 s everywhere); a horizon shorter than
20 s is extrapolated to 20 s by its per-step time (set-up added once) and marked so.
"""
from __future__ import annotations

import os

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):   # as orchestrator/__init__.py
    os.environ.setdefault(_name, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Optional

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from fmus.pythonfmu_compat import LAUNCHER_GUARD  # noqa: E402
from fmus.registry import FMUS  # noqa: E402
from plant import table1  # noqa: E402

GOALS = {"rhs_us": 3.0, "plant_step_50us_us": 15.0, "plant_step_1ms_us": 120.0, "controller_set_get_us": 6.0,
         "paper_ratio_to_floor": 2.5, "practical_wall_s": 2.0, "cosim_over_monolithic": 1.0,
         "default_recording_over_minimal": 1.15,
         # issue 19: the native C FMUs, as ratios in one run
         "native_paper_over_pythonfmu_floor": 1.0, "native_paper_libcosim_over_pythonfmu_floor": 0.6,
         "native_cosim_over_monolithic": 1.0}
MODELS = tuple(e.model for e in FMUS)        # every FMU of the registry (fmus/registry.py), in its order
MINIMAL_RECORD = ["plant.q0", "plant.q1", "plant.q2"]
INVARIANTS = ("plant.energy", "plant.angular_momentum")
REPEATS = 5


def per_call(f, repeats=REPEATS, min_time=0.05):
    """Minimum over `repeats` of the time per call (s); calls per repeat chosen to last
    about min_time."""
    n, t = 1, 0.0
    while t < min_time:
        t0 = time.perf_counter()
        for _ in range(n):
            f()
        t = time.perf_counter() - t0
        if t < min_time:
            n *= 2
    best = t / n
    for _ in range(repeats - 1):
        t0 = time.perf_counter()
        for _ in range(n):
            f()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def verdict(value, key):
    g = GOALS[key]
    return f"goal <= {g:g}: {'met' if value <= g else 'MISSED x%.2f' % (value / g)}"


# --------------------------------------------------------------------------- trivial twins
TWIN = '''
from xml.etree.ElementTree import SubElement
from pythonfmu import Fmi2Slave, Fmi2Causality, Fmi2Variability, Fmi2Initial, Real, Integer, Boolean

VARIABLES = {variables!r}
DEPENDENCIES = {dependencies!r}


class {model}(Fmi2Slave):
    """Trivial twin of {original}: the same variables and dependencies, no computation."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        types = {{"Real": Real, "Integer": Integer, "Boolean": Boolean}}
        for name, kind, causality, variability, initial, start in VARIABLES:
            setattr(self, name, {{"Real": 0.0, "Integer": 0, "Boolean": False}}[kind] if start is None else start)
            self.register_variable(types[kind](name, causality=getattr(Fmi2Causality, causality),
                                               variability=getattr(Fmi2Variability, variability),
                                               initial=None if initial is None else getattr(Fmi2Initial, initial),
                                               start=start))

    def do_step(self, current_time, step_size):
        return True
{bare}
    def to_xml(self, model_options=dict()):
        root = super().to_xml(model_options)
        index = {{v.name: i + 1 for i, v in enumerate(self.vars.values())}}
        structure = root.find("ModelStructure")
        for child in list(structure):
            structure.remove(child)
        outputs = SubElement(structure, "Outputs")
        for name, deps in DEPENDENCIES.items():
            SubElement(outputs, "Unknown", {{"index": str(index[name]), "dependencies": " ".join(str(index[d]) for d in deps)}})
        return root
'''


BARE = '''
    # no Python work at all per call: what pythonfmu's C++ wrapper alone costs
    def get_real(self, vrs):
        return [0.0] * len(vrs)

    def set_real(self, vrs, values):
        pass
'''


def build_twins(fmu_dir: Path, out_dir: Path, bare: bool = True) -> dict:
    """A trivial pythonfmu twin of every FMU in fmu_dir (same variable names, types,
    causalities and output dependencies), built into out_dir; {model name: path}. bare: its
    get_real/set_real do no Python work at all (the floor of pythonfmu's C++ wrapper); else
    pythonfmu's own per-variable getters and setters."""
    from fmpy import read_model_description
    from pythonfmu.builder import FmuBuilder
    twins = {}
    out_dir.mkdir(parents=True, exist_ok=True)
    for fmu in (fmu_dir / f"{m}.fmu" for m in MODELS):
        md = read_model_description(str(fmu))
        variables = []
        for v in md.modelVariables:
            start = v.start
            if v.type == "Real":
                start = float(start) if start is not None else 0.0
            elif v.type == "Integer":
                start = int(start)
            elif v.type == "Boolean":
                start = start in ("true", "1", True)
            initial = {"parameter": "exact", "output": "calculated"}.get(v.causality)
            variables.append((v.name, v.type, v.causality, v.variability, initial,
                              start if v.causality in ("parameter", "input") else None))
        deps = {u.variable.name: [d.name for d in (u.dependencies or [])] for u in md.outputs}
        # a model name of its own: pythonfmu imports every FMU's launcher into one sys.modules,
        # so a twin named like the original would silently run the original's class
        model = f"{'Bare' if bare else 'Twin'}{md.modelName}"
        with tempfile.TemporaryDirectory() as tmp:
            script = Path(tmp) / f"{model}.py"
            # (with the launcher guard of fmus/pythonfmu_compat.py: without it pythonfmu 0.7
            # over-releases the script's namespace at every instantiation and the host crashes)
            script.write_text(TWIN.format(variables=variables, dependencies=deps, model=model, original=md.modelName,
                                          bare=BARE if bare else "")
                              + "\nimport ctypes as _ctypes\n" + LAUNCHER_GUARD)
            twins[md.modelName] = Path(FmuBuilder.build_FMU(script, dest=out_dir))
        for name in list(sys.modules):
            if name == model:
                del sys.modules[name]
    return twins


# --------------------------------------------------------------------------- one FMU, raw calls
class Slave:
    """One FMU through the FMU driver (orchestrator/fmu.py), with the raw ctypes functions and
    preallocated arguments the master uses."""

    def __init__(self, path: Path, parameters=None):
        from orchestrator.fmu import Fmu, double_pointer, vr_array
        self.fmu = Fmu(path, "bench").instantiate()
        self.fmu.initialize(parameters)
        self._set, self._get, self._step = self.fmu.fmi2SetReal, self.fmu.fmi2GetReal, self.fmu.fmi2DoStep
        self.c = self.fmu.component
        self.t = 0.0
        self.inputs = self.fmu.inputs
        self.outputs = [n for n in self.fmu.outputs if n not in ("energy", "angular_momentum")]
        self.in_vr = vr_array([self.fmu.vr[n] for n in self.inputs])
        self.in_buf = np.zeros(max(1, len(self.inputs)))
        self.in_ptr = double_pointer(self.in_buf)
        self.out_vr = vr_array([self.fmu.vr[n] for n in self.outputs])
        self.out_buf = np.zeros(len(self.outputs))
        self.out_ptr = double_pointer(self.out_buf)

    def set(self):
        self._set(self.c, self.in_vr, len(self.inputs), self.in_ptr)

    def get(self):
        self._get(self.c, self.out_vr, len(self.outputs), self.out_ptr)

    def step(self, h):
        s = self._step(self.c, self.t, h, 1)
        self.t += h
        return s

    def close(self):
        failure = self.fmu.free()
        if failure is not None:
            raise failure


# ----------------------------------------------------------------------------------- sections
def bench_kernels():
    from controllers import compiled as cc
    from controllers.dead_zone import DeadZoneParameters, actuator_output
    from controllers.dsc import SlowController
    from controllers.lqr import FastController
    from plant.compiled import CompiledPlant, library
    from plant.integrator import PlantIntegrator
    from plant.model import SpaceRobotModel
    from plant.parameters import PlantParameters
    plib, why = library()
    clib, _ = cc.library()
    print(f"== 1. kernels, in-process, us per call (numpy reference | compiled; {why})")
    out = {}
    model = SpaceRobotModel()
    N = model.layout.n
    x = np.zeros(N); x[:3] = table1.Q_INITIAL; x[3:] = 1e-3
    v = np.full(N, 0.01)
    tau = np.array([1.0, -2.0, 0.5])
    rows = []
    if plib is not None:
        kernel = CompiledPlant(model, plib)
        a = np.empty(N)
        args = (kernel._sp, x.ctypes.data, v.ctypes.data, tau.ctypes.data, a.ctypes.data)
        rows.append(("plant right-hand side (Eq. 8)", lambda: model.accelerations(x, v, tau),
                     lambda: kernel._acc(*args), "rhs_us"))
    for label, params, h in (("plant step, paper, 50 us", PlantParameters(), 5e-5),
                             ("plant step, paper, 1 ms", PlantParameters(), 1e-3),
                             ("plant step, practical, 1 ms", PlantParameters(hub_inertia=(0.05, 0.05)), 1e-3)):
        m = SpaceRobotModel(params)
        integ = PlantIntegrator(m, x_ref=x)
        y = np.r_[x, v]
        yo = np.empty_like(y)
        label = f"{label} ({integ.substeps(h)} RK4 substeps)"
        fast = None
        if integ.kernel is not None:
            k, n_sub = integ.kernel, integ.substeps(h)
            py, pt, po = y.ctypes.data, tau.ctypes.data, yo.ctypes.data
            fast = lambda k=k, n_sub=n_sub, h=h: k._rk4(k._sp, py, pt, h, n_sub, po)
        rows.append((label, lambda integ=integ, y=y, h=h: integ.step_numpy(y, tau, h), fast,
                     {5e-5: "plant_step_50us_us", 1e-3: "plant_step_1ms_us"}[h] if "paper" in label else None))
    q = np.array(table1.Q_INITIAL); dq = np.array([0.1, -0.2, 0.3]); qd = np.array(table1.Q_DESIRED)
    u_s = np.r_[q, dq, qd, np.zeros(3)]
    slow = SlowController()
    xs = slow.initial_state(q, dq, qd, np.zeros(3))
    fast_c = FastController()
    u_f = np.r_[q, 1e-3, -1e-4, 2e-3, 1e-4, 1e-3, dq, 1e-2, -1e-3, 2e-2, 1e-3, 1e-2, 5.0, -10.0, 20.0]
    dz = DeadZoneParameters()
    u_a = np.array([5.0, -10.0, 20.0, 0.1, 2.0, -3.0])
    o3, xo = np.empty(3), np.empty_like(xs)
    ks = kf = kd = None
    if clib is not None:
        ks = cc.CompiledSlowController(slow, clib).bind(xs.copy(), u_s, o3, xo)
        kf = cc.CompiledFastController(fast_c, clib).bind(u_f, o3)
        kd = cc.CompiledDeadZone(dz, clib).bind(u_a, o3)
    rows += [("slow controller output (Eq. 34)", lambda: slow.output(xs, q, dq, qd, np.zeros(3)),
              ks and ks[0], None),
             ("slow controller update (Eqs. 26, 35, 36)", lambda: slow.update(xs, q, dq, qd, np.zeros(3), 5e-5),
              ks and (lambda: ks[1](5e-5)), None),
             ("fast controller tau_f (Eqs. 14, 57)",
              lambda: fast_c.output(u_f[:3], u_f[8:11], u_f[3:8], u_f[11:16], u_f[16:]), kf, None),
             ("dead zone (Eq. 21)", lambda: actuator_output(u_a[:3], u_a[3:], dz), kd, None)]
    for label, numpy_f, compiled_f, goal in rows:
        t_np = per_call(numpy_f) * 1e6
        t_c = per_call(compiled_f) * 1e6 if compiled_f else float("nan")
        g = f"  ({verdict(t_c, goal)})" if goal else ""
        print(f"  {label:50s} {t_np:9.2f} | {t_c:7.2f}   x{t_np / t_c:5.1f}{g}")
        out[label] = {"numpy_us": t_np, "compiled_us": t_c}
    return out


def bench_fmu_calls(fmu_dir: Path, twins: dict):
    """twins: {"bare": the floor (no Python work per call), "pythonfmu": pythonfmu's own
    per-variable getters and setters}."""
    print("== 2. FMU calls through fmpy (raw ctypes), us per call: ours | bare twin (the floor) | "
          "pythonfmu-default twin")
    print(f"  {'FMU':18s} {'set inputs':>24s} {'get outputs':>24s} {'set + get':>24s} {'doStep 50 us':>24s}")
    inputs = {"SlowController": np.r_[table1.Q_INITIAL, 0.1, -0.2, 0.3, table1.Q_DESIRED, 0, 0, 0],
              "FastController": np.r_[table1.Q_INITIAL, 1e-3, -1e-4, 2e-3, 1e-4, 1e-3, 0.1, -0.2, 0.3,
                                      1e-2, -1e-3, 2e-2, 1e-3, 1e-2, 5.0, -10.0, 20.0],
              "DeadZoneActuator": np.array([5.0, -10.0, 20.0, 0.1, 2.0, -3.0]),
              "SpaceRobotPlant": np.array([1.0, -2.0, 0.5])}
    out = {}
    for model in MODELS:
        row = {}
        for who, path in (("ours", fmu_dir / f"{model}.fmu"), ("bare", twins["bare"][model]),
                          ("pythonfmu", twins["pythonfmu"][model])):
            s = Slave(path)
            try:
                if s.inputs:
                    s.in_buf[:] = inputs[model]
                    s.set()
                row[who] = {"set": per_call(s.set) * 1e6 if s.inputs else 0.0,
                            "get": per_call(s.get) * 1e6,
                            "set_get": per_call(lambda: (s.set() if s.inputs else None, s.get())) * 1e6,
                            "step": per_call(lambda: s.step(5e-5)) * 1e6}
            finally:
                s.close()
        o, b, t = row["ours"], row["bare"], row["pythonfmu"]
        cell = lambda k: f"{o[k]:6.2f} | {b[k]:6.2f} | {t[k]:6.2f}"
        extra = f"  ({verdict(o['set_get'], 'controller_set_get_us')})" if model in inputs and model != "SpaceRobotPlant" else ""
        print(f"  {model:18s} {cell('set'):>24s} {cell('get'):>24s} {cell('set_get'):>24s} {cell('step'):>24s}{extra}")
        out[model] = row
    print("  plant doStep (the master's raw call), us:")
    for compiled in (True, False):
        s = Slave(fmu_dir / "SpaceRobotPlant.fmu", parameters={"compiled_kernels": compiled})
        try:
            s.in_buf[:] = inputs["SpaceRobotPlant"]
            s.set()
            for h, goal in ((5e-5, "plant_step_50us_us"), (1e-3, "plant_step_1ms_us")):
                t = per_call(lambda: s.step(h), repeats=3 if not compiled else REPEATS) * 1e6
                out[f"plant_doStep_{h:g}_{'compiled' if compiled else 'numpy'}"] = t
                g = f"  ({verdict(t, goal)})" if compiled else ""
                print(f"    {'compiled' if compiled else 'numpy   '}  h = {h * 1e6:6.0f} us: {t:9.1f}{g}")
        finally:
            s.close()
    return out


def _spec_for(name: str, ssp_dir: Path, components=None):
    from orchestrator import scenarios
    spec = scenarios.load(name, ssp_dir)
    if components is not None:        # the trivial twins in place of our FMUs
        spec.components = {inst: components[scenarios.COMPONENTS[inst]] for inst in spec.components}
    return spec


def _master_per_step(spec, h, T, repeats, record=MINIMAL_RECORD):
    """(min over repeats of the loop's time per step, set-up time of the best run), recorded
    as `spacerobot run` records by default (runs.default_decimation); record None: every
    output (the default), else those variables."""
    from orchestrator.master import CoSimulation
    from orchestrator.runs import default_decimation
    best = (float("inf"), 0.0)
    for _ in range(repeats):
        sim = CoSimulation(spec, h, T, record=record, decimation=default_decimation(h), quiet=True)
        sim.run()
        loop = sim.timing["exchange_s"] + sim.timing["do_step_s"]
        best = min(best, (loop / sim.n_steps, sim.timing["wall_s"] - loop))
    return best


def _recording_per_step(spec, h, T, repeats):
    """Our FMUs' loop time per step with minimal recording, the default recording, and the
    default without the plant's invariants; the three interleaved within each repeat (the
    machine is shared: a disturbance then hits all three alike), min over repeats."""
    from orchestrator.master import CoSimulation
    with CoSimulation(spec, h, T, quiet=True).open(initialize=False) as session:
        every = session.names
    variants = {"minimal": MINIMAL_RECORD, "default": None,
                "default_without_invariants": [n for n in every if n not in INVARIANTS]}
    best = {k: (float("inf"), 0.0) for k in variants}
    for _ in range(repeats):
        for k, record in variants.items():
            best[k] = min(best[k], _master_per_step(spec, h, T, 1, record))
    return best


def _bare_per_step(spec, h, T, repeats):
    """The same raw FMI calls in the same Gauss-Seidel order, with the same prebuilt ctypes
    arguments as our master (orchestrator/master.py `_plan`), with no master around them (no
    gather, no status check, no recording)."""
    import ctypes
    from orchestrator.fmu import Fmu
    from orchestrator.master import _Layout, _component, _plan, execution_order
    instances = {n: Fmu(p, n) for n, p in spec.components.items()}
    try:
        order = execution_order(spec, instances)
        layout = _Layout(spec, instances, order, ["plant.q0"], 2)
        for n in order:
            inst = instances[n]
            inst.instantiate()
            inst.initialize()
        io = [layout.io[n] for n in order]
        calls = [(f, args) for f, args, *_ in _plan(io, False)[(False, False)]]
        steps = [(x.inst.fmi2DoStep, _component(x)) for x in io]
        h_arg, one = ctypes.c_double(h), ctypes.c_int(1)
        n = int(round(T / h))
        best = float("inf")
        for _ in range(repeats):
            t0 = time.perf_counter()
            for k in range(n):
                t = k * h
                for f, args in calls:
                    f(*args)
                for f, c in steps:
                    f(c, t, h_arg, one)
            best = min(best, (time.perf_counter() - t0) / n)
        return best
    finally:
        for inst in instances.values():
            inst.free()


def bench_scenarios(ssp_dir: Path, twins: dict, horizons: dict, repeats: int):
    from orchestrator import scenarios
    print("== 3. scenarios, Gauss-Seidel, default steps: us per step (min of repeats) and 20 s wall")
    out = {}
    for name in ("paper_wAFA", "practical_wAFA"):
        h = scenarios.SCENARIOS[name].step
        T = horizons[name]
        n = int(round(T / h))
        floor_bare = _bare_per_step(_spec_for(name, ssp_dir, twins["bare"]), h, T, repeats)
        floor_master, _ = _master_per_step(_spec_for(name, ssp_dir, twins["bare"]), h, T, repeats)
        default_master, _ = _master_per_step(_spec_for(name, ssp_dir, twins["pythonfmu"]), h, T, repeats)
        rec = _recording_per_step(_spec_for(name, ssp_dir), h, T, 1 if T >= 20 else repeats)
        ours, setup = rec["minimal"]
        default_rec, no_inv = rec["default"][0], rec["default_without_invariants"][0]
        n20 = int(round(20.0 / h))
        wall20 = setup + ours * n20
        ext = "" if T >= 20 - 1e-9 else f" (extrapolated from {n} steps)"
        print(f"  {name} ({n20} steps of {h * 1e6:g} us):")
        print(f"    floor: the five bare twins, raw calls in a bare loop {floor_bare * 1e6:7.1f} us/step; in our master "
              f"{floor_master * 1e6:7.1f} us/step (the master's own share {(floor_master - floor_bare) * 1e6:.1f} us); "
              f"pythonfmu-default twins in our master {default_master * 1e6:7.1f} us/step")
        print(f"    ours:  {ours * 1e6:7.1f} us/step = {ours / floor_bare:.2f} x the bare floor, "
              f"{ours / floor_master:.2f} x the master floor; 20 s: {wall20:.1f} s wall{ext}")
        key = "paper_ratio_to_floor" if name.startswith("paper") else "practical_wall_s"
        print(f"    ({verdict(ours / floor_bare if key.startswith('paper') else wall20, key)})")
        from orchestrator.runs import default_decimation
        dec = default_decimation(h)
        print(f"    recording every {'step' if dec == 1 else f'{dec}th step'}: minimal (3 variables) {ours * 1e6:7.1f} "
              f"us/step; default (every output, as `spacerobot run`) {default_rec * 1e6:7.1f} us/step = "
              f"{default_rec / ours:.3f} x minimal ({verdict(default_rec / ours, 'default_recording_over_minimal')}); "
              f"default without the plant's energy and angular momentum {no_inv * 1e6:7.1f} us/step = "
              f"{no_inv / ours:.3f} x minimal; 20 s with the default recording: {setup + default_rec * n20:.1f} s wall")
        out[name] = dict(h=h, floor_bare_us=floor_bare * 1e6, floor_master_us=floor_master * 1e6,
                         pythonfmu_twins_master_us=default_master * 1e6, ours_us=ours * 1e6,
                         ratio_bare=ours / floor_bare, ratio_master=ours / floor_master, wall20_s=wall20,
                         setup_s=setup, extrapolated=bool(ext), default_recording_us=default_rec * 1e6,
                         default_recording_without_invariants_us=no_inv * 1e6,
                         default_over_minimal=default_rec / ours, without_invariants_over_minimal=no_inv / ours,
                         default_recording_wall20_s=setup + default_rec * n20)
    return out


def monolithic_run(T: float, compiled: bool, repeats: int):
    """The monolithic reference over T s, the run with the least wall time of `repeats` (its wall
    moved 6.5-12.6 s between single runs on an idle machine: a ratio against one run is noise)."""
    from orchestrator.monolithic import MonolithicConfig, simulate
    return min((simulate(MonolithicConfig(compiled=compiled, t_end=T)) for _ in range(max(1, repeats))),
               key=lambda r: r.wall_time)


def bench_monolithic(T: float, cosim_wall20: float, repeats: int):
    print(f"== 4. monolithic reference (BDF, rtol 1e-6), {T:g} s of the paper loop, min of {repeats}")
    out = {}
    for compiled in (True, False):
        r = monolithic_run(T, compiled, repeats if compiled else 1)
        wall20 = r.wall_time * 20.0 / T
        ext = "" if T >= 20 else " (extrapolated)"
        print(f"  {'compiled' if compiled else 'numpy   '}: {r.wall_time:6.2f} s ({r.nfev} right-hand sides); "
              f"20 s: {wall20:.1f} s{ext}; co-simulation (paper, 20 s) / monolithic = {cosim_wall20 / wall20:.2f}"
              + (f" ({verdict(cosim_wall20 / wall20, 'cosim_over_monolithic')})" if compiled else ""))
        out["compiled" if compiled else "numpy"] = dict(wall_s=r.wall_time, wall20_s=wall20, nfev=r.nfev,
                                                        ratio=cosim_wall20 / wall20)
    return out


# --------------------------------------------------------------------------- native C FMUs
# A trivial native FMU: every fmi2 function the hosts bind, computing nothing (the values set are
# what is read back; a doStep does nothing): the call cost of a C FMU through ctypes, the native
# floor, as the bare twins are the pythonfmu floor. One per model, with its model description.
TRIVIAL_C = r"""
#include <stdlib.h>
#include <string.h>
#define N_VALUES 4096
const char *fmi2GetTypesPlatform(void) { return "default"; }
const char *fmi2GetVersion(void) { return "2.0"; }
void *fmi2Instantiate(const char *a, int b, const char *c, const char *d, const void *e, int f, int g)
{ return calloc(N_VALUES, sizeof(double)); }
void fmi2FreeInstance(void *c) { free(c); }
int fmi2SetReal(void *c, const unsigned *vr, size_t n, const double *v)
{ double *x = c; for (size_t i = 0; i < n; i++) x[vr[i]] = v[i]; return 0; }
int fmi2GetReal(void *c, const unsigned *vr, size_t n, double *v)
{ const double *x = c; for (size_t i = 0; i < n; i++) v[i] = x[vr[i]]; return 0; }
int fmi2GetInteger(void *c, const unsigned *vr, size_t n, int *v) { memset(v, 0, n * sizeof *v); return 0; }
int fmi2GetBoolean(void *c, const unsigned *vr, size_t n, int *v) { memset(v, 0, n * sizeof *v); return 0; }
int fmi2GetString(void *c, const unsigned *vr, size_t n, const char **v) { for (size_t i = 0; i < n; i++) v[i] = ""; return 0; }
int fmi2DoStep(void *c, double t, double h, int no_prior) { return 0; }
#define NOTHING(name) int name(void) { return 0; }
NOTHING(fmi2SetDebugLogging) NOTHING(fmi2SetupExperiment) NOTHING(fmi2EnterInitializationMode)
NOTHING(fmi2ExitInitializationMode) NOTHING(fmi2Terminate) NOTHING(fmi2Reset) NOTHING(fmi2SetInteger)
NOTHING(fmi2SetBoolean) NOTHING(fmi2SetString) NOTHING(fmi2GetFMUstate) NOTHING(fmi2SetFMUstate)
NOTHING(fmi2FreeFMUstate) NOTHING(fmi2SerializedFMUstateSize) NOTHING(fmi2SerializeFMUstate)
NOTHING(fmi2DeSerializeFMUstate) NOTHING(fmi2GetDirectionalDerivative) NOTHING(fmi2SetRealInputDerivatives)
NOTHING(fmi2GetRealOutputDerivatives) NOTHING(fmi2CancelStep) NOTHING(fmi2GetStatus) NOTHING(fmi2GetRealStatus)
NOTHING(fmi2GetIntegerStatus) NOTHING(fmi2GetBooleanStatus) NOTHING(fmi2GetStringStatus)
"""


def build_trivial_native(fmu_dir: Path, out_dir: Path, cc: str) -> dict:
    """A trivial native FMU (`TRIVIAL_C`) for every FMU of the registry in fmu_dir, with that FMU's
    model description as the native build writes it; {model: path}."""
    import subprocess
    import zipfile
    from fmpy import read_model_description
    from fmus import native_build
    from plant import native
    out_dir.mkdir(parents=True, exist_ok=True)
    src = out_dir / "trivial.c"
    src.write_text(TRIVIAL_C)
    lib = out_dir / "trivial.so"
    flags = [f for f in native.CFLAGS if not f.startswith("-fvisibility")]     # every function exported
    subprocess.run([cc, *flags, "-o", str(lib), str(src)], check=True, capture_output=True)
    out = {}
    for model in MODELS:
        with zipfile.ZipFile(fmu_dir / f"{model}.fmu") as z:
            xml = z.read("modelDescription.xml")
        md = read_model_description(str(fmu_dir / f"{model}.fmu"))
        assert max(v.valueReference for v in md.modelVariables) < 4096
        path = out_dir / f"{model}.fmu"
        with zipfile.ZipFile(path, "w") as z:
            z.writestr("modelDescription.xml", native_build.native_model_description(xml, model, md.guid))
            z.write(lib, f"binaries/{native_build.PLATFORM}/{native_build.identifier(model)}.so")
        out[model] = path
    return out


# libcosim stepping an SSP (no observer), in a child process: the best of `repeats` of the time of
# ex.step(n) after the first step (which initializes), per step; JSON on the last line. With "pin",
# the process (and so libcosim's thread pool, created later) is confined to one CPU first, as
# `taskset -c 0` would (docs/hosts.md: on this 2-core VM its threads cost less on one core).
_LIBCOSIM_TIMING = """
import json, os, sys, time
if sys.argv[5] == "pin":
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import log_output_level, CosimLogLevel
ssp, step, n, repeats = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
log_output_level(CosimLogLevel.ERROR)
best = float("inf")
for _ in range(repeats):
    ex = CosimExecution.from_ssp_file(ssp, step_size=int(round(step * 1e9)))
    assert ex.step(1)
    t0 = time.perf_counter()
    ok = ex.step(n)
    dt = time.perf_counter() - t0
    assert ok, "libcosim step failed"
    best = min(best, dt / n)
    del ex
print(json.dumps({"per_step_s": best}))
"""


def libcosim_per_step(ssp: Path, h: float, n: int, repeats: int, pin: bool = False):
    """libcosim's time per step on `ssp` (its fixed-step Jacobi algorithm, its thread pool; with
    `pin`, the whole process on one CPU), or None (with the reason printed) without libcosimpy."""
    import subprocess
    try:
        import libcosimpy  # noqa: F401
    except ImportError:
        print("    libcosim: libcosimpy not installed (pip install -e '.[external]'): not measured")
        return None
    res = subprocess.run([sys.executable, "-c", _LIBCOSIM_TIMING, str(ssp), repr(h), str(n), str(repeats),
                          "pin" if pin else "free"],
                         capture_output=True, text=True, timeout=3600)
    if res.returncode != 0:
        print(f"    libcosim failed on {ssp.name}: {res.stderr.strip()[-500:]}")
        return None
    return json.loads(res.stdout.strip().splitlines()[-1])["per_step_s"]


def bench_native(fmu_dir: Path, ssp_dir: Path, native_dir: Path, trivial: dict, twins: dict, horizons: dict,
                 repeats: int, monolithic_wall20: Optional[float], mono_T: float):
    """The native FMUs beside the pythonfmu floor (the bare twins) and the monolithic reference."""
    from orchestrator import scenarios
    nat = {m: native_dir / f"{m}.fmu" for m in MODELS}
    print("== 5. native C FMUs (fmus/native_build.py) beside the pythonfmu floor")
    print("  per call through fmpy (raw ctypes), us: native | trivial native (the native floor) | bare pythonfmu "
          "twin (the pythonfmu floor)")
    print(f"  {'FMU':18s} {'set inputs':>24s} {'get outputs':>24s} {'set + get':>24s} {'doStep 50 us':>24s}")
    out = {"calls": {}}
    inputs = {"SlowController": np.r_[table1.Q_INITIAL, 0.1, -0.2, 0.3, table1.Q_DESIRED, 0, 0, 0],
              "FastController": np.r_[table1.Q_INITIAL, 1e-3, -1e-4, 2e-3, 1e-4, 1e-3, 0.1, -0.2, 0.3,
                                      1e-2, -1e-3, 2e-2, 1e-3, 1e-2, 5.0, -10.0, 20.0],
              "DeadZoneActuator": np.array([5.0, -10.0, 20.0, 0.1, 2.0, -3.0]),
              "SpaceRobotPlant": np.array([1.0, -2.0, 0.5])}
    for model in MODELS:
        row = {}
        for who, path in (("native", nat[model]), ("trivial", trivial[model]), ("bare", twins["bare"][model])):
            s = Slave(path)
            try:
                if s.inputs:
                    s.in_buf[:] = inputs[model]
                    s.set()
                row[who] = {"set": per_call(s.set) * 1e6 if s.inputs else 0.0, "get": per_call(s.get) * 1e6,
                            "set_get": per_call(lambda: (s.set() if s.inputs else None, s.get())) * 1e6,
                            "step": per_call(lambda: s.step(5e-5)) * 1e6}
            finally:
                s.close()
        o, b, t = row["native"], row["trivial"], row["bare"]
        cell = lambda k: f"{o[k]:6.2f} | {b[k]:6.2f} | {t[k]:6.2f}"
        print(f"  {model:18s} {cell('set'):>24s} {cell('get'):>24s} {cell('set_get'):>24s} {cell('step'):>24s}")
        out["calls"][model] = row
    s = Slave(nat["SpaceRobotPlant"])
    try:
        s.in_buf[:] = inputs["SpaceRobotPlant"]
        s.set()
        for h, goal in ((5e-5, "plant_step_50us_us"), (1e-3, "plant_step_1ms_us")):
            t = per_call(lambda: s.step(h)) * 1e6
            out[f"plant_doStep_{h:g}_us"] = t
            print(f"  native plant doStep, h = {h * 1e6:6.0f} us: {t:8.1f} us  ({verdict(t, goal)})")
    finally:
        s.close()
    nat_ssp = ssp_dir.parent / "ssp_native"
    scenarios.build_ssps(native_dir, nat_ssp)
    # the same SSDs on the trivial native FMUs: libcosim's own floor (what no FMU can go below)
    triv_ssp = ssp_dir.parent / "ssp_trivial_native"
    scenarios.build_ssps(Path(trivial["Reference"]).parent, triv_ssp)
    print("  scenarios, us per step (min of repeats; our master: Gauss-Seidel at the default step, minimal "
          "recording; libcosim: Jacobi, no observer):")
    for name in ("paper_wAFA", "practical_wAFA"):
        h, T = scenarios.SCENARIOS[name].step, horizons[name]
        n = int(round(T / h))
        # interleaved within each repeat (the machine is shared: a disturbance then hits all alike)
        # (no bare loop on the real FMUs: it exchanges nothing, so the plant would run open loop)
        best = {k: float("inf") for k in ("py_floor", "triv_bare", "triv_master", "nat_master", "libcosim",
                                          "libcosim_floor", "libcosim_pinned", "libcosim_floor_pinned")}
        setup = float("inf")
        # libcosim is Jacobi: the paper's 50 us is beyond its Jacobi limit (17 us,
        # orchestrator/stability.py), so at 10 us (one RK4 substep either way: h_max 56 us)
        h_lc, n_lc = (1e-5 if name.startswith("paper") else h), n
        for _ in range(repeats):
            for pin, sfx in ((False, ""), (True, "_pinned")):
                lc = libcosim_per_step(nat_ssp / f"{name}.ssp", h_lc, n_lc, 1, pin)
                if lc is not None:
                    best["libcosim" + sfx] = min(best["libcosim" + sfx], lc)
                    best["libcosim_floor" + sfx] = min(best["libcosim_floor" + sfx], libcosim_per_step(
                        triv_ssp / f"{name}.ssp", h_lc, n_lc, 1, pin) or math.inf)
            best["py_floor"] = min(best["py_floor"], _bare_per_step(_spec_for(name, ssp_dir, twins["bare"]), h, T, 1))
            best["triv_bare"] = min(best["triv_bare"], _bare_per_step(_spec_for(name, ssp_dir, trivial), h, T, 1))
            best["triv_master"] = min(best["triv_master"], _master_per_step(_spec_for(name, ssp_dir, trivial), h, T, 1)[0])
            per_step, set_up = _master_per_step(_spec_for(name, ssp_dir, nat), h, T, 1)
            if per_step < best["nat_master"]:
                best["nat_master"], setup = per_step, set_up
        best = {k: None if math.isinf(v) else v for k, v in best.items()}
        py_floor, triv_bare, triv_master, nat_master = (best[k] for k in ("py_floor", "triv_bare", "triv_master",
                                                                          "nat_master"))
        ours_master, _ = _master_per_step(_spec_for(name, ssp_dir), h, T, 1)
        lc_py = libcosim_per_step(ssp_dir / f"{name}.ssp", h_lc, max(1, n_lc // 10), 1) \
            if not name.startswith("paper") else None
        n20 = int(round(20.0 / h))
        wall20 = setup + nat_master * n20
        ext = "" if T >= 20 - 1e-9 else f" (extrapolated from {n} steps)"
        print(f"  {name} ({n20} steps of {h * 1e6:g} us in 20 s):")
        print(f"    pythonfmu floor (five bare twins, bare loop) {py_floor * 1e6:7.1f}; our pythonfmu FMUs in our master "
              f"{ours_master * 1e6:7.1f}" + (f"; in libcosim {lc_py * 1e6:7.1f}" if lc_py else ""))
        print(f"    native floor (five trivial native FMUs): bare loop {triv_bare * 1e6:7.1f}, our master "
              f"{triv_master * 1e6:7.1f}")
        print(f"    native FMUs in our master {nat_master * 1e6:7.1f} = "
              f"{nat_master / py_floor:.2f} x the pythonfmu floor" +
              (f"  ({verdict(nat_master / py_floor, 'native_paper_over_pythonfmu_floor')})" if name.startswith("paper") else ""))
        for sfx, how in (("", "its threads free"), ("_pinned", "the process on one CPU")):
            lc, lc_floor = best["libcosim" + sfx], best["libcosim_floor" + sfx]
            if lc is not None:
                print(f"    native FMUs in libcosim (Jacobi, {h_lc * 1e6:g} us, {n_lc} steps, {how}) {lc * 1e6:7.1f} = "
                      f"{lc / py_floor:.2f} x the pythonfmu floor" +
                      (f"  ({verdict(lc / py_floor, 'native_paper_libcosim_over_pythonfmu_floor')})"
                       if name.startswith("paper") else ""))
            if lc_floor is not None:
                print(f"      libcosim's own floor (the five trivial native FMUs, same SSD and step) {lc_floor * 1e6:7.1f} "
                      f"= {lc_floor / py_floor:.2f} x the pythonfmu floor; the models' share in libcosim "
                      f"{((lc or lc_floor) - lc_floor) * 1e6:.1f}")
        print(f"    where our master's time goes per step: the raw ctypes calls {triv_bare * 1e6:.1f} (trivial FMUs, "
              f"bare loop), the master's Python {(triv_master - triv_bare) * 1e6:.1f} (trivial FMUs, master - bare "
              f"loop), the five models' own work {(nat_master - triv_master) * 1e6:.1f} (native - trivial, in our master)")
        print(f"    20 s on native FMUs in our master: {wall20:.1f} s wall{ext}")
        out[name] = dict(h=h, pythonfmu_floor_us=py_floor * 1e6, pythonfmu_ours_master_us=ours_master * 1e6,
                         pythonfmu_libcosim_us=lc_py * 1e6 if lc_py else None,
                         trivial_native_bare_us=triv_bare * 1e6, trivial_native_master_us=triv_master * 1e6,
                         native_master_us=nat_master * 1e6,
                         native_master_over_pythonfmu_floor=nat_master / py_floor,
                         libcosim_step=h_lc,
                         **{f"{what}{sfx}_us": best[key + sfx] * 1e6 if best[key + sfx] is not None else None
                            for sfx in ("", "_pinned")
                            for what, key in (("native_libcosim", "libcosim"), ("trivial_native_libcosim",
                                                                                 "libcosim_floor"))},
                         **{f"native_libcosim{sfx}_over_pythonfmu_floor": best["libcosim" + sfx] / py_floor
                            if best["libcosim" + sfx] is not None else None for sfx in ("", "_pinned")},
                         native_wall20_s=wall20, extrapolated=bool(ext))
    if monolithic_wall20 is None:
        monolithic_wall20 = monolithic_run(mono_T, True, repeats).wall_time * 20.0 / mono_T
    ratio = out["paper_wAFA"]["native_wall20_s"] / monolithic_wall20
    out["native_cosim_over_monolithic"] = ratio
    print(f"  paper, 20 s: co-simulation on native FMUs in our master {out['paper_wAFA']['native_wall20_s']:.1f} s / "
          f"monolithic (compiled, BDF) {monolithic_wall20:.1f} s = {ratio:.2f}  ({verdict(ratio, 'native_cosim_over_monolithic')})"
          + "".join(f" ({what} extrapolated per step from {t:g} s)" for what, t, short in
                    (("co-simulation", horizons["paper_wAFA"], out["paper_wAFA"]["extrapolated"]),
                     ("monolithic", mono_T, mono_T < 20)) if short))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true", help="short horizons (smoke run)")
    g.add_argument("--full", action="store_true", help="20 s everywhere")
    ap.add_argument("--repeats", type=int, default=3, help="repeats of each scenario run (the minimum counts)")
    ap.add_argument("--fmu-dir", type=Path, help="built FMUs (default: build them into a temporary folder)")
    ap.add_argument("--native-dir", type=Path, help="built native FMUs (default: build them from the FMUs into a "
                                                    "temporary folder, fmus/native_build.py)")
    ap.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    ap.add_argument("--only", choices=["kernels", "fmus", "scenarios", "monolithic", "native"], action="append")
    args = ap.parse_args(argv)
    if args.quick:
        horizons, mono_T = {"paper_wAFA": 0.2, "practical_wAFA": 2.0}, 2.0
    elif args.full:
        horizons, mono_T = {"paper_wAFA": 20.0, "practical_wAFA": 20.0}, 20.0
    else:
        horizons, mono_T = {"paper_wAFA": 2.0, "practical_wAFA": 20.0}, 20.0
    only = set(args.only or ["kernels", "fmus", "scenarios", "monolithic", "native"])
    tmp = Path(tempfile.mkdtemp(prefix="bench_"))
    figures = {"machine": f"{platform.node()} {platform.machine()}, python {platform.python_version()}, "
                          f"numpy {np.__version__}", "horizons": horizons, "repeats": args.repeats}
    try:
        from orchestrator import scenarios
        fmu_dir = args.fmu_dir
        if fmu_dir is None:
            from fmus.build import build_all
            fmu_dir = tmp / "fmus"
            build_all(out_dir=fmu_dir, quiet=True)
        ssp_dir = tmp / "ssp"
        scenarios.build_ssps(fmu_dir, ssp_dir)
        print(figures["machine"] + f"; horizons {horizons}, monolithic {mono_T:g} s, repeats {args.repeats}")
        twins = ({"bare": build_twins(fmu_dir, tmp / "bare", bare=True),
                  "pythonfmu": build_twins(fmu_dir, tmp / "twins", bare=False)}
                 if only & {"fmus", "scenarios", "native"} else {})
        if "kernels" in only:
            figures["kernels"] = bench_kernels()
        if "fmus" in only:
            figures["fmu_calls"] = bench_fmu_calls(fmu_dir, twins)
        cosim20 = None
        if "scenarios" in only:
            figures["scenarios"] = bench_scenarios(ssp_dir, twins, horizons, args.repeats)
            cosim20 = figures["scenarios"]["paper_wAFA"]["wall20_s"]
        if "monolithic" in only:
            figures["monolithic"] = bench_monolithic(mono_T, cosim20 if cosim20 else float("nan"), args.repeats)
        if "native" in only:
            from plant import native
            cc = native.find_compiler()
            if cc is None:
                print("== 5. native C FMUs: no C compiler found (set CC, or install cc/gcc/clang): not measured")
            else:
                native_dir = args.native_dir
                if native_dir is None:
                    from fmus import native_build
                    native_dir = tmp / "native"
                    native_build.build_native(native_dir, pythonfmu_dir=fmu_dir, cc=cc)
                trivial = build_trivial_native(fmu_dir, tmp / "trivial_native", cc)
                mono = figures.get("monolithic", {}).get("compiled", {}).get("wall20_s")
                figures["native"] = bench_native(fmu_dir, ssp_dir, native_dir, trivial, twins, horizons,
                                                 args.repeats, mono, mono_T)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if args.json:
        args.json.write_text(json.dumps(figures, indent=1))


if __name__ == "__main__":
    main()
