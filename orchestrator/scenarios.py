"""The shipped scenarios: the paper's loop and a practical variant, each with DSC-wAFA and
DSC-woAFA, and DSC-wAFA with the robust anti-dead-zone term (`*_wAFA_robust`, not the
paper's). Their SSDs live in orchestrator/ssd/ (generated from this file by
`spacerobot ssd`, checked by a test); `spacerobot build` packs them with the FMUs into .ssp
files that external masters (libcosim, Ecos) read unchanged.

Connections follow docs/conventions.md: every input is connected to the one output of the same
name (plant q0 -> slow controller q0, slow controller tau_c0 -> fast controller tau_c0 and
actuator tau_c0, ...). A scenario sets a plant parameter once, on the plant; the SSD binds it
to every component that models the plant as well (orchestrator/system.py).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Sequence

from fmpy import read_model_description

from fmus.registry import INSTANCES as COMPONENTS
from controllers import chosen_values as _cv
from plant import table1

from .overrides import with_plant_copies
from .runs import FMU_KINDS
from .ssp import pack_ssp, read_ssp, ssd_of
from .system import Connection, SystemSpec

__all__ = ["SSD_DIR", "Scenario", "SCENARIOS", "PAPER_STEP", "PRACTICAL_STEP", "connections_by_name", "system_spec",
           "ssd_text", "write_ssds", "build_ssps", "FMU_KINDS", "ssp_folder", "load"]

SSD_DIR = Path(__file__).resolve().parent / "ssd"


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    step: float                                    # default communication step, s
    parameters: Dict[str, Dict[str, object]] = field(default_factory=dict)
    stop_time: float = table1.STOP_TIME


# Default steps: the largest "round" step below the stable limit that `spacerobot stable-step`
# reports for Gauss-Seidel (docs/stability.md).
PAPER_STEP = 5e-5
PRACTICAL_STEP = 1e-3
PRACTICAL_HUB_INERTIA = 0.05       # kg m^2 per joint: a small motor and gearbox rotor
# The practical fast controller's control weight. With the gain designed on the plant it
# controls (the hubs included), Table 1's R = 1 leaves the Jacobi loop (libcosim, Ecos) unstable
# at 1 ms: its limit is 0.58 ms (Gauss-Seidel 2.08 ms), because the matched design no longer
# cancels 70 % of the slow command (d tau_f / d tau_c = +0.65 instead of -0.70) and Jacobi's
# two-step delay around plant -> fast controller -> actuator does the rest. R = 30 keeps both
# algorithms stable at 1 ms with margin (Jacobi 1.21 ms, Gauss-Seidel 4.08 ms) and changes the
# vibration little (peak deflection 3.9e-2 m against 3.6e-2 m; docs/fidelity.md, issue 11).
PRACTICAL_LQR_R = 30.0

SCENARIOS: Dict[str, Scenario] = {}
for _variant, _afa in (("wAFA", True), ("woAFA", False)):
    SCENARIOS[f"paper_{_variant}"] = Scenario(
        f"paper_{_variant}",
        f"The paper's model and controllers (Table 1), DSC-{_variant}, at a stable step",
        PAPER_STEP, {"slow_controller": {"use_approximator": _afa}})
    SCENARIOS[f"practical_{_variant}"] = Scenario(
        f"practical_{_variant}",
        f"Joint hubs of {PRACTICAL_HUB_INERTIA} kg m^2 and the discrete-time LQR (R = {PRACTICAL_LQR_R:g}) designed "
        f"on that plant, DSC-{_variant}, at 1 ms",
        PRACTICAL_STEP,
        {"slow_controller": {"use_approximator": _afa},
         "plant": {"hub_inertia1": PRACTICAL_HUB_INERTIA, "hub_inertia2": PRACTICAL_HUB_INERTIA},
         "fast_controller": {"design": 1, "sample_period": PRACTICAL_STEP, "R": PRACTICAL_LQR_R}})
# DSC-wAFA with the robust anti-dead-zone term, which is ours, not the paper's (controllers/dsc.py,
# docs/fidelity.md): the same plant, controllers and step as the wAFA scenario of each family.
for _family in ("paper", "practical"):
    _base = SCENARIOS[f"{_family}_wAFA"]
    SCENARIOS[f"{_family}_wAFA_robust"] = Scenario(
        f"{_family}_wAFA_robust",
        _base.description.replace("DSC-wAFA", "DSC-wAFA plus a robust anti-dead-zone term (not in the paper)"),
        _base.step,
        {**_base.parameters, "slow_controller": {**_base.parameters["slow_controller"], "robust_term": True,
                                                 **(_cv.ROBUST_PRACTICAL if _family == "practical" else {})}})


def connections_by_name(model_descriptions: Dict[str, object]) -> List[Connection]:
    """Connect every input to the unique output of the same name in another instance."""
    outputs = {}
    for inst, md in model_descriptions.items():
        for v in md.modelVariables:
            if v.causality == "output":
                if v.name in outputs:
                    raise ValueError(f"output {v.name} of {inst} also in {outputs[v.name]}")
                outputs[v.name] = inst
    conns = []
    for inst, md in model_descriptions.items():
        for v in md.modelVariables:
            if v.causality == "input":
                if v.name not in outputs:
                    raise ValueError(f"input {inst}.{v.name} has no output of that name")
                conns.append(Connection(outputs[v.name], v.name, inst, v.name))
    return conns


def system_spec(scenario: Scenario, fmu_dir: Path) -> SystemSpec:
    """The scenario's system on the FMUs in fmu_dir, plant values bound to every component that
    models the plant."""
    comps = {inst: Path(fmu_dir) / f"{model}.fmu" for inst, model in COMPONENTS.items()}
    for inst, path in comps.items():
        if not path.is_file():
            raise FileNotFoundError(f"{inst}: FMU {path} not found (run `spacerobot build`)")
    mds = {inst: read_model_description(str(p)) for inst, p in comps.items()}
    names = {inst: {v.name for v in md.modelVariables if v.causality == "parameter"} for inst, md in mds.items()}
    params = with_plant_copies(scenario.parameters, names, "plant")
    return SystemSpec(scenario.name, comps, connections_by_name(mds), params, scenario.stop_time,
                      scenario.description)


def ssd_text(scenario: Scenario, fmu_dir: Path) -> str:
    """The scenario's SSD on the FMUs in fmu_dir (orchestrator/ssp.py `ssd_of`)."""
    return ssd_of(system_spec(scenario, fmu_dir))


