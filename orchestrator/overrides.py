"""Typed parameter values and overrides: the one check of a value against its FMU variable's
type, and `instance.variable=value` overrides applied to a system's parameter bindings, for
every way a value comes in (`--set`, a sweep, an SSP binding, a test, Session.set).

One place sets a plant parameter for the whole system. The controllers model the plant they
control (the slow controller its rigid parameters, the fast controller all its physical ones),
under the plant's own parameter names. So:
- the shipped SSDs bind a plant value to the plant and to every component that models it
  (`orchestrator.ssp.write_ssd` via `with_plant_copies`): libcosim, Ecos and our master apply
  it as written;
- an SSP that binds a plant value to the plant only gets the copies filled in by our master
  (`with_plant_copies`), a component's own binding is kept (an explicit mismatch);
- `--set plant.X=v` sets X on the plant and on every component that models it;
  `--set slow_controller.X=v` afterwards sets that component's copy alone.
A mismatch between plant and controllers therefore only comes from the nominal-model factors
that exist for it, or from an explicit override of a controller's own copy.
"""
from __future__ import annotations

import math
from typing import Dict, Iterable, Mapping, Optional, Sequence, Set, Tuple

from .errors import SystemSpecError

__all__ = ["INTEGER_RANGE", "KIND_NAMES", "typed_value", "check_value", "parse_assignment", "plant_parameter_names",
           "with_plant_copies", "apply_overrides"]


# ------------------------------------------------------------------------------ typed values
# The one check of a parameter value against its FMU variable's type (FMI 2.0: Real is a
# double, Integer a 32-bit int, Boolean true/false), for every way a value comes in: `--set`
# of `run`, `compare`, `stable-step` and `validate` (text), a sweep spec (TOML values), an SSP
# parameter binding (text). A value that does not fit is refused, never converted: 0.7 is no
# Integer (int() would make it 0), 0.5 and "yes" are no Boolean, true is no Real.
INTEGER_RANGE = (-2 ** 31, 2 ** 31 - 1)          # fmi2Integer is a C int
KIND_NAMES = {"real": "a Real", "integer": "an Integer", "boolean": "a Boolean"}
_BOOLEAN_TEXT = {"true": True, "false": False, "1": True, "0": False}


def _kind(kind: str) -> str:
    k = str(kind).lower()       # (FMI 3.0's Float64 and Int32 are FMI 2.0's Real and Integer)
    return {"enumeration": "integer", "float64": "real", "int32": "integer"}.get(k, k)


