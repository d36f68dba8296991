"""`spacerobot sweep` (orchestrator/sweeps/): the spec and its errors, the design, the cache
keys, the one metrics function of the report and the sweeps, the metrics against the models',
and the engine on Dask: a local cluster of 2 worker processes, a crashing worker (a worker
plugin of this module), Ctrl-C, and a real `dask scheduler` with two `dask worker` processes
giving the same rows as the local cluster.

Short runs throughout (0.05-3 s of simulated time, tiny designs); the shipped studies run in
their quick variants."""
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from distributed.diagnostics.plugin import WorkerPlugin

from orchestrator import sweeps as sweep
from orchestrator.metrics import trajectory_metrics
from orchestrator.sweeps import SweepSpecError, design, load_spec, make_task, parse_spec, run_sweep
from orchestrator.sweeps import evaluation, records
from orchestrator.sweeps import run as sweep_run

PY = sys.executable
DASK = Path(sys.executable).parent / "dask"


def spec_of(**raw):
    return parse_spec(raw)


class CrashWorkers(WorkerPlugin):
    """A crash hook for the tests, on the workers only: it wraps the workers' `evaluate` so that
    a point setting `reference.duration` to a value of `always` makes its worker process exit
    abruptly, and one of `once` on its first attempt only (a marker file in `folder`)."""

    name = "test-sweep-crash"

    def __init__(self, folder, always, once):
        self.folder, self.always, self.once = str(folder), set(always), set(once)

    def setup(self, worker):
        self.original = original = evaluation.evaluate

        def evaluate(task, ssp=None):
            value = {f"{i}.{v}": x for i, v, x in task["overrides"]}.get("reference.duration")
            marker = Path(self.folder) / f"crashed-{task['key']}"
            if value in self.always or (value in self.once and not marker.exists()):
                marker.touch()
                os._exit(86)
            return original(task, ssp)
        evaluation.evaluate = evaluate

    def teardown(self, worker):
        evaluation.evaluate = self.original


@pytest.fixture(scope="module")
def client():
    """One local cluster (2 single-threaded worker processes) for the module's sweeps."""
    with sweep.connect(workers=2) as c:
        yield c


@pytest.fixture(scope="module")
def build_dir(ssp_dir, tmp_path_factory):
    """A build folder as `spacerobot build` lays it out (ssp/<scenario>.ssp), holding the
    session's packed SSPs."""
    d = tmp_path_factory.mktemp("build")
    (d / "ssp").symlink_to(ssp_dir, target_is_directory=True)
    return d


def on_worker(client, fn, *args):
    """fn(*args) on a worker process: one BLAS thread there (the nanny sets it), where this
    process's default of one per core made the plant's small products 10-20 times slower on
    this 2-core machine under load."""
    return client.submit(fn, *args, pure=False).result()


def monolithic_of(name, overrides, t_end):
    """(max |e| over the run, max |xi2_1|) of one monolithic run, as MonolithicResult computes them."""
    from orchestrator.monolithic import MonolithicConfig, simulate
    r = simulate(MonolithicConfig.from_scenario(name, overrides, t_end=t_end, output_interval=1e-3))
    return list(r.max_abs_error(0.0, t_end)), float(np.max(np.abs(r.delta[:, 2])))


def rows(table):
    """The table without the wall times (the only column that differs between runs)."""
    return table.drop(columns=["wall_s"]).reset_index(drop=True)


