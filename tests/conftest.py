"""Shared fixtures and markers.

- `fmu_dir`: the FMUs built once per test session from the sources, into a temporary folder
  (never the repository's build/ output, so a stale FMU can never be tested);
- `ssp_dir`: the shipped scenarios packed with those FMUs.

Markers (pyproject.toml, --strict-markers): `fmu` (uses built FMUs; set automatically for every
test that uses `fmu_dir`), `cosim` (runs whole co-simulations; set for every test that uses
`ssp_dir`), `slow` (takes more than ~10 s on its own). `-m "not slow"` gives a quick run.
RuntimeWarning is an error (pyproject.toml) unless a test expects it (pytest.warns).

Requirements (what the product promises: the compiled kernels, the external hosts and tools).
A test that cannot run here skips with the missing requirement as its reason. Under
`--require-all` (what .ci/run passes) or with CI=true in the environment (CI sets it), every
such skip is a FAILURE with that reason instead (SPACEROBOT_KERNELS=numpy too: test_kernels.py
then skips, naming the switch):
CI stays green only if everything the docs claim was actually tried. Locally the default is
lenient; SPACEROBOT_ALLOW_SKIPS=1 is the explicit opt-out under CI=true (not under
--require-all). The terminal summary says which mode ran and what was skipped.
A skip that is not a missing requirement (none today) starts its reason with "not applicable:".
"""
import os
import sys
from pathlib import Path

# one BLAS thread, as the orchestrator sets it (orchestrator/__init__.py), before numpy loads
for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import pytest  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))


NOT_APPLICABLE = "not applicable:"


def pytest_addoption(parser):
    parser.addoption("--require-all", action="store_true", default=False,
                     help="a skip for a missing requirement (compiled kernel, external host or tool, "
                          "extra) is a failure (CI)")


def _requirement_mode(config):
    """(strict, why) from the option and the environment."""
    if config.getoption("--require-all"):
        return True, "--require-all"
    if os.environ.get("CI", "").lower() in ("true", "1", "yes"):
        if os.environ.get("SPACEROBOT_ALLOW_SKIPS") == "1":
            return False, "CI=true but SPACEROBOT_ALLOW_SKIPS=1"
        return True, "CI=true"
    return False, "local run (no --require-all, CI unset)"


def pytest_configure(config):
    config._requirements = _requirement_mode(config)
    config._requirement_skips = []


def _skip_reason(rep):
    lr = rep.longrepr
    if isinstance(lr, tuple) and len(lr) == 3:
        return str(lr[2]).removeprefix("Skipped: ")
    return str(lr)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    if not rep.skipped or hasattr(rep, "wasxfail"):
        return
    reason = _skip_reason(rep)
    if reason.startswith(NOT_APPLICABLE):
        return
    strict, why = item.config._requirements
    item.config._requirement_skips.append((item.nodeid, reason))
    if strict:
        rep.outcome = "failed"
        rep.longrepr = f"missing requirement ({why} makes it a failure): {reason}"


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    strict, why = config._requirements
    skips = config._requirement_skips
    if strict:
        line = f"requirements: enforced ({why}); {len(skips)} test(s) failed for a missing requirement"
    else:
        line = (f"requirements: NOT enforced ({why}); {len(skips)} test(s) skipped for a missing requirement, "
                "which CI (--require-all) fails")
    terminalreporter.write_line(line, red=bool(skips), yellow=not strict and not skips, bold=True)
    for nodeid, reason in sorted(set(skips))[:20]:
        terminalreporter.write_line(f"  {nodeid}: {reason}")


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    from fmus.build import build_all
    out = tmp_path_factory.mktemp("fmus")
    build_all(out_dir=out, quiet=True)
    return out


@pytest.fixture(scope="session")
def native_builds(fmu_dir, tmp_path_factory):
    """A build folder as `spacerobot build` leaves it, once per session: fmus/ the session's
    pythonfmu FMUs with their references attached, fmus/native and fmus/fmi3 the native FMI 2.0 and
    3.0 FMUs made from them (with Windows binaries where mingw-w64 is found), ssp/native and
    ssp/fmi3 the SSPs packed with them. Shared read-only by every native test module (one build of
    the native FMUs instead of one per module); a test that changes it works on a copy."""
    import shutil
    from fmus import native_build
    from orchestrator import runs, scenarios, validation
    from plant import native
    if native.find_compiler() is None:
        pytest.skip("no C compiler found (set CC, or install cc/gcc/clang)")
    root = tmp_path_factory.mktemp("native_builds")
    (root / "fmus").mkdir()
    for m in native_build.MODELS:
        shutil.copy2(fmu_dir / f"{m}.fmu", root / "fmus")
    validation.attach_references(root / "fmus", quiet=True)
    ssds = {f"{name}.ssp": scenarios.SSD_DIR / f"{name}.ssd" for name in scenarios.SCENARIOS}
    runs._build_native(root / "fmus", root / "ssp", ssds, compile_kernels=True, force=False, quiet=True)
    return root


@pytest.fixture(scope="session")
def ssp_dir(fmu_dir, tmp_path_factory):
    from orchestrator import scenarios
    out = tmp_path_factory.mktemp("ssp")
    scenarios.build_ssps(fmu_dir, out)
    return out


def pytest_collection_modifyitems(config, items):
    for item in items:
        names = getattr(item, "fixturenames", ())
        if "fmu_dir" in names:
            item.add_marker(pytest.mark.fmu)
        if "ssp_dir" in names:
            item.add_marker(pytest.mark.cosim)
