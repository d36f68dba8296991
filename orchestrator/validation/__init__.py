"""Component validation kit: reference results inside every FMU, and `spacerobot validate`
(docs/validation.md: the files under `extra/validation/`, the inputs of each FMU, the
tolerances and why a pointwise comparison rather than `fmpy.util.validate_result`).

The expected outputs come from the FMU itself at its default parameters on its numpy reference
path (`compiled_kernels` false), driven by `run_fmu`, which is also what `validate` runs.

One job per module: `tolerances`, `interface` (what is compared of a model description),
`signals` (the inputs), `run` (one FMU driven on them), `references` (the files, with
`readme_template.md`), `attach` (at build time), `check` (compare: a `Report`), `formatter` (its
printed lines), `cli` (`spacerobot validate`).
"""
from __future__ import annotations

from ..fmu import read_fmu
from .attach import attach, attach_references
from .check import OutputCheck, Report, check, compare_outputs, parse_parameters, reference_gaps, substeps_for, validate
from .cli import register
from .formatter import report_lines
from .interface import compare_interface, interface
from .references import FOLDER, Reference, load_reference, make_reference, readme
from .run import Run, RunFailed, run_fmu
from .signals import (CLOSED_LOOP_SCENARIO, CLOSED_LOOP_STEPS, MODELS, PLANT_PULSES, PLANT_STEPS, STEP,
                      dead_zone_sweep, grid, in_fmu_order, plan, plant_inputs, record_closed_loop, regions)
from .tolerances import PLANT_OTHER_STEP, ROUND_OFF, Tolerance, tolerance_for

__all__ = ["read_fmu", "attach", "attach_references", "OutputCheck", "Report", "check", "compare_outputs",
           "parse_parameters", "reference_gaps", "substeps_for", "validate", "register", "report_lines",
           "compare_interface", "interface", "FOLDER", "Reference", "load_reference",
           "make_reference", "readme", "Run", "RunFailed", "run_fmu", "CLOSED_LOOP_SCENARIO", "CLOSED_LOOP_STEPS",
           "MODELS", "PLANT_PULSES", "PLANT_STEPS", "STEP", "dead_zone_sweep", "grid", "in_fmu_order", "plan",
           "plant_inputs", "record_closed_loop", "regions", "PLANT_OTHER_STEP", "ROUND_OFF", "Tolerance",
           "tolerance_for"]