# ------------------------------------------------------------------------------ the spec
BAD_SPECS = [
    (dict(scenario="paper_wAFA", stoptime=2), "unknown key 'stoptime' (did you mean 'stop_time'?)"),
    (dict(scenario="paper_wAFA", kind="mono"), "kind = 'mono': must be one of"),
    (dict(scenario="papr_wAFA"), "scenario = 'papr_wAFA': not a shipped scenario"),
    (dict(scenario="missing.ssp"), "SSP file missing.ssp not found"),
    (dict(scenario="x.ssp", kind="monolithic"), "the monolithic kind runs the pure models of a shipped scenario"),
    (dict(scenario="paper_wAFA", grid={"actuatr.b_r1": [1.0]}), "[grid] 'actuatr.b_r1': no instance 'actuatr'"),
    (dict(scenario="paper_wAFA", grid={"actuator.b_r9": [1.0]}), "actuator has no parameter 'b_r9'"),
    (dict(scenario="paper_wAFA", grid={"b_r1": [1.0]}), "expected instance.variable"),
    (dict(scenario="paper_wAFA", grid={"actuator.b_r1": ["a"]}), "'actuator.b_r1' = 'a': actuator.b_r1 is a Real: 'a' is not a number"),
    (dict(scenario="paper_wAFA", grid={"actuator.b_r1": []}), "must be a non-empty list"),
    (dict(scenario="paper_wAFA", grid={"actuator.b_r1": 3.0}), "must be a non-empty list"),
    (dict(scenario="paper_wAFA", grid={"slow_controller.use_approximator": [0.5]}),
     "slow_controller.use_approximator is a Boolean: 0.5 is not true, false, 1 or 0"),
    (dict(scenario="paper_wAFA", grid={"slow_controller.n_rules": [2.5]}),
     "slow_controller.n_rules is an Integer: 2.5 is not an integer"),
    (dict(scenario="paper_wAFA", grid={"algorithm": ["euler"]}), "must be one of gauss-seidel, jacobi"),
    (dict(scenario="paper_wAFA", stop_time=1.0, grid={"step": [3e-4]}), "does not divide stop_time 1"),
    (dict(scenario="paper_wAFA", stop_time=1.0, step=3e-4), "does not divide stop_time 1"),
    (dict(scenario="paper_wAFA", kind="monolithic", grid={"step": [1e-3]}),
     "a monolithic run has no communication step"),
    (dict(scenario="paper_wAFA", kind="monolithic", step=1e-3), "step: not used by the monolithic kind"),
    (dict(scenario="paper_wAFA", kind="stable-step", stop_time=2.0), "stop_time: not used by the stable-step kind"),
    (dict(scenario="paper_wAFA", window=[18, 25]),
     "window = [18, 25]: must be [t0, t1] with 0 <= t0 < t1 <= stop_time"),
    (dict(scenario="paper_wAFA", random={"samples": 3, "seed": 1, "actuator.b_r1": {"uniformm": [1, 2]}}),
     "must be one distribution"),
    (dict(scenario="paper_wAFA", random={"samples": 3, "seed": 1, "actuator.b_r1": {"uniform": [2, 1]}}),
     "uniform [a, b] needs a < b"),
    (dict(scenario="paper_wAFA", random={"samples": 3, "seed": 1, "actuator.b_r1": {"normal": [1, 0]}}),
     "sigma > 0"),
    (dict(scenario="paper_wAFA", random={"samples": 3, "seed": 1, "actuator.b_r1": {"loguniform": [0, 1]}}),
     "0 < a < b"),
    (dict(scenario="paper_wAFA", random={"samples": 3, "seed": 1, "reference.profile": {"uniform": [0, 1]}}),
     "integer parameter: draw it with { choice = [...] }"),
    (dict(scenario="paper_wAFA", random={"samples": 3, "actuator.b_r1": {"uniform": [1, 2]}}), "seed = None: required"),
    (dict(scenario="paper_wAFA", random={"samples": 0, "seed": 1, "actuator.b_r1": {"uniform": [1, 2]}}),
     "samples = 0: required, an integer >= 1"),
    (dict(scenario="paper_wAFA", grid={"actuator.b_r1": [1.0]}, random={"samples": 2, "seed": 1,
                                                                          "actuator.b_r1": {"uniform": [1, 2]}}),
     "'actuator.b_r1' is in both [grid] and [random]"),
    (dict(scenario="paper_wAFA", grid={"_test.crash": ["always"]}), "no instance '_test'"),
    (dict(scenario="paper_wAFA", grid={"actuator.b_r1": [1.0]}, follow={"actuator.b_r2": "actuator.b_r3"}),
     "[follow] 'actuator.b_r2' = 'actuator.b_r3': not a key of [grid], [random] or [[points]]"),
    (dict(scenario="paper_wAFA", points=[{"actuator.b_r1": 1.0}, {"actuator.b_r2": 1.0}]),
     "every point must set the same keys"),
    (dict(scenario="paper_wAFA", set={"plant.l1": "long"}), "[set] 'plant.l1' = 'long': plant.l1 is a Real: 'long' is not a number"),
    (dict(scenario="paper_wAFA", algorithm="jacobi", grid={"algorithm": ["gauss-seidel"]}),
     "algorithm is given at the top and as a design key"),
    (dict(scenario="paper_wAFA", set={"step": 1e-3}), "'step' cannot be in [set]"),
]


@pytest.mark.parametrize("raw, message", BAD_SPECS, ids=[m for _, m in BAD_SPECS])
def test_bad_spec_is_one_clear_error(raw, message):
    with pytest.raises(SweepSpecError) as info:
        parse_spec(raw)
    assert message in str(info.value)


