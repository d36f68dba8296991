"""The plant as the SpaceRobotPlant FMU runs it: its parameter table and the objects it builds.

`plant_fmu_table(modes)` is the FMU's parameter table (plant/fmu_parameters.py): the physical
parameters of `plant_table`, the initial state, the RK4 substep fraction, the small-deflection
bound and the kernel switch. `build_plant(values, modes)` turns FMU parameter values into the
model, its run settings and its integrator, exactly as the FMU does (fmus/plant_fmu.py), for
the stability analysis and the monolithic reference too.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Tuple

import numpy as np

from . import table1
from .fmu_parameters import FmuParameter, ParameterError, ParameterTable, check_finite, kernel_switch_row
from .integrator import FREQUENCY_MARGIN, SUBSTEP_FRACTION, PlantIntegrator
from .model import SpaceRobotModel
from .parameters import PlantParameters, StateLayout, plant_table

# Assumed modes and a linear spring are small-deflection models: a modal coordinate (or chi)
# beyond this fraction of its link length (of l0 for chi) is outside their validity, and in
# practice means a diverged closed loop (the paper's largest transient is 0.11 m on 1.5 m).
DEFLECTION_LIMIT = 0.5
# A state this large means the integration has diverged (the plant has no such motion).
DIVERGENCE_LIMIT = 1e6
# At most this many RK4 substeps per simulated second (omega_max / substep_fraction, the
# integrator's rate; plant/integrator.py): the default fraction needs 1.8e4 in the paper
# configuration, so the limit admits fractions down to ~1/500 of the default (0.035 -> 6.3e-5),
# about 20 s of computing per simulated second. A smaller fraction, or parameters whose top
# frequency needs more, is refused at initialization naming substep_fraction: its substep count
# would otherwise overflow the kernel's C int (1e-300 made it 0, and the plant never moved).
MAX_SUBSTEP_RATE = 1e7


def initial_positions(modes) -> Tuple[float, ...]:
    """Table 1's q(0) and chi(0) for the paper's structure; other sizes start at zero."""
    lay = StateLayout(tuple(modes))
    x0 = [0.0] * lay.n
    if lay.n_q == len(table1.Q_INITIAL):
        x0[:lay.n_q] = table1.Q_INITIAL
    x0[lay.chi] = table1.CHI_INITIAL
    return tuple(x0)


@dataclass(frozen=True)
class PlantSetup:
    """How the plant FMU runs its model: the initial state [x0; v0] (docs/conventions.md order), the
    RK4 substep fraction (plant/integrator.py) and the small-deflection bound."""

    x0: Tuple[float, ...]
    v0: Tuple[float, ...]
    substep_fraction: float = SUBSTEP_FRACTION
    deflection_limit: float = DEFLECTION_LIMIT

    def __post_init__(self):
        for name in ("x0", "v0"):
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))
            check_finite(name, getattr(self, name))
        for name in ("substep_fraction", "deflection_limit"):
            check_finite(name, float(getattr(self, name)))
        if not (0.0 < self.substep_fraction <= 1.0):
            raise ParameterError("substep_fraction", self.substep_fraction, "must be in (0, 1]")
        if not self.deflection_limit > 0:
            raise ParameterError("deflection_limit", self.deflection_limit, "must be > 0")


def plant_fmu_table(modes, compiled_default: bool = True) -> ParameterTable:
    """The SpaceRobotPlant FMU's parameters (module docstring)."""
    lay = StateLayout(tuple(modes))
    names = lay.names()
    x0 = initial_positions(modes)
    rows = [FmuParameter("deflection_limit", "setup.deflection_limit", None, "1",
                         "Largest |xi| (|chi|) as a fraction of its link length (l0): beyond, doStep fails",
                         DEFLECTION_LIMIT),
            FmuParameter("substep_fraction", "setup.substep_fraction", None, "1",
                         "Integrator substep times the highest natural frequency (RK4; see plant/integrator.py "
                         "for its error table)", SUBSTEP_FRACTION)]
    for k, name in enumerate(names):
        rows.append(FmuParameter(f"{name}_start", "setup.x0", k, "rad" if k < lay.n_q else "m",
                                 f"Initial value of {name}", x0[k]))
    for k, name in enumerate(names):
        rows.append(FmuParameter(f"d{name}_start", "setup.v0", k, "rad/s" if k < lay.n_q else "m/s",
                                 f"Initial value of d{name}/dt", 0.0))
    rows.append(kernel_switch_row("Integrate with the compiled kernel this FMU carries (start value true: it carries "
                                  "one for the platform it was built on); false: the numpy reference path",
                                  compiled_default))
    return plant_table(modes, prefix="plant.") + ParameterTable(rows)


