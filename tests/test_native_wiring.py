"""The native C FMUs wired in (issue 19, "Use them"): the build makes them and their SSPs
(build/fmus/native, build/ssp/native), cached; `spacerobot run --fmus native` and
`orchestrator.simulate(..., fmus="native")` run them; whole co-simulations on them equal the
pythonfmu ones; native and pythonfmu FMUs mix in one system; no compiler, no native FMUs."""
from __future__ import annotations

import subprocess
import sys
import zipfile

import numpy as np
import pytest

# builds the pythonfmu and native FMUs through build() (~15-20 s): the full suite's
pytestmark = pytest.mark.slow

import orchestrator
from orchestrator import runs, scenarios
from plant import native

# The bound: native and pythonfmu FMUs compute the same expressions from the same C
# kernels and the same set-up (the setup's agreement with numpy/scipy is ~1e-13 relative,
# tests/test_native_*), so a whole co-simulation may differ only by round-off grown over the run.
RTOL = 1e-9
SSDS = {f"{name}.ssp": scenarios.SSD_DIR / f"{name}.ssd" for name in scenarios.SCENARIOS}


def _build_native(build, capsys):
    runs._build_native(build / "fmus", build / "ssp", SSDS, compile_kernels=True, force=False, quiet=True)
    return capsys.readouterr().err.strip().splitlines()


@pytest.fixture(scope="module")
def build(native_builds):
    """A build folder as `spacerobot build` leaves it: the session's pythonfmu FMUs, and the
    native FMUs and SSPs that build() makes from them (tests/conftest.py `native_builds`)."""
    return native_builds


def test_build_makes_native_fmus_and_ssps_then_reuses_them(build, capsys):
    fmus = sorted(p.name for p in (build / "fmus" / "native").glob("*.fmu"))
    assert fmus == sorted(f"{m}.fmu" for m in ("Reference", "SpaceRobotPlant", "SlowController", "FastController",
                                               "DeadZoneActuator"))
    assert sorted(p.name for p in (build / "ssp" / "native").glob("*.ssp")) == sorted(SSDS)
    for name, ssd in SSDS.items():      # the shipped SSD unchanged, with the native FMUs under their names
        with zipfile.ZipFile(build / "ssp" / "native" / name) as z:
            assert z.read("SystemStructure.ssd") == ssd.read_bytes()
            packed = {n: z.read(n) for n in z.namelist() if n.startswith("resources/")}
        assert packed == {f"resources/{f}": (build / "fmus" / "native" / f).read_bytes() for f in fmus}, name
    stamps = {p: p.stat().st_mtime_ns for p in (build / "fmus" / "native").glob("*.fmu")}
    assert _build_native(build, capsys) == [f"{build}/fmus/native/: 5 native FMUs and {len(SSDS)} native SSPs up to date",
                                            f"{build}/fmus/fmi3/: 5 FMI 3.0 FMUs and {len(SSDS)} FMI 3.0 SSPs up to date"]
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps


def test_no_compiler_one_note_line_and_no_native_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    (tmp_path / "fmus").mkdir()
    lines = _build_native(tmp_path, capsys)
    assert lines == ["note: no C compiler found (set CC, or install cc/gcc/clang): no native FMUs built"]
    assert not (tmp_path / "fmus" / "native").exists() and not (tmp_path / "ssp").exists()


def worst(a, b) -> dict:
    """Per variable, the largest difference over the run relative to the variable's range."""
    assert a.names == b.names and np.array_equal(a.time, b.time)
    out = {}
    for j, name in enumerate(a.names):
        span = np.ptp(a.values[:, j])
        diff = np.max(np.abs(a.values[:, j] - b.values[:, j]))
        out[name] = diff / span if span > 0 else (0.0 if diff == 0 else np.inf)
    return out


@pytest.mark.parametrize("name, stop", [("practical_wAFA", 0.5), ("paper_wAFA", 0.05), ("practical_wAFA_robust", 0.2)])
def test_whole_cosimulation_native_equals_pythonfmu(build, ssp_dir, name, stop):
    py = orchestrator.simulate(scenarios.load(name, ssp_dir), step=scenarios.SCENARIOS[name].step, stop_time=stop,
                               decimation=1)
    nat = orchestrator.simulate(name, stop_time=stop, decimation=1, fmus="native", build=False, build_dir=build,
                                check_stability=False)
    assert nat.metadata["fmus"] == "native"
    rel = worst(py, nat)
    assert len(rel) > 20 and max(rel.values()) <= RTOL, sorted(rel.items(), key=lambda kv: -kv[1])[:5]


def test_native_and_pythonfmu_fmus_mixed_in_one_system(build, ssp_dir):
    spec = scenarios.load("practical_wAFA", ssp_dir)
    mixed = spec.replace("plant", build / "fmus" / "native" / "SpaceRobotPlant.fmu")
    assert str(mixed.components["plant"]).startswith(str(build))
    assert str(mixed.components["fast_controller"]) == str(spec.components["fast_controller"])
    py = orchestrator.simulate(spec, stop_time=0.2, decimation=1)
    mix = orchestrator.simulate(mixed, stop_time=0.2, decimation=1)
    assert max(worst(py, mix).values()) <= RTOL


def test_cli_run_native_exits_0(build, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", "--build-dir", str(build), "run", "practical_wAFA",
                           "--fmus", "native", "--stop-time", "0.2", "--no-build", "--quiet", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / "practical_wAFA.csv").is_file() and '"fmus": "native"' in (tmp_path / "practical_wAFA.json").read_text()


def test_fmus_choice_refused_clearly(build, tmp_path):
    with pytest.raises(ValueError, match="fmus 'nativ': must be one of pythonfmu, native"):
        orchestrator.simulate("practical_wAFA", fmus="nativ", build=False, build_dir=build)
    with pytest.raises(ValueError, match="an .ssp file carries its own FMUs"):
        orchestrator.simulate(str(build / "ssp" / "native" / "paper_wAFA.ssp"), fmus="native", build=False)
    with pytest.raises(FileNotFoundError, match="needs a C compiler"):
        orchestrator.simulate("practical_wAFA", fmus="native", build=False, build_dir=tmp_path)


def test_sweep_spec_fmus_key_picks_the_native_ssp(build):
    from orchestrator.sweeps.parse import parse_spec
    from orchestrator.sweeps.run import resolve_ssp
    from orchestrator.sweeps.spec import SweepSpecError
    raw = {"scenario": "practical_wAFA", "stop_time": 0.2, "window": [0.0, 0.2], "grid": {"slow_controller.use_approximator": [True, False]}}
    assert parse_spec(raw).fmus == "pythonfmu"
    assert resolve_ssp(parse_spec({**raw, "fmus": "native"}), build, False) == \
        build / "ssp" / "native" / "practical_wAFA.ssp"
    with pytest.raises(SweepSpecError, match="fmus = 'c': must be one of pythonfmu, native"):
        parse_spec({**raw, "fmus": "c"})
    with pytest.raises(SweepSpecError, match="fmus: not used by the monolithic kind"):
        parse_spec({**raw, "kind": "monolithic", "fmus": "native"})
