"""The registry of our FMUs: one entry per FMU, read by the builder (fmus/build.py), the closed
loop (orchestrator/loop.py), the shipped scenarios (orchestrator/scenarios.py) and the
validation (orchestrator/validation/).

An entry names the FMU's instance in the shipped systems, its model identifier, the module and
class in fmus/ holding the slave, the packages it bundles and the compiled kernels it uses (the
builder's part), and its parameter table (`table(modes)`: the model parameters, in the order
the FMU registers them, and the run setting `compiled_kernels`, role RUN_SETTING, where it has
a kernel).
What belongs to the orchestrator (each FMU's validation stimulus) is attached there by model
name, in one table (orchestrator/validation/signals.py `STIMULI`).

The order is the shipped systems' signal flow: reference -> plant -> slow controller -> fast
controller -> actuator. It orders the SSD components, the build and docs/parameters.md.

Adding an FMU: an entry here, its slave in fmus/, its model and parameter table in plant/ or
controllers/, and its stimulus in orchestrator/validation/signals.py.

Not bundled into any FMU (fmus/build.py FMU_SUPPORT), so the tables are imported when asked
for: importing the registry costs nothing (the builder's command line stays quick).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Callable, Dict, FrozenSet, Sequence, Tuple

__all__ = ["BUNDLED_PACKAGES", "FmuEntry", "FMUS", "BY_MODEL", "INSTANCES", "entry", "run_settings"]

BUNDLED_PACKAGES = ("plant", "controllers")
# The controllers' run setting as docs/parameters.md describes it (each FMU's own description
# names what its kernel computes: its modelDescription.xml).
_PER_CALL = "its per-call math"


def _plant_table(modes):
    from plant.setup import plant_fmu_table
    return plant_fmu_table(modes)


def _reference_table(modes):
    from controllers.reference import reference_table
    return reference_table(len(modes) + 1)


def _slow_table(modes):
    from controllers.compiled import kernel_switch
    from controllers.dsc import slow_table
    return slow_table(modes) + kernel_switch(_PER_CALL, carried=True)


def _fast_table(modes):
    from controllers.compiled import kernel_switch
    from controllers.lqr import fast_table
    return fast_table(modes) + kernel_switch(_PER_CALL, carried=True)


def _dead_zone_table(modes):
    from controllers.compiled import kernel_switch
    from controllers.dead_zone import dead_zone_table
    return dead_zone_table(len(modes)) + kernel_switch(_PER_CALL, carried=True)


@dataclass(frozen=True)
class FmuEntry:
    """One FMU.

    Parameters
    ----------
    instance : str
        Its component name in the shipped systems (orchestrator/ssd/).
    model : str
        The model identifier (modelName, the FMU's file name).
    module, class_name : str
        The module in fmus/ and the slave class in it.
    table : callable
        modes -> the FMU's ParameterTable (its run setting at start value true).
    packages : sequence of str
        The packages it bundles.
    kernels : sequence of str
        The bundled packages whose compiled kernel it uses.
    """

    instance: str
    model: str
    module: str
    class_name: str
    table: Callable
    packages: Sequence[str] = BUNDLED_PACKAGES
    kernels: Sequence[str] = ()

    @property
    def model_name(self) -> str:
        """The model identifier (the builder's name for it)."""
        return self.model


FMUS: Tuple[FmuEntry, ...] = (
    FmuEntry("reference", "Reference", "reference_fmu", "Reference", _reference_table),
    FmuEntry("plant", "SpaceRobotPlant", "plant_fmu", "SpaceRobotPlant", _plant_table,
             packages=("plant",), kernels=("plant",)),
    FmuEntry("slow_controller", "SlowController", "slow_controller_fmu", "SlowController", _slow_table,
             kernels=("controllers",)),
    FmuEntry("fast_controller", "FastController", "fast_controller_fmu", "FastController", _fast_table,
             kernels=("controllers",)),
    FmuEntry("actuator", "DeadZoneActuator", "dead_zone_fmu", "DeadZoneActuator", _dead_zone_table,
             kernels=("controllers",)),
)
BY_MODEL: Dict[str, FmuEntry] = {e.model: e for e in FMUS}
INSTANCES: Dict[str, str] = {e.instance: e.model for e in FMUS}     # instance name -> model


def entry(model: str) -> FmuEntry:
    """The entry of `model`.

    Raises
    ------
    KeyError
        An unknown model, naming it and ours.
    """
    try:
        return BY_MODEL[model]
    except KeyError:
        raise KeyError(f"unknown FMU {model!r}; ours: {', '.join(BY_MODEL)}") from None


@lru_cache(maxsize=None)
def run_settings() -> FrozenSet[str]:
    """The names of every FMU's run settings (rows with role RUN_SETTING: they select how the
    FMU computes, not what), from the tables at Table 1's modes."""
    from plant.table1 import MODES
    return frozenset(name for e in FMUS for name in e.table(MODES).run_settings)