def _shown(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        text = value.strip()
        try:
            float(text)
            return text
        except ValueError:
            return repr(value)
    return repr(value)


def typed_value(value, kind: str):
    """`value` (text, or a bool/int/float as TOML gives it) as the FMU variable of `kind`
    ("Real"/"real", "Integer", "Enumeration", "Boolean") takes it: Real -> a finite float (not
    true/false); Integer -> an int that the value equals exactly (1, 1.0, "4", "1e3"; not 1.5,
    not true) within the 32-bit range; Boolean -> true/false/1/0 (text any case, a bool, the
    ints 0 and 1; not 0.5, not "yes").

    Parameters
    ----------
    value : str, bool, int or float
        The value as given (command-line text or a TOML value).
    kind : str
        The FMU variable's type: "Real"/"real", "Integer"/"integer", "Enumeration",
        "Boolean"/"boolean".

    Returns
    -------
    float, int or bool
        The value as the FMU takes it.

    Raises
    ------
    SystemSpecError
        A value the type does not take, saying why (the caller names the parameter).
    """
    k, shown = _kind(kind), _shown(value)
    if k not in KIND_NAMES:
        raise SystemSpecError(f"a {kind} parameter cannot be set")
    if k == "boolean":
        if isinstance(value, bool):
            return value
        if isinstance(value, int):
            if value in (0, 1):
                return bool(value)
        elif isinstance(value, str) and value.strip().lower() in _BOOLEAN_TEXT:
            return _BOOLEAN_TEXT[value.strip().lower()]
        raise SystemSpecError(f"{shown} is not true, false, 1 or 0")
    if isinstance(value, bool) or (isinstance(value, str) and value.strip().lower() in ("true", "false")):
        raise SystemSpecError(f"{shown} is not a number")
    if isinstance(value, str):
        text = value.strip()
        if k == "integer":
            try:
                value = int(text)
            except ValueError:
                pass
        if isinstance(value, str):
            try:
                value = float(text)
            except ValueError:
                raise SystemSpecError(f"{shown} is not a number") from None
    elif not isinstance(value, (int, float)):
        raise SystemSpecError(f"{shown} is not a number")
    if k == "integer":
        if isinstance(value, float):
            if not math.isfinite(value) or not value.is_integer():
                raise SystemSpecError(f"{shown} is not an integer")
            value = int(value)
        lo, hi = INTEGER_RANGE
        if not lo <= value <= hi:
            raise SystemSpecError(f"{shown} is beyond the 32-bit Integer range [{lo}, {hi}]")
        return int(value)
    try:
        x = float(value)
    except OverflowError:                # an int beyond the doubles
        raise SystemSpecError(f"{shown} is not finite") from None
    if not math.isfinite(x):
        raise SystemSpecError(f"{shown} is not finite")
    return x


def check_value(instance: str, variable: str, value, kind: str):
    """`typed_value`, its error naming the parameter: the one typed check of every override
    (`--set`, an SSP's bindings, `spacerobot validate --set`, a sweep's values, Session.set).

    Parameters
    ----------
    instance, variable : str
        Where the value goes (for the message).
    value : str, bool, int or float
        The value as given.
    kind : str
        The FMU variable's type (`typed_value`).

    Returns
    -------
    float, int or bool
        The typed value.

    Raises
    ------
    SystemSpecError
        'reference.profile is an Integer: 0.7 is not an integer'.
    """
    try:
        return typed_value(value, kind)
    except SystemSpecError as exc:
        name = KIND_NAMES.get(_kind(kind), f"a {kind}")
        raise SystemSpecError(f"{instance}.{variable} is {name}: {exc}") from None


# ------------------------------------------------------------------------------ overrides
def parse_assignment(text: str) -> Tuple[str, str, str]:
    """Split an override.

    Parameters
    ----------
    text : str
        'instance.variable=value'.

    Returns
    -------
    tuple of str
        (instance, variable, value text); the value is checked against the variable's type by
        `apply_overrides`.

    Raises
    ------
    SystemSpecError
        Text of another shape, naming it.
    """
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise SystemSpecError(f"override {text!r}: expected instance.variable=value")
    key, value = text.split("=", 1)
    inst, var = (s.strip() for s in key.split(".", 1))
    if not inst or not var:
        raise SystemSpecError(f"override {text!r}: expected instance.variable=value")
    return inst, var, value


def plant_parameter_names(modes=None) -> Set[str]:
    """The plant's physical parameters (plant/parameters.py `plant_table`): the names a
    controller that models the plant shares with it."""
    from plant import table1      # plant/ imports scipy (~1 s): not at every command's start
    from plant.parameters import plant_table
    return set(plant_table(table1.MODES if modes is None else modes).names)


def with_plant_copies(parameters: Mapping[str, Mapping[str, object]], names: Mapping[str, Iterable[str]],
                      plant: Optional[str]) -> Dict[str, Dict[str, object]]:
    """`parameters` with every plant value bound on `plant` copied to each component that has a
    parameter of that name (it models the plant) and binds none itself."""
    out = {k: dict(v) for k, v in parameters.items()}
    if plant is None:
        return out
    shared = plant_parameter_names()
    for var, value in parameters.get(plant, {}).items():
        if var not in shared:
            continue
        for inst, inst_names in names.items():
            if inst != plant and var in inst_names and var not in out.get(inst, {}):
                out.setdefault(inst, {})[var] = value
    return out


def apply_overrides(parameters: Mapping[str, Mapping[str, object]], assignments: Sequence[str],
                    kinds: Mapping[str, Mapping[str, str]], plant: Optional[str]) -> Dict[str, Dict[str, object]]:
    """`parameters` with the `instance.variable=value` assignments applied in order, each value
    typed by `check_value` against `kinds[instance][variable]` (the FMU variable's type: what is
    stored is what the FMU gets); a plant physical parameter set on `plant` is set on every
    component that models the plant too (module docstring).

    Parameters
    ----------
    parameters : mapping
        {instance: {variable: value}}, not changed.
    assignments : sequence
        'instance.variable=value' texts, or (instance, variable, value) triples whose value is
        typed already (a sweep's: `check_value` returns it as it is).
    kinds : mapping
        {instance: {variable: FMU type}}: the parameters that can be set.
    plant : str, optional
        The plant's instance (None: no plant values copied).

    Returns
    -------
    dict
        The new {instance: {variable: value}}.

    Raises
    ------
    SystemSpecError
        A malformed assignment, an unknown instance or variable, or a value of the wrong type,
        naming it.
    """
    out = {k: dict(v) for k, v in parameters.items()}
    shared = plant_parameter_names()
    for text in assignments:
        inst, var, raw = parse_assignment(text) if isinstance(text, str) else text
        if inst not in kinds:
            raise SystemSpecError(f"override {text!r}: no instance {inst!r} (instances: {', '.join(kinds)})")
        if var not in kinds[inst]:
            raise SystemSpecError(f"override {text!r}: {inst} has no parameter {var!r}")
        try:
            value = check_value(inst, var, raw, kinds[inst][var])
        except SystemSpecError as exc:
            raise SystemSpecError(f"override {text!r}: {exc}") from None
        targets = [inst]
        if inst == plant and var in shared:
            targets += [k for k, v in kinds.items() if k != plant and var in v]
        for k in targets:
            out.setdefault(k, {})[var] = value
    return out