@dataclass
class PlantBuild:
    """What `build_plant` makes: the model, its run settings and its integrator, and the bound
    of every state the FMU checks after a step (the deflection bounds on xi and chi, else the
    divergence limit)."""

    params: PlantParameters
    setup: PlantSetup
    model: SpaceRobotModel
    integrator: PlantIntegrator
    deflection_bound: np.ndarray      # per flexible coordinate, m
    state_bound: np.ndarray           # per state [x; x']

    @property
    def y0(self) -> np.ndarray:
        return np.array(self.setup.x0 + self.setup.v0)


def build_plant(values: Mapping[str, object], modes, compiled: bool | None = None) -> PlantBuild:
    """Model, settings and integrator from plant FMU parameter values (missing ones at their
    defaults). compiled: None uses the compiled kernel when available (as the FMU's
    `compiled_kernels` true does), False never. A ParameterError names the model's field;
    `plant_fmu_table(modes).fmu_message` turns it into the FMU's name."""
    table = plant_fmu_table(modes)
    fields = table.fields(values)
    try:
        params = PlantParameters.from_fmu_parameters(fields["plant"], modes)
    except ParameterError as exc:
        raise exc.within("plant") from None
    try:
        setup = PlantSetup(**fields["setup"])
    except ParameterError as exc:
        raise exc.within("setup") from None
    return plant_build(params, setup, compiled)


def plant_build(params: PlantParameters, setup: PlantSetup, compiled: bool | None = None) -> PlantBuild:
    """The PlantBuild of validated parameters and settings (see `build_plant`)."""
    model = SpaceRobotModel(params)
    lay = model.layout
    bound = np.zeros(lay.n)
    for i in range(1, params.n_links + 1):
        bound[lay.xi_of_link(i)] = setup.deflection_limit * params.lengths[i - 1]
    bound[lay.chi] = setup.deflection_limit * params.l0
    state_bound = np.full(2 * lay.n, DIVERGENCE_LIMIT)
    state_bound[lay.n_q:lay.n] = np.minimum(bound[lay.n_q:], DIVERGENCE_LIMIT)
    x_ref = np.where(np.arange(lay.n) < lay.n_q, setup.x0, 0.0)
    integrator = PlantIntegrator(model, x_ref=x_ref, substep_fraction=setup.substep_fraction,
                                 compiled=False if compiled is False else None)
    rate = integrator.omega_max / setup.substep_fraction
    if not rate <= MAX_SUBSTEP_RATE:
        raise ParameterError("setup.substep_fraction", setup.substep_fraction,
                             f"needs {rate:.3g} RK4 substeps per simulated second (top natural frequency "
                             f"{integrator.omega_max / FREQUENCY_MARGIN:.4g} rad/s x margin {FREQUENCY_MARGIN:g}), "
                             f"more than the limit {MAX_SUBSTEP_RATE:g} (plant/setup.py MAX_SUBSTEP_RATE)")
    return PlantBuild(params, setup, model, integrator, bound[lay.n_q:], state_bound)


__all__ = ["DEFLECTION_LIMIT", "DIVERGENCE_LIMIT", "MAX_SUBSTEP_RATE", "PlantSetup", "PlantBuild", "build_plant", "plant_build",
           "plant_fmu_table", "initial_positions"]