@pytest.mark.slow
def test_cli_reports_a_bad_spec_in_one_line(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('scenario = "paper_wAFA"\n[grid]\n"actuator.b_r9" = [1.0]\n')
    r = subprocess.run([PY, "-m", "orchestrator.cli", "sweep", str(path)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 1
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith(f"error: {path}: [grid] 'actuator.b_r9': actuator has no parameter 'b_r9' "
                           f"(did you mean "), last
    assert "'b_r1'" in last
    path.write_text("scenario = [")
    r = subprocess.run([PY, "-m", "orchestrator.cli", "sweep", str(path)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 1 and "not valid TOML" in r.stderr


def test_dotted_and_quoted_keys_are_the_same_key(tmp_path):
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text('scenario = "paper_wAFA"\nkind = "monolithic"\n[grid]\nactuator.b_r1 = [3, 5]\n'
                 '[random]\nsamples = 2\nseed = 1\nslow_controller.eta2 = { loguniform = [1e-3, 0.1] }\n')
    b.write_text('scenario = "paper_wAFA"\nkind = "monolithic"\n[grid]\n"actuator.b_r1" = [3, 5]\n'
                 '[random]\nsamples = 2\nseed = 1\n"slow_controller.eta2" = { loguniform = [1e-3, 0.1] }\n')
    pa, pb = design(load_spec(a)), design(load_spec(b))
    assert [p.values for p in pa] == [p.values for p in pb]
    assert list(pa[0].values) == ["actuator.b_r1", "slow_controller.eta2"]


def test_defaults_follow_the_scenario():
    s = spec_of(scenario="practical_woAFA")
    assert (s.kind, s.stop_time, s.step, s.algorithm, s.window) == ("cosimulation", 20.0, 1e-3, "gauss-seidel",
                                                                      (18.0, 20.0))
    s = spec_of(scenario="paper_wAFA", kind="monolithic", stop_time=5.0)
    assert (s.step, s.algorithm, s.window, s.output_interval) == (None, None, (3.0, 5.0), 1e-3)
    s = spec_of(scenario="paper_wAFA", kind="stable-step")
    assert (s.stop_time, s.window, s.algorithm) == (None, None, "gauss-seidel")


# ------------------------------------------------------------------------------ the design
def test_design_is_the_product_in_a_fixed_order_and_followers_copy():
    s = spec_of(scenario="paper_wAFA", points=[{"actuator.m_r1": 1.0}, {"actuator.m_r1": 2.0}],
                grid={"plant.hub_inertia1": [0.0, 0.1], "algorithm": ["gauss-seidel", "jacobi"]},
                follow={"plant.hub_inertia2": "plant.hub_inertia1"})
    pts = design(s)
    assert len(pts) == 8
    assert [tuple(p.values.values()) for p in pts[:3]] == [(1.0, 0.0, "gauss-seidel", 0.0), (1.0, 0.0, "jacobi", 0.0),
                                                           (1.0, 0.1, "gauss-seidel", 0.1)]
    assert s.columns == ["actuator.m_r1", "plant.hub_inertia1", "algorithm", "plant.hub_inertia2"]


def test_random_design_is_reproducible_and_keys_draw_independently():
    dists = {"actuator.b_r1": {"uniform": [1.0, 9.0]}, "slow_controller.eta2": {"loguniform": [1e-3, 0.1]},
             "reference.profile": {"choice": [0, 1]}}
    draw = lambda seed, keys: design(spec_of(scenario="paper_wAFA", grid={"slow_controller.use_approximator":
                                                                           [True, False]},
                                             random={"samples": 50, "seed": seed, **{k: dists[k] for k in keys}}))
    a, b = draw(1, list(dists)), draw(1, list(dists))
    assert [p.values for p in a] == [p.values for p in b]
    assert [p.values for p in draw(2, list(dists))] != [p.values for p in a]
    # a sample's grid variants are adjacent and share the draws (paired comparisons)
    assert a[0].sample == a[1].sample == 0 and a[0].values["actuator.b_r1"] == a[1].values["actuator.b_r1"]
    # dropping a key leaves the others' draws as they were
    c = draw(1, ["actuator.b_r1"])
    assert [p.values["actuator.b_r1"] for p in c] == [p.values["actuator.b_r1"] for p in a]
    b_r1 = np.array([p.values["actuator.b_r1"] for p in a[::2]])
    eta2 = np.array([p.values["slow_controller.eta2"] for p in a[::2]])
    assert 1.0 <= b_r1.min() and b_r1.max() <= 9.0 and 1e-3 <= eta2.min() and eta2.max() <= 0.1
    assert {p.values["reference.profile"] for p in a} == {0, 1}


def test_cache_key_is_the_point_and_the_versions():
    s = spec_of(scenario="paper_wAFA", kind="monolithic", stop_time=2.0, grid={"actuator.b_r1": [5, 5.0, 6.0]})
    p = design(s)
    k = [make_task(s, x, "code-a", None, None)["key"] for x in p]
    assert k[0] == k[1] != k[2]                     # 5 and 5.0 are the same override
    assert make_task(s, p[0], "code-b", None, None)["key"] != k[0]
    assert make_task(s, p[0], "code-a", "fmu-b", None)["key"] != k[0]
    t = make_task(s, p[2], "code-a", None, None)
    assert t["overrides"] == [["actuator", "b_r1", 6.0]] and t["stop_time"] == 2.0 and t["window"] == [0.0, 2.0]
    b = spec_of(scenario="paper_wAFA", grid={"slow_controller.use_approximator": [False]})
    typed = make_task(b, design(b)[0], "c", None, None)["overrides"]      # typed once, on the client
    assert typed == [["slow_controller", "use_approximator", False]] and typed[0][2] is False


def test_ssp_version_ignores_zip_timestamps_and_sees_every_byte_of_the_content():
    # builds are reproducible (tests/test_build_cache.py): the GUID is content, not a stamp
    import io
    import zipfile

    def ssp(md: str, code: str, when=(2026, 1, 1, 0, 0, 0)) -> bytes:
        fmu = io.BytesIO()
        with zipfile.ZipFile(fmu, "w") as z:
            z.writestr(zipfile.ZipInfo("modelDescription.xml", when), md)
            z.writestr(zipfile.ZipInfo("resources/model.py", when), code)
        out = io.BytesIO()
        with zipfile.ZipFile(out, "w") as z:
            z.writestr(zipfile.ZipInfo("SystemStructure.ssd", when), "<ssd/>")
            z.writestr(zipfile.ZipInfo("resources/A.fmu", when), fmu.getvalue())
        return out.getvalue()
    md = '<fmiModelDescription modelName="A" guid="{g}"/>'
    v = sweep.ssp_version(ssp(md.format(g="1"), "x = 1"))
    assert sweep.ssp_version(ssp(md.format(g="1"), "x = 1", (2027, 2, 2, 0, 0, 0))) == v
    assert sweep.ssp_version(ssp(md.format(g="2"), "x = 1")) != v
    assert sweep.ssp_version(ssp(md.format(g="1"), "x = 2")) != v


def test_code_version_covers_the_evaluation_module_and_not_the_clients():
    files = records.code_files()
    assert "orchestrator/sweeps/evaluation.py" in files and "orchestrator/metrics.py" in files
    assert "orchestrator/master.py" in files and "plant/integrator.py" in files
    assert not {"orchestrator/sweeps/summary.py", "orchestrator/sweeps/engine.py", "orchestrator/cli.py"} & set(files)


# ------------------------------------------------------------------------------ the metrics
def test_one_metrics_function_of_the_report_and_the_sweeps():
    """orchestrator/metrics.py `trajectory_metrics` (report.py `metrics` and a sweep's columns
    both read it) on a trajectory with known values: e_i = a_i cos(t) sampled every 10 ms, the
    window [1, 3] s; exact, since the function reads the very samples the expected values do."""
    t = np.arange(0.0, 3.0 + 5e-3, 0.01)
    a = (1e-3, 2e-2, 5e-2)
    err = [ai * np.cos(t) for ai in a]
    flex = {"xi1_1": 0.1 * np.exp(-((t - 1.5) / 0.3) ** 2), "chi": None}
    tau = [np.full_like(t, 2.0), -3.0 * np.ones_like(t), None]
    sel = (t >= 1.0 - 1e-9) & (t <= 3.0 + 1e-9)
    m = trajectory_metrics(t, (1.0, 3.0), err, flex, {"tau": tau}, balance=1e-7 * t)
    for i, ai in enumerate(a):
        assert m["e_max"][i] == float(np.max(np.abs(err[i][sel])))
        assert m["e_rms"][i] == float(np.sqrt(np.mean(err[i][sel] ** 2)))
    assert m["flex"]["xi1_1"]["peak"] == pytest.approx(0.1, rel=1e-12) and m["flex"]["xi1_1"]["t_peak"] == 1.5
    assert m["flex"]["chi"] is None and m["torque"]["tau"]["peak"] == [2.0, 3.0, None]
    assert m["energy_residual"] == pytest.approx(3e-7, rel=1e-12) and m["t_end"] == t[-1]
    # a run that stopped before the window's end has no window metrics; its peaks are kept
    short = trajectory_metrics(t, (1.0, 4.0), err, flex, {"tau": tau})
    assert short["e_max"] == [None] * 3 and short["flex"]["xi1_1"]["residual"] is None
    assert short["flex"]["xi1_1"]["peak"] == m["flex"]["xi1_1"]["peak"] and short["energy_residual"] is None
    # a sweep's row: the same numbers, NaN for what the function leaves empty
    full = {n: flex["xi1_1"] * (k + 1) for k, n in enumerate(("xi1_1", "xi1_2", "xi2_1", "xi2_2", "chi"))}
    row = evaluation._trajectory(t, err, full, [tau[0], tau[1], tau[1]], 1e-7 * t, [1.0, 4.0])
    assert math.isnan(row["e_max_q0"]) and row["peak_xi1_1"] == m["flex"]["xi1_1"]["peak"]
    assert row["tau_max1"] == 3.0 and row["energy_residual"] == m["energy_residual"] and "diverged" not in row


@pytest.mark.slow
def test_a_cosimulation_point_closes_its_energy_balance(client, build_dir):
    """One co-simulation point on a worker (practical_wAFA, 1 ms, 2 s; its SSP sent with the
    task): ok, not diverged, its run complete."""
    s = spec_of(scenario="practical_wAFA", stop_time=2.0, set={"actuator.b_r1": 4.0})
    ssp = (build_dir / "ssp" / "practical_wAFA.ssp").read_bytes()
    task = make_task(s, design(s)[0], sweep.code_version(), sweep.ssp_version(ssp), "f" * 32)
    row = on_worker(client, sweep.evaluate, task, ssp)
    assert row["status"] == "ok" and row["diverged"] is False
    assert all(row[c] > 0 for c in evaluation.COLUMNS if c.startswith(("e_max", "peak", "tau_max")))
    # work-energy balance with the held torques: the plant's RK4 error only, 1e-6 J being its
    # bound over 20 s (README, plant/integrator.py)
    assert row["energy_residual"] < 1e-6
    assert row["t_end"] == 2.0


@pytest.mark.slow
def test_monolithic_metrics_are_the_models(client):
    """The monolithic kind equals MonolithicResult's own max |e| over the window exactly, and its
    energy balance closes to the study's ~6e-6 J level (docs/chosen_values.md: every 20 s run;
    1e-5 J allows for the shorter run's different solver steps)."""
    s = spec_of(scenario="paper_woAFA", kind="monolithic", stop_time=1.0, set={"actuator.b_r2": 3.0})
    row = on_worker(client, sweep.evaluate, make_task(s, design(s)[0], sweep.code_version(), None, None))
    assert row["status"] == "ok"
    e, xi2_1 = on_worker(client, monolithic_of, "paper_woAFA", ["actuator.b_r2=3.0"], 1.0)
    assert [row[f"e_max_q{i}"] for i in range(3)] == e
    assert row["peak_xi2_1"] == xi2_1
    assert row["energy_residual"] < 1e-5


def test_a_point_failure_is_its_row():
    s = spec_of(scenario="paper_wAFA", kind="monolithic", stop_time=0.1, set={"plant.l1": -1.0})
    row = sweep.evaluate(make_task(s, design(s)[0], sweep.worker_code_version(), None, None))   # in this process
    assert row["status"] == "failed" and "must be > 0" in row["error"] and math.isnan(row["e_max_q0"])
    assert row["diverged"] is False and row["wall_s"] > 0


# ------------------------------------------------------------------------------ the engine
@pytest.mark.slow
def test_local_cluster_sweep_cache_and_outputs(client, tmp_path):
    """2 worker processes; then the same sweep again reuses every point; then a client with
    another code version does not reuse them, and the workers refuse the points (they run other
    code): engine failures, not cached."""
    s = spec_of(scenario="paper_wAFA", kind="monolithic", stop_time=0.5,
                grid={"slow_controller.use_approximator": [True, False], "actuator.b_r1": [3.0, 5.0, 8.0]})
    out = tmp_path / "mono"
    first = run_sweep(s, out, client=client, progress=False)
    assert (first.total, first.computed, first.reused, first.failed) == (6, 6, 0, 0)
    t = pd.read_parquet(out / "results.parquet")
    assert list(t.columns[:3]) == ["slow_controller.use_approximator", "actuator.b_r1", "status"]
    assert set(sweep.metric_columns("monolithic")) <= set(t.columns) and (t["status"] == "ok").all()
    csv = pd.read_csv(out / "results.csv")
    assert (csv["e_max_q1"] == t["e_max_q1"]).all()          # pandas writes floats round-trip exact
    assert len(list((out / "points").glob("*.json"))) == 6
    assert (out / "line_actuator_b_r1.png").is_file() and (out / "wafa_vs_woafa.png").is_file()
    summary = (out / "summary.md").read_text()
    assert "6 points: 6 ok, 0 failed" in summary and "DSC-wAFA against DSC-woAFA" in summary

    again = run_sweep(s, out, client=client, progress=False)
    assert (again.computed, again.reused) == (0, 6)
    assert rows(again.table).equals(rows(first.table))

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sweep_run, "code_version", lambda: "0123456789abcdef")      # the client's only
        other = run_sweep(s, out, client=client, progress=False, plots=False)
    assert (other.computed, other.reused, other.failed, other.engine_failed) == (0, 0, 6, 6)
    assert other.table["error"].str.startswith("engine: RuntimeError: this worker runs other project code").all()
    assert len(list((out / "points").glob("*.json"))) == 6


def test_failed_points_are_recorded_and_the_sweep_goes_on(client, build_dir, tmp_path):
    """Co-simulations of the paper's loop: a refused parameter (b_l1 > 0) and a step beyond the
    stable limit (1 ms; the plant FMU refuses the diverging step within 5 ms) are failed rows
    with the FMU's message; the good point is ok."""
    s = spec_of(scenario="paper_wAFA", stop_time=0.01, grid={"step": [5e-5, 1e-3], "actuator.b_l1": [-5.0, 0.5]})
    r = run_sweep(s, tmp_path / "fail", client=client, build_dir=build_dir, build_fmus=False, progress=False)
    t = r.table.set_index(["step", "actuator.b_l1"])
    assert t.loc[(5e-5, -5.0), "status"] == "ok" and t.loc[(5e-5, -5.0), "t_end"] == pytest.approx(0.01)
    refused = t.loc[(5e-5, 0.5)]
    assert refused["status"] == "failed" and "b_l1=0.5: must be < 0" in refused["error"]
    assert not refused["diverged"]
    diverged = t.loc[(1e-3, -5.0)]
    assert diverged["status"] == "failed" and diverged["diverged"]
    assert "beyond the small-deflection bound" in diverged["error"]
    assert diverged["t_end"] < 0.01 and diverged["peak_xi2_1"] > 0      # what ran before is kept
    assert math.isnan(diverged["e_max_q1"])                              # the window was not reached


@pytest.mark.slow
def test_a_cached_point_survives_a_rebuild_into_a_fresh_folder(client, build_dir, fmu_dir, tmp_path):
    """docs/sweeps.md: the cache key covers the FMUs' content as built, and builds are
    reproducible, so a rebuild of the same sources into another folder keeps the cache. A
    co-simulation point computed with the session's build (fmus/build.py `build_all`, SSPs packed
    by scenarios.build_ssps) is reused, not recomputed, by the same sweep run on a fresh build of
    the same sources in another folder (whose SSP is the same bytes); a build that differs (the
    FMUs without their compiled kernels) is not reused."""
    from fmus.build import build_all
    from orchestrator import scenarios

    def fresh_build(name, **options):
        folder = tmp_path / name
        build_all(out_dir=folder / "fmus", quiet=True, validate=False, **options)
        scenarios.build_ssps(folder / "fmus", folder / "ssp", names=["practical_wAFA"])
        return folder

    s = spec_of(scenario="practical_wAFA", stop_time=0.01, grid={"actuator.b_r1": [5.0]})
    out = tmp_path / "sweep"
    first = run_sweep(s, out, client=client, build_dir=build_dir, build_fmus=False, progress=False, plots=False)
    assert (first.computed, first.reused, first.failed) == (1, 0, 0)

    rebuilt = fresh_build("rebuilt")
    assert (rebuilt / "ssp" / "practical_wAFA.ssp").read_bytes() == (build_dir / "ssp" / "practical_wAFA.ssp").read_bytes()
    again = run_sweep(s, out, client=client, build_dir=rebuilt, build_fmus=False, progress=False, plots=False)
    assert (again.computed, again.reused, again.failed) == (0, 1, 0)
    assert rows(again.table).equals(rows(first.table))

    other = fresh_build("numpy_only", compile_kernels=False)
    changed = run_sweep(s, out, client=client, build_dir=other, build_fmus=False, progress=False, plots=False)
    assert (changed.computed, changed.reused) == (1, 0)
    assert len(list((out / "points").glob("*.json"))) == 2


@pytest.mark.slow
def test_a_crashing_worker_is_replaced_and_its_point_retried_once(client, tmp_path):
    """CrashWorkers: "always" (duration 6) kills its worker process twice (the nanny replaces it
    each time, the plugin with it): a failed row, not cached; "once" (7) dies on the first attempt
    and succeeds on the retry. The duration of a set-point reference (profile 0) changes nothing
    of the stable step."""
    # a worker holds only the point it runs: a death is counted against that point alone (with
    # Dask's default 1.1 an innocent point queued on the dying worker failed too, one CI run in few)
    assert client.run_on_scheduler(lambda dask_scheduler: dask_scheduler.WORKER_SATURATION) == 1.0
    client.register_plugin(CrashWorkers(tmp_path, always=[6.0], once=[7.0]))
    try:
        s = spec_of(scenario="paper_wAFA", kind="stable-step",
                    grid={"reference.duration": [5.0, 6.0, 7.0]}, set={"plant.hub_inertia1": 0.05})
        out = tmp_path / "crash"
        r = run_sweep(s, out, client=client, progress=False)
    finally:
        client.unregister_worker_plugin(CrashWorkers.name)
    t = r.table.set_index("reference.duration")
    assert t.loc[5.0, "status"] == "ok" and t.loc[7.0, "status"] == "ok"
    assert t.loc[7.0, "stable_step"] == t.loc[5.0, "stable_step"] > 0
    assert t.loc[6.0, "status"] == "failed"
    assert "worker process died while running this point, also when retried" in t.loc[6.0, "error"]
    assert r.engine_failed == 1
    assert not (out / "points" / f"{t.loc[6.0, 'key']}.json").exists()
    client.wait_for_workers(2, timeout=60)       # both replacements are up for the next test


def test_progress_plain_lines_when_not_a_terminal():
    import io
    stream = io.StringIO()
    p = sweep.Progress(total=40, reused=0, stream=stream)
    for i in range(40):
        p.update(failed=i % 10 == 0)
    lines = stream.getvalue().splitlines()
    assert 10 <= len(lines) <= 41 and "\r" not in stream.getvalue()
    assert lines[-1].startswith("sweep: 40/40 done (4 failed, 0 reused)") and "points/min" in lines[-1]


def test_an_unreachable_scheduler_is_one_clear_error():
    with pytest.raises(sweep.SweepEngineError, match=r"cannot reach the Dask scheduler at tcp://127.0.0.1:\d+: "):
        with sweep.connect(scheduler=f"tcp://127.0.0.1:{_free_port()}", timeout="1s"):
            pass


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_a_running_cluster_gives_the_local_rows(client, build_dir, tmp_path):
    """A `dask scheduler` and two `dask worker` processes (1 process, 1 thread each), started as
    on a cluster, in a folder without our build: `spacerobot sweep --scheduler` gives the same
    rows as the local cluster (co-simulations: the SSP travels with the tasks)."""
    spec = tmp_path / "tiny.toml"
    spec.write_text('scenario = "practical_wAFA"\nstop_time = 0.2\n'
                    '[grid]\n"slow_controller.use_approximator" = [true, false]\n"actuator.b_r1" = [3.0, 6.0]\n')
    local = run_sweep(load_spec(spec), tmp_path / "local", client=client, build_dir=build_dir, build_fmus=False,
                      progress=False)
    port = _free_port()
    work = tmp_path / "cluster"
    work.mkdir()
    env = {**os.environ, "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": str(sweep.ALLOWED_FAILURES)}
    procs = []
    try:
        procs.append(subprocess.Popen([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                       "--no-dashboard"], cwd=work, env=env, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
        for _ in range(2):
            procs.append(subprocess.Popen([str(DASK), "worker", f"tcp://127.0.0.1:{port}", "--nworkers", "1",
                                           "--nthreads", "1", "--no-dashboard"], cwd=work, env=env,
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client
        deadline = time.time() + 90
        while True:
            try:
                with Client(f"tcp://127.0.0.1:{port}", timeout="5s") as c:
                    c.wait_for_workers(2, timeout=max(1, deadline - time.time()))
                break
            except (OSError, TimeoutError):
                if time.time() > deadline:
                    raise
                time.sleep(1)
        r = subprocess.run([PY, "-m", "orchestrator.cli", "--build-dir", str(build_dir), "sweep", str(spec),
                            "--no-build", "--scheduler", f"tcp://127.0.0.1:{port}", "--out", str(tmp_path / "remote")],
                           capture_output=True, text=True, timeout=300, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        assert "2 worker processes, 2 threads; a point whose worker dies is retried 1 time(s)" in r.stderr
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
    remote = pd.read_parquet(tmp_path / "remote" / "results.parquet")
    assert (remote["status"] == "ok").all()
    pd.testing.assert_frame_equal(rows(remote), rows(local.table))


@pytest.mark.slow
def test_ctrl_c_keeps_the_finished_points(tmp_path):
    """Ctrl-C (SIGINT to the command's whole process group, workers included, as a terminal
    sends it): exit status 130, no process left, the tables hold the finished points and mark
    the rest "not run"; the same command then runs only the rest."""
    spec = tmp_path / "slow.toml"
    spec.write_text('scenario = "paper_woAFA"\nkind = "monolithic"\nstop_time = 1.5\n'
                    '[grid]\n"actuator.b_r1" = [2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]\n')
    out = tmp_path / "out"
    cmd = [PY, "-m", "orchestrator.cli", "sweep", str(spec), "--workers", "2", "--out", str(out)]
    # SIGINT at its default disposition, as under a terminal: a CI runner that starts the suite in
    # the background (bash without job control) has it ignored, and a child would inherit that.
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.time() + 120
        while not (out / "points").is_dir() or not list((out / "points").glob("*.json")):
            assert time.time() < deadline and p.poll() is None, p.communicate()
            time.sleep(0.2)
        os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, err
    assert err.strip().splitlines()[-1].startswith("interrupted: ") and "Traceback" not in err
    assert "run the same command again to finish" in err
    deadline = time.time() + 20          # worker processes and multiprocessing's resource tracker exit
    while (left := subprocess.run(["ps", "-o", "pid=,args=", "-g", str(p.pid)], capture_output=True,
                                  text=True).stdout.strip()) and time.time() < deadline:
        time.sleep(0.5)
    assert not left, f"processes left in the sweep's group: {left}"
    t = pd.read_parquet(out / "results.parquet")
    done = t[t["status"] == "ok"]
    assert 1 <= len(done) < 8 and set(t["status"]) <= {"ok", "not run"}
    r = subprocess.run(cmd + ["--quiet"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"8 points: 8 ok, 0 failed ({8 - len(done)} computed, {len(done)} reused)" in r.stdout
    final = pd.read_parquet(out / "results.parquet")
    assert (final["status"] == "ok").all()
    pd.testing.assert_frame_equal(rows(final[final["key"].isin(done["key"])]), rows(done))


# ------------------------------------------------------------------------------ the studies
STUDIES = ("fidelity", "monte_carlo", "monte_carlo_robust", "stable_step_map")


@pytest.mark.parametrize("name", STUDIES + ("fidelity_check", "fidelity_robust_check"))
def test_shipped_study_and_its_quick_variant_agree(name):
    """The quick variant is the study with fewer samples or grid values, or a shorter run: same
    kind, scenario, keys and distributions."""
    full, quick = load_spec(sweep.spec_path(name)), load_spec(sweep.spec_path(name, quick=True))
    assert (full.kind, full.scenario, full.columns, full.random, full.follow, full.points) == \
        (quick.kind, quick.scenario, quick.columns, quick.random, quick.follow, quick.points)
    assert len(design(quick)) < len(design(full)) or quick.stop_time < full.stop_time
    for k, v in quick.grid.items():
        assert set(v) <= set(full.grid[k])
    if name == "fidelity":
        assert len(design(full)) >= 200                 # "hundreds of points", both controllers


def test_monte_carlo_robust_draws_monte_carlos_samples():
    """The robust term's Monte Carlo study is run on monte_carlo.toml's samples (docs/sweeps.md puts
    the three controllers side by side sample by sample): the same values, bitwise (one seed and
    one key per stream, spec.design), and its bound k_r covers the widest width drawn."""
    spec = load_spec(sweep.spec_path("monte_carlo_robust"))
    robust = design(spec)
    paper = [p for p in design(load_spec(sweep.spec_path("monte_carlo"))) if p.values[sweep.APPROXIMATOR_KEY]]
    assert [p.values for p in robust] == [{k: v for k, v in p.values.items() if k != sweep.APPROXIMATOR_KEY}
                                          for p in paper]
    widest = max(abs(v) for p in robust for k, v in p.values.items() if k.startswith("actuator.b_"))
    assert spec.fixed["slow_controller.robust_gain"] >= widest and spec.scenario == "paper_wAFA_robust"


@pytest.mark.parametrize("name", ["fidelity_check", "fidelity_robust_check"])
def test_fidelity_checks_run_the_fidelity_studys_points(name):
    """The check studies' points are samples of fidelity.toml (its design, the same values to
    1e-12 relative: a log-uniform draw goes through numpy's SIMD log/exp, which differ by an ulp
    between numpy versions and CPUs; measured: fuzzy_width 3.1953617302100517 written, ...052
    drawn with numpy 2.4 here); the robust check's bound k_r is each point's own: the margin
    times the widest band (chosen_values.robust_bound), to its 3 written decimals."""
    from controllers import chosen_values as cv
    check = load_spec(sweep.spec_path(name))
    drawn = [{k: v for k, v in p.values.items() if k != sweep.APPROXIMATOR_KEY}
             for p in design(load_spec(sweep.spec_path("fidelity")))]
    gain = "slow_controller.robust_gain"

    def same(a, b):
        return a.keys() == b.keys() and all(
            a[k] == b[k] if isinstance(a[k], (bool, str)) else float(a[k]) == pytest.approx(float(b[k]), rel=1e-12)
            for k in a)

    assert check.points
    for p in check.points:
        if name == "fidelity_robust_check":
            bound = cv.robust_bound([p[f"actuator.b_r{j}"] for j in (1, 2)], [p[f"actuator.b_l{j}"] for j in (1, 2)])
            assert p[gain] == pytest.approx(cv.ROBUST_MARGIN * bound, abs=5e-4)
        p = {k: v for k, v in p.items() if k != gain}
        assert any(same(p, d) for d in drawn), p


@pytest.mark.slow
def test_quick_studies_run(client, tmp_path):
    """Every shipped study's quick variant runs (2 workers) with every point ok, and writes its
    figures: histograms and the point-by-point comparison (Monte Carlo), heat maps (2-D grid).
    The monolithic studies over 4 s (window [2, 4] s) instead of 20 s: the same design and code
    paths at a fifth of the time (the quick variants as shipped: docs/sweeps.md)."""
    expect = {"fidelity": ["histograms.png", "wafa_vs_woafa.png", "scatter_e_max_q1.png"],
              "monte_carlo": ["histograms.png", "wafa_vs_woafa.png"],
              "monte_carlo_robust": ["histograms.png"],
              "stable_step_map": ["heatmap_stable_step.png"]}
    for name in STUDIES:
        out = tmp_path / name
        short = {"stop_time": 4.0, "window": [2.0, 4.0]} if name != "stable_step_map" else {}
        r = run_sweep(load_spec(sweep.spec_path(name, quick=True), short), out, client=client, progress=False)
        assert (r.table["status"] == "ok").all(), r.table["error"].tolist()
        for f in expect[name]:
            assert (out / f).is_file(), f
    m = pd.read_parquet(tmp_path / "stable_step_map" / "results.parquet").set_index(
        ["algorithm", "plant.hub_inertia1", "fast_controller.R"])
    # the README's paper-loop limits (60.9 us Gauss-Seidel, 17.0 us Jacobi), to the bisection's 0.2 %
    assert m.loc[("gauss-seidel", 0.0, 1.0), "stable_step"] == pytest.approx(60.9e-6, rel=3e-3)
    assert m.loc[("jacobi", 0.0, 1.0), "stable_step"] == pytest.approx(17.0e-6, rel=3e-3)
    assert json.loads(next((tmp_path / "fidelity" / "points").glob("*.json")).read_text())["task"]["kind"] == \
        "monolithic"


def test_the_docs_key_table_is_the_specs():
    """docs/sweeps.md's table of spec keys is what orchestrator/sweeps/spec.py `key_table` writes from
    the rules the parser uses (one source): a key added, renamed or re-documented in the code and not
    in the page (or the reverse) fails here."""
    from orchestrator import scenarios
    from orchestrator.sweeps.spec import key_table
    page = (Path(__file__).resolve().parents[1] / "docs" / "sweeps.md").read_text()
    assert key_table(scenarios.SCENARIOS) in page
