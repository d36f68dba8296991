"""The tolerances `validate` applies, with their reasons (recorded in every reference)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Tolerance", "ROUND_OFF", "PLANT_OTHER_STEP", "tolerance_for"]


@dataclass(frozen=True)
class Tolerance:
    """|y - y_ref| <= relative * max|y_ref| + absolute, per output (absolute in its unit)."""

    relative: float
    absolute: float
    tag: str
    reason: str

    def bound(self, reference: np.ndarray) -> float:
        return self.relative * float(np.max(np.abs(reference), initial=0.0)) + self.absolute

    def as_dict(self) -> dict:
        return {"relative": self.relative, "absolute": self.absolute, "reason": self.reason}


ROUND_OFF = Tolerance(1e-9, 1e-12, "round-off", (
    "the FMU under test computes the reference's equations on the same inputs, driven open loop "
    "(no feedback amplifies a difference), so only round-off separates them. Measured, compiled "
    "kernels against the numpy path: 1.6e-13 of max|ref| (plant, angular_momentum after 300 "
    "steps), 7e-16 (SlowController), 5e-16 (FastController), 0 (DeadZoneActuator, Reference); "
    "the SlowController at steps down to 1 ms / 100: 7.5e-13. 1e-9 leaves a factor > 1000 for "
    "another compiler, libm or BLAS, and is 7 orders of magnitude below what a changed parameter "
    "does (c1 = 12 instead of 10: 0.2 of max|tau_c|; b_r1 = 5.5 instead of 5: 1.3e-2 of max|tau1|). "
    "The absolute 1e-12 is the floor for outputs that are ~0 in the reference"))
PLANT_OTHER_STEP = Tolerance(2e-6, 1e-12, "integration error", (
    "the plant's RK4 substep follows from the communication step (h / ceil(h / h_max)), so at a "
    "step other than the reference's its outputs differ by the integration error of both runs: "
    "measured up to 3.1e-7 of max|ref| (dxi2_2, the top mode's rate) for steps 1 ms / m, "
    "m = 4 .. 100 (round-off only when the substep stays the same: m = 2, 3, 6, 9, 18); each run's "
    "error is at most about the reference's own (3.1e-7: its substep is within 1 % of h_max), so "
    "2e-6 leaves a factor 3 over their sum"))


def tolerance_for(model: str, same_step: bool) -> Tolerance:
    """The tolerance `validate` applies to `model`'s outputs. Only the plant's numbers depend on
    the step: the SlowController's update is exact for held inputs, the other FMUs are static
    (the FastController with its default reschedule_interval 0) or functions of time."""
    return PLANT_OTHER_STEP if model == "SpaceRobotPlant" and not same_step else ROUND_OFF
