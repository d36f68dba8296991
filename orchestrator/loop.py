"""The closed loop of the shipped systems, composed once from the pure models.

    tau_c = S(x_s, q, q', q_d, q_d')            slow controller, Eq. 34
    tau_f = F(q, q', delta, delta', tau_c)      fast controller, Eqs. 14, 16, 57
    tau   = D(tau_c, tau_f)                     actuator, Eqs. 13, 21 (the dead zone, or a
                                                 stand-in passed by the caller)

`components(parameters)` configures the pure models from FMU parameter values exactly as the
FMUs do: each FMU's parameter table (plant/setup.py, controllers/*.py) and each model's
`from_fmu_parameters` are the same code. `chain` evaluates the three stages in the master's
Gauss-Seidel order; the monolithic reference (orchestrator/monolithic.py), the sampled
stability map (orchestrator/stability.py) and the tests all use it, so the loop's wiring lives
here and in the SSD connections only (tests/test_cosimulation.py proves the master's
co-simulation equals this loop).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Dict, Mapping, Optional

import numpy as np

from controllers.dead_zone import DeadZoneParameters, actuator_output
from controllers.dsc import SlowController, SlowControllerParameters
from controllers.lqr import FastController, FastControllerParameters
from controllers.reference import Reference, ReferenceParameters
from fmus.registry import FMUS, INSTANCES
from plant import table1
from plant.fmu_parameters import RUN_SETTING, ParameterError, ParameterTable
from plant.parameters import StateLayout
from plant.setup import PlantBuild, build_plant

from .scenarios import SCENARIOS
from .overrides import apply_overrides, with_plant_copies

__all__ = ["MODES", "INSTANCES", "fmu_tables", "model_tables", "Components", "components", "slow_command",
           "fast_command", "dead_zone_actuator", "chain", "gauss_seidel_step", "parameter_kinds",
           "scenario_parameters", "parameters_markdown"]

MODES = table1.MODES


def fmu_tables(modes=MODES) -> Dict[str, ParameterTable]:
    """FMU model name -> its parameter table as the registry gives it (fmus/registry.py): the
    model parameters and the run settings."""
    return {e.model: e.table(modes) for e in FMUS}


def model_tables(modes=MODES) -> Dict[str, ParameterTable]:
    """FMU model name -> its model parameters (without the run setting `compiled_kernels`,
    which selects a path and changes no number beyond round-off)."""
    return {model: table.model_rows() for model, table in fmu_tables(modes).items()}


@dataclass
class Components:
    """The pure models of one configured system, as its FMUs build them."""

    plant: PlantBuild
    slow: SlowController
    fast: Optional[FastController]              # None: no fast controller (tau_f = 0)
    dead_zone: Optional[DeadZoneParameters]     # None: no dead zone (tau = tau_c + tau_f)
    reference: Reference
    parameters: Dict[str, Dict[str, object]]

    @property
    def layout(self) -> StateLayout:
        return self.plant.model.layout

    @property
    def model(self):
        return self.plant.model

    @property
    def integrator(self):
        return self.plant.integrator


def _values(tables, parameters, instance):
    table = tables[INSTANCES[instance]]
    values = {k: v for k, v in parameters.get(instance, {}).items()
              if k not in table.by_name or table.by_name[k].role != RUN_SETTING}
    try:
        return table.model_rows().complete(values)
    except KeyError as exc:
        raise KeyError(f"{instance}: {exc.args[0]}") from None


def components(parameters: Mapping[str, Mapping[str, object]], compiled: Optional[bool] = None,
               modes=MODES) -> Components:
    """The pure models configured by FMU parameter values {instance: {name: value}} (missing
    ones at their defaults; an unknown instance or name is a KeyError naming it). The plant
    integrator uses the compiled kernel when available unless `compiled` is False."""
    unknown = set(parameters) - set(INSTANCES)
    if unknown:
        raise KeyError(f"unknown instances {sorted(unknown)} (instances: {', '.join(INSTANCES)})")
    tables = fmu_tables(modes)
    get = lambda inst: _values(tables, parameters, inst)

    def built(inst, make):
        """make(), a ParameterError named as the FMU names it ('plant: l1=-1.0: must be > 0')."""
        try:
            return make()
        except ParameterError as exc:
            raise ParameterError(exc.field, exc.value, exc.reason, exc.index,
                                 text=f"{inst}: {tables[INSTANCES[inst]].fmu_message(exc)}") from None

    plant = built("plant", lambda: build_plant(get("plant"), modes, compiled=compiled))
    slow = built("slow_controller", lambda: SlowController(SlowControllerParameters.from_fmu_parameters(
        tables["SlowController"].fields(get("slow_controller")), modes)))
    fast = built("fast_controller", lambda: FastController(FastControllerParameters.from_fmu_parameters(
        tables["FastController"].fields(get("fast_controller")), modes)))
    dead_zone = built("actuator", lambda: DeadZoneParameters.from_fmu_parameters(
        tables["DeadZoneActuator"].fields(get("actuator")), len(modes)))
    reference = built("reference", lambda: Reference(ReferenceParameters.from_fmu_parameters(
        tables["Reference"].fields(get("reference")))))
    return Components(plant, slow, fast, dead_zone, reference, {k: dict(v) for k, v in parameters.items()})


def slow_command(c: Components, slow_state, q, dq, qd, dqd) -> np.ndarray:
    """tau_c of Eq. 34."""
    return c.slow.output(slow_state, q, dq, qd, dqd)


def fast_command(c: Components, y, tau_c) -> np.ndarray:
    """tau_f of Eq. 57 from the plant state y = [x; x'] and the slow command (zero without a
    fast controller)."""
    lay = c.layout
    N, n1 = lay.n, lay.n_q
    if c.fast is None:
        return np.zeros(n1)
    return c.fast.output(y[:n1], y[N:N + n1], y[n1:N], y[N + n1:2 * N], tau_c)


def dead_zone_actuator(c: Components) -> Callable:
    """The actuator of Eqs. 13, 21 with the configured dead zone (tau_c + tau_f without one)."""
    if c.dead_zone is None:
        return lambda tau_c, tau_f: tau_c + tau_f
    return lambda tau_c, tau_f: actuator_output(tau_c, tau_f, c.dead_zone)


def chain(c: Components, slow_state, y, qd, dqd, actuator: Optional[Callable] = None):
    """(tau_c, tau_f, tau) at one instant, in the master's Gauss-Seidel order, with the
    `actuator` given (default: the configured dead zone)."""
    lay = c.layout
    N, n1 = lay.n, lay.n_q
    tau_c = slow_command(c, slow_state, y[:n1], y[N:N + n1], qd, dqd)
    tau_f = fast_command(c, y, tau_c)
    tau = (actuator or dead_zone_actuator(c))(tau_c, tau_f)
    return tau_c, tau_f, tau


def gauss_seidel_step(c: Components, y, slow_state, qd, dqd, h, actuator: Optional[Callable] = None):
    """One communication step of the master's Gauss-Seidel sequence on the pure models:
    (y(t + h), slow state at t + h, (tau_c, tau_f, tau) applied over the step)."""
    lay = c.layout
    N, n1 = lay.n, lay.n_q
    torques = chain(c, slow_state, y, qd, dqd, actuator)
    y_next = c.integrator.step(y, torques[2], h)
    s_next = c.slow.update(slow_state, y[:n1], y[N:N + n1], qd, dqd, h)
    return y_next, s_next, torques


def parameter_kinds(modes=MODES) -> Dict[str, Dict[str, str]]:
    """instance -> {its FMU's parameter: "real" / "integer" / "boolean"} (from the parameter
    tables the FMUs register, run settings included)."""
    tables = fmu_tables(modes)
    return {inst: {e.name: e.kind for e in tables[model]} for inst, model in INSTANCES.items()}


def scenario_parameters(name: str, overrides=()) -> Dict[str, Dict[str, object]]:
    """A shipped scenario's FMU parameters (orchestrator/scenarios.py), plant values copied to
    the components that model the plant, then the `instance.variable=value` overrides applied as
    `--set` applies them (orchestrator/overrides.py)."""
    if name not in SCENARIOS:
        raise KeyError(f"unknown scenario {name!r}; shipped: {', '.join(SCENARIOS)}")
    kinds = parameter_kinds()
    params = with_plant_copies(SCENARIOS[name].parameters, kinds, "plant")
    return apply_overrides(params, list(overrides or ()), kinds, "plant")


def parameters_markdown(modes=MODES) -> str:
    """docs/parameters.md: every FMU's parameters from its table (regenerated by `spacerobot ssd`,
    checked by tests/test_cosimulation.py)."""
    lines = ["# FMU parameters", "",
             "Generated from the parameter tables (`spacerobot ssd` rewrites this file; a test checks it is",
             "current). Start values are the defaults: Table 1 where the paper gives the value,",
             "controllers/chosen_values.py where it does not. Value references are not listed: they",
             "depend on registration order; read them from each FMU's modelDescription.xml.", ""]
    for model, table in fmu_tables(modes).items():
        lines += [f"## {model}", "", "| parameter | type | unit | start | description |", "|---|---|---|---|---|"]
        for e in table:
            start = e.start if e.kind != "boolean" else str(bool(e.start)).lower()
            if e.role == RUN_SETTING:
                start = "true if the FMU carries a kernel"
            lines.append(f"| `{e.name}` | {e.kind} | {e.unit} | {start!r} | {e.description} |".replace("'", ""))
        lines.append("")
    return "\n".join(lines)