def write_ssds(fmu_dir: Path, out_dir: Path = SSD_DIR) -> List[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for sc in SCENARIOS.values():
        p = out_dir / f"{sc.name}.ssd"
        p.write_text(ssd_text(sc, fmu_dir))
        paths.append(p)
    return paths


def build_ssps(fmu_dir: Path, out_dir: Path, names: Optional[Sequence[str]] = None) -> Dict[str, Path]:
    """Pack every shipped SSD (or those of `names`) with the built FMUs into out_dir/<scenario>.ssp."""
    return {name: pack_ssp(SSD_DIR / f"{name}.ssd", fmu_dir, Path(out_dir) / f"{name}.ssp")
            for name in (SCENARIOS if names is None else names)}


def ssp_folder(ssp_dir: Path, fmus: str = "pythonfmu") -> Path:
    """Where the shipped scenarios' SSPs on the FMUs of kind `fmus` are: ssp_dir, or
    ssp_dir/native (FMI 2.0) or ssp_dir/fmi3 (FMI 3.0) for the native C FMUs."""
    if fmus not in FMU_KINDS:
        raise ValueError(f"fmus {fmus!r}: must be one of {', '.join(FMU_KINDS)}")
    return Path(ssp_dir) if fmus == "pythonfmu" else Path(ssp_dir) / fmus


def load(name_or_path: str, ssp_dir: Path, fmus: str = "pythonfmu") -> SystemSpec:
    """A shipped scenario by name (its packed .ssp in ssp_dir, or ssp_dir/native for
    fmus="native") or any .ssp file (which carries its own FMUs: fmus must be the default)."""
    path, folder = Path(name_or_path), ssp_folder(ssp_dir, fmus)
    if path.suffix != ".ssp":
        if name_or_path not in SCENARIOS:
            raise KeyError(f"unknown scenario {name_or_path!r}; shipped: {', '.join(SCENARIOS)}")
        path = folder / f"{name_or_path}.ssp"
        if fmus != "pythonfmu" and not path.is_file():
            raise FileNotFoundError(f"{path} not found: `spacerobot build` makes the native FMUs and SSPs "
                                    f"(it needs a C compiler)")
    elif fmus != "pythonfmu":
        raise ValueError(f"fmus {fmus!r} with the .ssp file {name_or_path}: an .ssp file carries its own FMUs")
    return read_ssp(path)
