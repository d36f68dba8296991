"""Component validation kit: reference results inside every FMU, and `spacerobot validate`.

What the build puts into each FMU, under `extra/validation/` (FMI 2.0 allows an `extra/`
folder; every entry the FMU had stays byte-identical and in order, the files are appended):

    <Model>_in.csv          inputs: `time` first, then the FMU's inputs (FMU-description order),
                            one row per communication point t_k = k h (h = 1 ms)
    <Model>_ref.csv         expected outputs: `time`, then every output, read at t_k after the
                            inputs of row k were set and before doStep(t_k, h)
    <Model>_ref_after_step.csv  (direct-feedthrough FMUs) the outputs read right after
                            doStep(t_k-1, h), labelled t_k: what a host that reads outputs only
                            after doStep (fmpy.simulate_fmu, libcosim, Ecos) records
    <Model>_interface.json  the model description's interface as built (variables, value
                            references, types, causalities, variabilities, units, parameter
                            start values, output dependencies)
    <Model>_reference.json  how the files were made (signal, scenario, step, parameters, code
                            version) and the tolerances `validate` applies, with their reasons
    README.md               the same in words

Values are written with `repr` (the shortest text that reads back as the same double).

The inputs:
- SpaceRobotPlant: rectangular torque pulses (`PLANT_PULSES`) from Table 1's q(0) at rest;
- SlowController, FastController: the input history they see in a closed-loop co-simulation of
  `CLOSED_LOOP_SCENARIO` (our master, Gauss-Seidel, 1 ms): the initial transient with
  commands of +-60 N m, the dead band and both linear regions of the actuator;
- DeadZoneActuator: the same closed-loop history of tau_c, tau_f, then a designed sweep
  through every region of Eq. 21 at the default widths: deep left, the boundaries exactly
  (reached both as tau_c alone and as tau_c + tau_f), one ulp on either side of them, inside
  the band, right (`dead_zone_sweep`); Eq. 21 has no saturation, beyond the widths it is linear;
- Reference: no inputs (the file holds the time grid only).

The expected outputs come from the FMU itself at its default parameters on its numpy
reference path (`compiled_kernels` false), driven by `run_fmu`, which is also what
`validate` runs (orchestrator/validation/run.py says why not `fmpy.simulate_fmu`).

Why not `fmpy.util.validate_result`: its band is 10 % of each signal's range wide and tolerates
time shifts of +-1 % of the span, made for comparing different solvers. It passes a
SlowController with c1 = 10.5 instead of 10 and a dead zone 10 % wider (0 outliers, measured).
Here the FMU under test and the reference compute the same equations on the same inputs and
time grid, so the comparison is pointwise, with the tolerances of `tolerance_for`.

The package, one job per module: `tolerances`, `interface` (what is compared of a model
description), `signals` (the inputs), `run` (one FMU driven on them), `references` (the files,
with `readme_template.md`), `attach` (at build time), `check` (compare: a `Report`), `formatter`
(its printed lines), `cli` (`spacerobot validate`).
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
