"""`spacerobot validate FMU` (registered by orchestrator/cli.py)."""
from __future__ import annotations

from .check import validate

__all__ = ["register", "cmd_validate"]


def cmd_validate(args):
    """`spacerobot validate`: the report on stdout; exit status 1 unless it passes."""
    report = validate(args.fmu, args.set, args.step, args.reference)
    if not report.passed:
        raise SystemExit(1)


def register(subparsers):
    """The `validate` command (orchestrator/cli.py)."""
    p = subparsers.add_parser("validate", help="run an FMU on its reference inputs, compare its outputs, model "
                                               "description and fmpy validate with the shipped reference")
    p.add_argument("fmu", help="an FMU file (ours, or one that went through another tool)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="set an FMU parameter (Real, Integer, Boolean true/false; repeatable)")
    p.add_argument("--step", type=float, help="communication step in s; must divide the reference's step "
                                              "(default: the reference's own, 1 ms); inputs held in between")
    p.add_argument("--reference", metavar="DIR", help="read <Model>_in.csv, _ref.csv, _ref_after_step.csv, "
                                                      "_interface.json, _reference.json from DIR instead of the "
                                                      "FMU's extra/validation/")
    p.set_defaults(func=cmd_validate)
