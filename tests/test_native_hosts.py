"""The native SSPs (build/ssp/native, issue 19) in the external hosts: libcosim and Ecos run them
unchanged and equal our Jacobi master on the same SSP, as tests/test_external_hosts.py shows for
the pythonfmu SSPs (its host runners are reused here: each host runs in a child process).

Tolerances, as there: with libcosim's time arithmetic (integer nanoseconds) our Jacobi master
gives libcosim's numbers bitwise (same algorithm, same FMUs, same doubles); with our own
(h exact) the one-ulp step differences from k = 8 on grow to ~1e-13 of each variable's range
over the loop, so 1e-9 of each variable's largest magnitude. Ecos's time arithmetic gives our
step, so bitwise. Gauss-Seidel differs from all of them by orders of magnitude more: the
comparison tells the algorithms apart. (Two native plant instances in two threads equal one
after the other: tests/test_native_plant_fmu.py; libcosim here steps the five FMUs from its
thread pool.)"""
from __future__ import annotations

import re
import zipfile

import numpy as np
import pytest

from fmus import native_build
from orchestrator import runs, scenarios
from orchestrator.master import CoSimulation
from plant import native
from tests.test_external_hosts import (ECOS_COMPARED, RECORD, _jacobi_step, needs_ecos, needs_libcosim, run_ecos,
                                       run_libcosim)

# builds the five native FMUs (~15 s here): the full suite's, as tests/test_native_wiring.py
pytestmark = pytest.mark.slow
SSDS = {f"{name}.ssp": scenarios.SSD_DIR / f"{name}.ssd" for name in scenarios.SCENARIOS}
RTOL = 1e-9


@pytest.fixture(scope="module")
def native_ssp(native_builds):
    """build/ssp/native as `spacerobot build` leaves it (tests/conftest.py `native_builds`)."""
    out = native_builds / "ssp" / "native"
    for name in SSDS:               # the native FMUs are what is packed
        with zipfile.ZipFile(out / name) as z:
            for m in ("SpaceRobotPlant", "SlowController", "FastController", "DeadZoneActuator", "Reference"):
                with zipfile.ZipFile(z.open(f"resources/{m}.fmu")) as fmu:
                    assert native_build.GENERATION_TOOL.encode() in fmu.read("modelDescription.xml"), (name, m)
    return out


@needs_libcosim
@pytest.mark.parametrize("name, step, stop", [("practical_wAFA", 1e-3, 0.5), ("paper_wAFA", 1e-5, 0.02)])
def test_libcosim_runs_the_native_ssp_like_our_jacobi_master(native_ssp, name, step, stop):
    """libcosim is Jacobi: the practical loop at its 1 ms (Jacobi limit 1.21 ms), the paper's at
    10 us (its 50 us is beyond the Jacobi limit, 17 us: orchestrator/stability.py)."""
    h = _jacobi_step(name, step)[0]
    n = int(round(stop / h))
    lc = run_libcosim(native_ssp / f"{name}.ssp", h, n)
    assert lc["ok"], lc["error"]
    assert lc["steps"] == n and abs(lc["time"] - stop) < 1e-12 and lc["values"].shape == (n, len(RECORD))
    spec = lambda: scenarios.load(name, native_ssp.parent, fmus="native")
    same_steps = CoSimulation(spec(), h, stop, algorithm="jacobi", record=RECORD, quiet=True,
                              ticks_per_second=1_000_000_000).run().values[1:]
    assert np.array_equal(same_steps, lc["values"]), np.abs(same_steps - lc["values"]).max()
    jacobi = CoSimulation(spec(), h, stop, algorithm="jacobi", record=RECORD, quiet=True).run().values[1:]
    gauss = CoSimulation(spec(), h, stop, record=RECORD, quiet=True).run().values[1:]
    scale = np.abs(jacobi).max(axis=0)
    rel = np.abs(lc["values"] - jacobi).max(axis=0) / scale
    rel_gs = np.abs(lc["values"] - gauss).max(axis=0) / scale
    print(f"{name}: libcosim vs our Jacobi on the native SSP: relative {rel.max():.3g}; vs Gauss-Seidel {rel_gs.max():.3g}")
    print(f"largest joint motion {np.ptp(jacobi[:, :3], axis=0).max():.3g} rad")
    assert np.ptp(jacobi[:, :3], axis=0).max() > 1e-3            # the robot moved
    assert np.all(rel < RTOL), dict(zip(RECORD, rel))
    assert rel_gs.max() > 1e-5, rel_gs.max()


@needs_libcosim
def test_libcosim_invalid_parameter_on_the_native_ssp_fails_cleanly(native_ssp):
    """The native plant refuses with the pythonfmu FMU's message through the FMI logger."""
    lc = run_libcosim(native_ssp / "practical_wAFA.ssp", 1e-3, 5, record=["plant.q1"], overrides={"plant.l1": -1.0})
    assert not lc["ok"] and lc["error"].startswith("Simulation error: plant:") and lc["steps"] == 0, lc
    assert "l1=-1.0: must be > 0" in lc["log"], lc["log"][-2000:]


@needs_ecos
@pytest.mark.parametrize("name", ["practical_wAFA", "practical_woAFA"])
def test_ecos_runs_the_native_ssp_like_our_jacobi_master(native_ssp, name):
    """As tests/test_external_hosts.py for the pythonfmu SSP: every SSP binding applied (read back
    typed), and the plant's states and the torques the plant and the actuator receive equal our
    Jacobi master's on the same native SSP bitwise, at 1 ms over 0.3 s."""
    h, T = 1e-3, 0.3
    n = int(round(T / h))
    spec = scenarios.load(name, native_ssp.parent, fmus="native")
    kinds = {bool: "bool", int: "integer", float: "real"}
    bindings = {f"{inst}::{var}": value for inst, values in spec.parameters.items() for var, value in values.items()}
    with zipfile.ZipFile(native_ssp / f"{name}.ssp") as z:
        assert len(bindings) == len(re.findall(r"<ssv:Parameter ", z.read("SystemStructure.ssd").decode())) == 10
    ec = run_ecos(native_ssp / f"{name}.ssp", h, n, [e for e, _ in ECOS_COMPARED],
                  {k: kinds[type(v)] for k, v in bindings.items()}, name)
    assert ec["checks"] == bindings and all(type(ec["checks"][k]) is type(v) for k, v in bindings.items()), ec["checks"]
    ours = CoSimulation(spec, h, T, algorithm="jacobi", record=[r for _, r in ECOS_COMPARED], quiet=True).run().values[1:]
    got = np.array(ec["values"])
    assert got.shape == ours.shape == (n, len(ECOS_COMPARED))
    assert np.array_equal(got, ours), {r: float(d) for (_, r), d in zip(ECOS_COMPARED, np.abs(got - ours).max(axis=0))}
    assert np.ptp(ours[:, :3], axis=0).max() > 0.01
