"""FMU parameter tables: which FMU parameter sets which field of which model, as pure data.

Every FMU's parameters are one `ParameterTable` next to the model it configures
(plant/setup.py, controllers/dsc.py, controllers/lqr.py, controllers/dead_zone.py,
controllers/reference.py). An entry says: the FMU variable name, the model field (dotted for a
nested model, e.g. "plant.hub_inertia") and index (the element of a per-link or per-joint
tuple), unit, description, kind, the integer codes of a choice, and the default, read from the
model's own dataclass. From the table come:

- the FMU's registration (fmus/base.py `register_table`): names, units, descriptions, start
  values, in table order;
- the model's keyword arguments (`fields`), for `from_fmu_parameters` of each model, which the
  FMU's `_build`, the stability analysis and the monolithic reference all call;
- the FMU's name for a model's error (`fmu_message`): a `ParameterError` carries its field and
  index, and the table turns "lengths[0]=-1.0: must be > 0" into "l1=-1.0: must be > 0".
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, Iterable, Iterator, List, Mapping, Optional, Sequence, Tuple

__all__ = ["MODEL", "RUN_SETTING", "KERNEL_SWITCH", "ParameterError", "FmuParameter", "ParameterTable",
           "kernel_switch_row", "real", "check_finite", "positive", "per_entry"]

_MISSING = object()


class ParameterError(ValueError):
    """An invalid parameter value. `field` is the model field (dotted inside a nested model),
    `index` the element of a tuple field (or None), `value` the offending value and `reason`
    why; str() reads "field[index]=value: reason"."""

    def __init__(self, field: str, value=_MISSING, reason: str = "", index: Optional[int] = None,
                 text: Optional[str] = None):
        self.field, self.value, self.reason, self.index = field, value, reason, index
        super().__init__(text if text is not None else self._format(field))

    def _format(self, name: str) -> str:
        key = name if self.index is None else f"{name}[{self.index}]"
        return f"{key}: {self.reason}" if self.value is _MISSING else f"{key}={self.value!r}: {self.reason}"

    def named(self, name: str) -> str:
        """The message with the field replaced by `name` (an FMU parameter)."""
        return f"{name}: {self.reason}" if self.value is _MISSING else f"{name}={self.value!r}: {self.reason}"

    def within(self, prefix: str) -> "ParameterError":
        """The same error for the field seen from the model that nests this one."""
        err = ParameterError(f"{prefix}.{self.field}", self.value, self.reason, self.index,
                             text=str(self))
        return err


# The role of a row. A model parameter sets a field of the model; a run setting selects how the
# FMU computes (the compiled kernel or the numpy path: `compiled_kernels`) and sets no field.
MODEL = "model"
RUN_SETTING = "run setting"
KERNEL_SWITCH = "compiled_kernels"     # the one run setting: true computes with the compiled kernel


@dataclass(frozen=True)
class FmuParameter:
    """One FMU parameter: the FMU variable `name`, the model `field` (dotted for a nested model)
    and `index` it sets, its `unit`, `description`, `default`, `kind` ("real", "integer",
    "boolean"), the values of a choice (`choices`, indexed by the integer code) and its `role`
    (MODEL, or RUN_SETTING for a row that sets no model field)."""

    name: str                          # the FMU variable
    field: str                         # the model field (dotted for a nested model)
    index: Optional[int]               # the element of a tuple field, or None
    unit: str
    description: str
    default: object                    # the model's default (a choice: the field value, not the code)
    kind: str = "real"                 # "real", "integer" or "boolean"
    choices: Optional[Tuple[str, ...]] = None   # integer code -> field value
    role: str = MODEL                  # MODEL or RUN_SETTING

    @property
    def start(self):
        """The FMU start value: the default as the FMU spells it (a choice: its code)."""
        if self.choices is not None:
            return self.choices.index(self.default)
        return {"real": float, "integer": int, "boolean": bool}[self.kind](self.default)


class ParameterTable:
    """An ordered table of FmuParameter entries (see the module docstring).

    Parameters
    ----------
    entries : iterable of FmuParameter
        The rows, in registration order.

    Raises
    ------
    ValueError
        An FMU name that appears twice.
    """

    def __init__(self, entries: Iterable[FmuParameter]):
        self.entries: List[FmuParameter] = list(entries)
        self.by_name: Dict[str, FmuParameter] = {}
        for e in self.entries:
            if e.name in self.by_name:
                raise ValueError(f"FMU parameter {e.name!r} appears twice")
            self.by_name[e.name] = e
        self._by_field = {(e.field, e.index): e for e in self.entries}

    def __iter__(self) -> Iterator[FmuParameter]:
        return iter(self.entries)

    def __add__(self, other: "ParameterTable") -> "ParameterTable":
        return ParameterTable(self.entries + other.entries)

    @property
    def names(self) -> List[str]:
        """The FMU names, in table order."""
        return [e.name for e in self.entries]

    def model_rows(self) -> "ParameterTable":
        """The rows that set model fields (the run settings left out)."""
        return ParameterTable(e for e in self.entries if e.role == MODEL)

    @property
    def run_settings(self) -> List[str]:
        """The names of the run settings (rows that set no model field)."""
        return [e.name for e in self.entries if e.role == RUN_SETTING]

    def defaults(self) -> Dict[str, object]:
        """{FMU name: start value}."""
        return {e.name: e.start for e in self.entries}

    def complete(self, values: Mapping[str, object]) -> Dict[str, object]:
        """The defaults updated by `values`.

        Parameters
        ----------
        values : mapping
            {FMU name: value}.

        Returns
        -------
        dict
            {FMU name: value} for every row.

        Raises
        ------
        KeyError
            An unknown name, naming it and the table's names.
        """
        unknown = [k for k in values if k not in self.by_name]
        if unknown:
            raise KeyError(f"no such parameter {unknown[0]!r} (parameters: {', '.join(self.names)})")
        out = self.defaults()
        out.update(values)
        return out

    def fields(self, values: Mapping[str, object]) -> Dict[str, object]:
        """The model's keyword arguments from FMU values (missing ones at their defaults):
        tuple fields assembled by index, choices decoded, dotted fields nested into dicts; the
        run settings set no field and are left out.

        Parameters
        ----------
        values : mapping
            {FMU name: value}; a name missing takes its default.

        Returns
        -------
        dict
            {field: value}, a nested model's fields as a dict under its name.

        Raises
        ------
        KeyError
            An unknown FMU name (named).
        ParameterError
            A choice code out of range (naming the FMU parameter).
        """
        values = self.complete(values)
        flat: Dict[str, object] = {}
        for e in self.entries:
            if e.role != MODEL:
                continue
            v = values[e.name]
            if e.choices is not None:
                code = v
                if isinstance(code, bool) or not float(code).is_integer() or not 0 <= int(code) < len(e.choices):
                    options = " or ".join(f"{i} ({c})" for i, c in enumerate(e.choices))
                    raise ParameterError(e.field, code, f"must be {options}", text=f"{e.name}={code!r}: must be {options}")
                v = e.choices[int(code)]
            elif e.kind == "integer" and not isinstance(v, bool) and isinstance(v, float) and v.is_integer():
                v = int(v)
            elif e.kind == "boolean":
                v = bool(v)
            if e.index is None:
                flat[e.field] = v
            else:
                flat.setdefault(e.field, {})[e.index] = v
        out: Dict[str, object] = {}
        for key, v in flat.items():
            if isinstance(v, dict):
                v = tuple(v[i] for i in sorted(v))
            target = out
            *parents, leaf = key.split(".")
            for p in parents:
                target = target.setdefault(p, {})
            target[leaf] = v
        return out

    def fmu_message(self, error: Exception) -> str:
        """The error in the FMU's terms.

        Parameters
        ----------
        error : Exception
            Typically a model's ParameterError.

        Returns
        -------
        str
            Its message, a ParameterError's field and index replaced by the FMU parameter they
            belong to when the table has one ("lengths[0]=-1.0: must be > 0" -> "l1=-1.0: must
            be > 0").
        """
        if isinstance(error, ParameterError):
            e = self._by_field.get((error.field, error.index))
            if e is None and error.index is None:      # a tuple field set from one scalar
                matches = [x for x in self.entries if x.field == error.field]
                e = matches[0] if len(matches) == 1 else None
            if e is not None:
                return error.named(e.name)
        return str(error)


def kernel_switch_row(description: str, carried: bool) -> FmuParameter:
    """The run setting `compiled_kernels` (KERNEL_SWITCH) of an FMU with a compiled kernel.

    Parameters
    ----------
    description : str
        What the kernel computes, in the FMU's words.
    carried : bool
        The start value: whether the FMU carries a kernel for this platform.

    Returns
    -------
    FmuParameter
        A boolean row with role RUN_SETTING.
    """
    return FmuParameter(KERNEL_SWITCH, KERNEL_SWITCH, None, "1", description, carried, kind="boolean",
                        role=RUN_SETTING)


def real(name, field, index, unit, description, default) -> FmuParameter:
    return FmuParameter(name, field, index, unit, description, default)


def check_finite(name: str, value) -> None:
    """Refuse a value that is not finite.

    Parameters
    ----------
    name : str
        The model field (for the error).
    value : float or tuple of float
        The value.

    Raises
    ------
    ParameterError
        A number of `value` that is not finite (its index for a tuple).
    """
    for i, v in enumerate(value if isinstance(value, tuple) else (value,)):
        if not math.isfinite(v):
            raise ParameterError(name, value if not isinstance(value, tuple) else v, "must be finite",
                                 index=i if isinstance(value, tuple) else None)


def positive(name: str, value, index: Optional[int] = None) -> float:
    """The value as a finite number > 0.

    Parameters
    ----------
    name : str
        The model field (for the error).
    value : object
        The value.
    index : int, optional
        Its element of a tuple field.

    Returns
    -------
    float
        float(value).

    Raises
    ------
    ParameterError
        Not a number, not finite or not > 0.
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, value, "expected a number", index=index) from None
    if not (math.isfinite(v) and v > 0):
        raise ParameterError(name, value, "must be finite and > 0", index=index)
    return v


def per_entry(prefix: str, count: int, start: int = 1) -> Sequence[str]:
    """FMU names of a per-link or per-joint field: prefix1 .. prefixN."""
    return [f"{prefix}{i}" for i in range(start, start + count)]
