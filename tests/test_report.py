"""orchestrator/report.py on small synthetic Results (no co-simulation): the metrics are the
paper's definitions, the files are written, and the report states the paper's values beside
ours."""
import json

import numpy as np
import pytest

from orchestrator.master import Results
from orchestrator.report import PAPER, metrics, write_report

QD = (-np.pi / 4, np.pi / 2, np.pi / 3)


def synthetic(amp_err=(1e-3, 2e-2, 5e-2), t_end=20.0, dt=0.01, peak_time=1.5):
    """q_i = q_d,i + amp_err_i (1 + cos t) / 2 exp(-t/100): max |e_i| over [18, 20] is known in
    closed form; xi1_1 = 0.1 * a bump peaking at peak_time; torques constant 2 N m."""
    t = np.arange(0.0, t_end + dt / 2, dt)
    cols = {}
    for i in range(3):
        cols[f"reference.qd{i}"] = np.full_like(t, QD[i])
        cols[f"plant.q{i}"] = QD[i] + amp_err[i] * 0.5 * (1 + np.cos(t)) * np.exp(-t / 100)
    bump = np.exp(-((t - peak_time) / 0.3) ** 2)
    for k, n in enumerate(("xi1_1", "xi1_2", "xi2_1", "xi2_2", "chi")):
        cols[f"plant.{n}"] = 0.1 / (k + 1) * bump + 1e-4 * np.sin(50 * t)
    for i in range(3):
        cols[f"actuator.tau{i}"] = np.full_like(t, 2.0)
        cols[f"slow_controller.tau_c{i}"] = np.full_like(t, 3.0)
        cols[f"fast_controller.tau_f{i}"] = np.full_like(t, -1.0)
    names = list(cols)
    return Results(names, t, np.column_stack([cols[n] for n in names]))


def expected_emax(amp, t0=18.0, t1=20.0, dt=0.01):
    t = np.arange(0.0, 20.0 + dt / 2, dt)
    t = t[(t >= t0 - 1e-9) & (t <= t1 + 1e-9)]
    return amp * np.max(0.5 * (1 + np.cos(t)) * np.exp(-t / 100))


def test_metrics_follow_the_paper_definitions():
    r = synthetic()
    m = metrics(r)
    assert m["window"] == [18.0, 20.0] and m["window_is_paper"]
    for i, a in enumerate((1e-3, 2e-2, 5e-2)):
        # exact: same samples, same formula (floating-point identical up to the subtraction q - q_d)
        assert m["e_max"][i] == pytest.approx(expected_emax(a), rel=1e-9)
    f = m["flex"]["xi1_1"]
    assert f["t_peak"] == pytest.approx(1.5, abs=0.02)       # the bump's maximum, on the 0.01 s grid
    assert f["peak"] == pytest.approx(0.1, abs=1.1e-4)       # bump 0.1 plus at most the 1e-4 ripple
    assert f["residual"] == pytest.approx(1e-4, rel=1e-2)    # only the ripple is left at 18-20 s
    assert m["torque"]["tau"]["rms"] == pytest.approx([2.0] * 3)
    assert m["torque"]["tau_f"]["rms_window"] == pytest.approx([1.0] * 3)


def test_short_run_uses_its_last_two_seconds():
    m = metrics(synthetic(t_end=5.0))
    assert m["window"] == [3.0, 5.0] and not m["window_is_paper"]


def test_the_paper_horizon_is_table1s():
    """system.py keeps the paper's stop time without importing plant/ (every command's start):
    it must stay Table 1's, as the report's window ends there."""
    from orchestrator.system import DEFAULT_STOP_TIME
    from plant import table1
    assert DEFAULT_STOP_TIME == table1.STOP_TIME == table1.SCORE_WINDOW[1]


def test_write_report_files_and_content(tmp_path):
    res = {"wAFA": synthetic((1e-3, 1e-2, 1e-2)), "woAFA": synthetic((1e-4, 2.6e-2, 1.3e-2))}
    meta = {"runs": {"wAFA": {"step": 5e-5, "algorithm": "gauss-seidel", "wall_time_s": 12.0},
                     "woAFA": {"step": 5e-5, "algorithm": "gauss-seidel", "wall_time_s": 11.0}}, "errors": {}}
    path = write_report(res, tmp_path, meta)
    text = path.read_text()
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    # Figs. 4-15: 3 tracking, 2 error, 4 modes, 1 spring, 2 torque figures
    assert len(pngs) == 12 and pngs[0].startswith("fig04") and pngs[-1].startswith("fig15")
    for p in tmp_path.glob("*.png"):
        assert p.stat().st_size > 10_000        # a real plot, not an empty canvas
    for v in ("1.10e-03", "5.00e-04", "1.10e-04", "1.40e-03", "3.00e-02", "1.00e-01"):
        assert v in text, v
    # our wAFA joint errors are ~20x and ~90x the paper's: flagged, and explained
    assert "larger x" in text and "hunting" in text
    data = json.loads((tmp_path / "metrics.json").read_text())
    assert data["paper"]["e_max"]["wAFA"] == list(PAPER["e_max"]["wAFA"])
    assert data["ours"]["woAFA"]["e_max"][1] == pytest.approx(expected_emax(2.6e-2), rel=1e-9)
    for p in pngs:
        assert p in text                         # every figure is linked from the report


def test_missing_run_is_reported_not_invented(tmp_path):
    path = write_report({"wAFA": synthetic(), "woAFA": None}, tmp_path,
                        {"errors": {"woAFA": "plant diverged at t=0.1"}})
    text = path.read_text()
    assert "DSC-woAFA: **no results**" in text and "plant diverged" in text
    assert not (tmp_path / "fig08_errors_woAFA.png").exists()
