"""The validation kit inside the native FMUs (issue 19): `spacerobot build` copies each pythonfmu
FMU's extra/validation/ (orchestrator/validation/attach.py) into the native FMU of the same model
(fmus/native_build.py `kit_members`), checks that the native FMU passes it, and keys its cache on
the kit, so that new references never leave a stale kit in a cached native FMU.

Tolerance: the kit's own (1e-9 of each output's range, orchestrator/validation/tolerances.py):
the native FMUs compute the pythonfmu FMUs' equations from the same C kernels and set-up, and
the kit's references were made by the pythonfmu FMUs on their numpy path."""
from __future__ import annotations

import shutil

import pytest

# attaches the references (a closed loop on the pythonfmu FMUs) and compiles five native FMUs
pytestmark = pytest.mark.slow

from fmus import build_cache, native_build
from orchestrator import runs, scenarios, validation
from plant import native
from tests.test_validation import run_cli

MODELS = validation.MODELS
SSDS = {f"{name}.ssp": scenarios.SSD_DIR / f"{name}.ssd" for name in scenarios.SCENARIOS}


def _build_native(build, capsys):
    """The build's line on the native (FMI 2.0) FMUs."""
    runs._build_native(build / "fmus", build / "ssp", SSDS, compile_kernels=True, force=False, quiet=True)
    lines = capsys.readouterr().err.strip().splitlines()
    (line,) = [x for x in lines if x.startswith(f"{build}/fmus/native/: ")]
    return line


def _kit(path):
    return [(n, d) for n, d, _ in native_build.kit_members(path)]


@pytest.fixture(scope="module")
def build(native_builds, tmp_path_factory):
    """A build folder as `spacerobot build` leaves it (the session's, tests/conftest.py
    `native_builds`), copied: a test here rewrites kits and rebuilds."""
    root = tmp_path_factory.mktemp("native_kit") / "build"
    shutil.copytree(native_builds, root)
    return root


@pytest.mark.parametrize("model", MODELS)
def test_native_fmu_carries_the_pythonfmu_kit_and_passes_it(build, capsys, model):
    nat = build / "fmus" / "native" / f"{model}.fmu"
    kit = _kit(nat)
    assert kit and kit == _kit(build / "fmus" / f"{model}.fmu")      # the same files, byte for byte
    code, out = run_cli(["validate", str(nat)], capsys)
    assert code == 0, out
    assert out.splitlines()[-1].startswith(f"PASS: {model}: ") and "in the FMU" in out


def test_changed_parameter_fails_on_the_native_fmu(build, capsys):
    """docs/validation.md's example on the native SlowController: c1 = 12 instead of 10."""
    code, out = run_cli(["validate", str(build / "fmus" / "native" / "SlowController.fmu"), "--set", "c1=12"], capsys)
    assert code == 1
    lines = out.splitlines()
    for name in ("tau_c0", "tau_c1", "tau_c2"):
        assert any(line.split()[:1] == [name] and "FAIL" in line for line in lines), (name, out)
    assert lines[-1].startswith("FAIL: SlowController: outputs out of tolerance: tau_c0, tau_c1, tau_c2")


def _rewrite_kit(fmu, name, edit):
    """The pythonfmu FMU with one kit file edited (what a rebuild with new references does)."""
    members = [(n, edit(d) if n == f"{native_build.KIT}{name}" else d, c) for n, d, c in build_cache.read_members(fmu)]
    build_cache.write_zip(fmu, members)


def test_new_references_rebuild_the_native_fmu_and_a_failing_one_is_refused(build, capsys):
    """The kit is in the native FMUs' cache key: a changed kit rebuilds that native FMU (and repacks
    the SSPs), never leaving the old kit; a kit the native FMU does not pass stops the build, naming
    the FMU and the outputs, and nothing stale is recorded."""
    assert _build_native(build, capsys) == f"{build}/fmus/native/: 5 native FMUs and {len(SSDS)} native SSPs up to date"
    py, nat = build / "fmus" / "DeadZoneActuator.fmu", build / "fmus" / "native" / "DeadZoneActuator.fmu"
    saved = py.read_bytes()
    try:
        _rewrite_kit(py, "README.md", lambda d: d + b"\nrebuilt\n")
        assert _build_native(build, capsys).startswith(f"{build}/fmus/native/: 1 native FMUs built; {len(SSDS)} native SSPs packed")
        assert _kit(nat) == _kit(py) and _kit(nat)[-1][1].endswith(b"\nrebuilt\n")
        # a reference the FMU does not reproduce: tau0 one N m off in the first row
        _rewrite_kit(py, "DeadZoneActuator_ref.csv", lambda d: _bump_first_value(d))
        with pytest.raises(SystemExit, match=r"native FMUs: DeadZoneActuator.fmu fails its reference:(.|\n)*"
                                             r"FAIL: DeadZoneActuator: outputs out of tolerance: tau0"):
            _build_native(build, capsys)
        capsys.readouterr()
        assert not build_cache.Manifest(nat.parent).fresh(nat.name, native_build.input_key(
            "DeadZoneActuator", py, native.find_compiler()))
    finally:
        py.write_bytes(saved)
    assert _build_native(build, capsys).startswith(f"{build}/fmus/native/: 1 native FMUs built")
    assert _kit(nat) == _kit(py)


def _bump_first_value(csv: bytes) -> bytes:
    header, first, *rest = csv.decode().split("\n")
    assert header.split(",")[:2] == ["time", "tau0"], header
    cells = first.split(",")
    cells[1] = repr(float(cells[1]) + 1.0)
    return "\n".join([header, ",".join(cells), *rest]).encode()
