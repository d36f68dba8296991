"""fmus/native/controller_checks.c (the SlowController and FastController FMUs' parameter
checks in C) against docs/robustness.md's messages (tests/test_robustness.py INVALID_ROWS: the
strings the pythonfmu FMUs are held to; every row of both controllers, their plant rows, every
Real parameter NaN and +-inf) and against the Python models for cases beyond the rows (several
failures at once: the first in the FMU's order; the magnitude limits on the plant copy).
Tolerance: none, the messages are compared as strings."""
import math

import pytest

from controllers.dsc import SlowControllerParameters, slow_table
from controllers.lqr import FastControllerParameters, fast_table
from plant.fmu_parameters import ParameterError

from . import native_loader as nl
from .test_robustness import _PLANT_ROWS, INVALID_ROWS, _expand

try:
    nl.library()
except Exception as exc:
    pytest.skip(f"native sources not compiled here: {exc}", allow_module_level=True)

MODES = (2, 2)
MODELS = {"SlowController": (slow_table, SlowControllerParameters, nl.slow_check),
          "FastController": (fast_table, FastControllerParameters, nl.fast_check)}


def _native(model, values: dict) -> str:
    table_of, _, check = MODELS[model]
    table = table_of(MODES)
    full = table.complete(values)
    own = {e.name: full[e.name] for e in table if not e.field.startswith("plant.")}
    # the plant copy: the table's plant fields; a choice code out of range must not stop this
    # (only `design` is a choice, and it is not a plant field)
    plant_fields = {}
    for e in table:
        if e.field.startswith("plant."):
            leaf = e.field.split(".", 1)[1]
            if e.index is None:
                plant_fields[leaf] = full[e.name]
            else:
                plant_fields.setdefault(leaf, {})[e.index] = full[e.name]
    plant_fields = {k: tuple(v[i] for i in sorted(v)) if isinstance(v, dict) else v for k, v in plant_fields.items()}
    code, msg = check(MODES, own, plant_fields)
    assert code == (1 if msg else 0)
    return msg


def _python(model, values: dict) -> str:
    """The FMU's refusal from the Python models alone: the Real parameters finite in table order
    (fmus/base.py), then the table's fields and the model's parameters (fmus/*_fmu.py _build)."""
    table_of, params_cls, _ = MODELS[model]
    table = table_of(MODES)
    full = table.complete(values)
    for e in table:
        if e.kind == "real" and not math.isfinite(full[e.name]):
            return f"{e.name}={full[e.name]!r}: must be finite"
    try:
        params_cls.from_fmu_parameters(table.fields(full), MODES)
    except ParameterError as exc:
        return table.fmu_message(exc)
    return ""


def _cases(model):
    """tests/test_robustness.py invalid_cases for `model`, without FMUs: the table's names."""
    table = MODELS[model][0](MODES)
    names = table.names
    cases = [(p, v, msg.format(p=p, v=v)) for row, values, msg in INVALID_ROWS[model]
             for p in _expand(row, names) for v in values]
    cases += [(p, values[-1], msg.format(p=p, v=values[-1])) for row, values, msg in _PLANT_ROWS
              for p in _expand(row, names)]
    real = [e.name for e in table if e.kind == "real"]
    for k, p in enumerate(real):
        for v in (math.nan, (math.inf, -math.inf)[k % 2]):
            cases.append((p, v, f"{p}={v!r}: must be finite"))
    return cases


@pytest.mark.parametrize("model", list(MODELS))
def test_every_invalid_row_gives_the_documented_message(model):
    cases = _cases(model)
    assert len(cases) > 40
    bad = [(p, v, want, got) for p, v, want in cases if (got := _native(model, {p: v})) != want]
    assert not bad, bad[:5]
    bad = [(p, v, want, got) for p, v, want in cases if (got := _python(model, {p: v})) != want]
    assert not bad, bad[:5]        # (the reference below is the FMUs' order: it gives the rows' messages)


EXTRA = {
    "SlowController": [{}, {"c2": 0.0, "l1": -1.0}, {"n_rules": 0, "beta2": 0.0}, {"beta2": -1.0, "fuzzy_width": 0.0},
                       {"fuzzy_width": -0.5}, {"n_rules": -3, "nominal_inertia_factor": 0.0},
                       {"l2": 1e13}, {"rho1": 1e-13, "c1": 0.0}, {"hub_inertia1": math.nan, "l0": math.inf},
                       {"fuzzy_centre_min": 5.0, "fuzzy_centre_max": -5.0}, {"n_rules": 1}],
    "FastController": [{}, {"design": 7, "l1": -1.0}, {"Q": -1.0, "R": 0.0}, {"R": 1e-13}, {"R": 2e-12},
                       {"Q": -1e-13}, {"Q": -2e-12}, {"Q": -3e15, "R": -1e20}, {"R": 1e-300}, {"sample_period": 0.0,
                       "reschedule_interval": -1.0}, {"reschedule_interval": -0.0}, {"EI2": 1e13, "Q": -1.0},
                       {"q_design1": math.inf, "Q": math.nan}, {"k_chi": 1e-13}, {"design": 1, "sample_period": 1e-5}],
}


@pytest.mark.parametrize("model,values", [(m, v) for m in EXTRA for v in EXTRA[m]],
                         ids=lambda x: x if isinstance(x, str) else ",".join(f"{k}={v}" for k, v in x.items()) or "defaults")
def test_other_refusals_match_the_models(model, values):
    assert _native(model, values) == _python(model, values)
