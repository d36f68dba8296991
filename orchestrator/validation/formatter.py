"""The printed report of a `check` (what `spacerobot validate` prints), line by line."""
from __future__ import annotations

import textwrap
from typing import TYPE_CHECKING, List

from fmus.registry import run_settings

if TYPE_CHECKING:                  # for the annotation only: check.py imports this module
    from .check import Report

__all__ = ["report_lines"]


def _wrap(text: str) -> str:
    return textwrap.fill(text, width=100, initial_indent="  ", subsequent_indent="    ")


def report_lines(r: Report) -> List[str]:
    """The report: the FMU and its reference, fmpy validate, the interface, the reference files,
    every output against the reference, the after-step outputs, the FMU's warnings, the verdict."""
    ref, tol = r.ref, r.tolerance
    lines = [f"{r.model}: {r.path}",
             f"reference: {r.origin}, {len(ref.inputs.time)} points every {ref.step:g} s "
             f"(git {ref.made.get('code', {}).get('git', '?')}, default parameters)"]
    if r.parameters:
        lines.append("parameters set: " + ", ".join(f"{k}={v}" for k, v in r.parameters.items())
                     + ("" if set(r.parameters) <= run_settings() else
                        "  (the reference is for the defaults: a changed value is expected to fail)"))
    if r.substeps > 1:
        lines.append(f"communication step {ref.step / r.substeps:g} s: {r.substeps} steps per reference step, "
                     f"the inputs held over them")
    lines.append("fmpy validate: " + ("clean" if not r.fmpy_problems else f"{len(r.fmpy_problems)} problem(s)"))
    lines += [f"  {p}" for p in r.fmpy_problems]
    lines.append("model description: " + (
        f"as shipped ({len(ref.interface['variables'])} variables: names, value references, types, causalities, "
        "variabilities, units, parameter starts, output dependencies)" if not r.mismatches
        else f"{len(r.mismatches)} difference(s) from the shipped interface"))
    lines += [f"  {p}" for p in r.mismatches]
    lines.append("reference files: " + ("every output in each" if not r.gaps else f"{len(r.gaps)} problem(s)"))
    lines += [f"  {g}" for g in r.gaps]
    if r.checks:
        lines.append(f"outputs at t_k after setting the inputs of t_k, each within {tol.relative:g} * max|y_ref| + "
                     f"{tol.absolute:g} ({tol.tag}):")
        lines.append(_wrap(f"why: {tol.reason}"))
        width = max(len(c.name) for c in r.checks)
        for c in r.checks:
            where = f"at t={c.at:<8.6g}" if c.worst > 0 else " " * 13
            verdict = "pass" if c.passed else f"FAIL ({c.worst / c.bound:.2g} x tolerance)"
            lines.append(f"  {c.name:<{width}}  worst {c.worst:<9.3g} {where}  tolerance {c.bound:<9.3g} "
                         f"{'(absolute floor)' if c.floor else f'({tol.tag})':<19}  {verdict}")
    if r.after:
        bad = [c.name for c in r.after if not c.passed]
        lines.append(f"outputs right after each doStep ({ref.model}_ref_after_step.csv, what fmpy.simulate_fmu, "
                     f"libcosim and Ecos record): " + (f"all {len(r.after)} within tolerance, worst "
                                                       f"{max(c.worst / c.bound for c in r.after):.2g} of it"
                                                       if not bad else f"FAIL: {', '.join(bad)}"))
    if r.warnings:
        lines.append("the FMU logged (warnings do not change the verdict):")
        lines += [_wrap(w) for w in r.warnings]
    if r.failure:
        lines.append(r.failure)
    if r.reasons:
        lines.append(f"FAIL: {r.model}: " + "; ".join(r.reasons))
    else:
        lines.append(f"PASS: {r.model}: all {len(r.checks)} outputs within tolerance, model description as "
                     f"shipped, fmpy validate clean")
    return lines
