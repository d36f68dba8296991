"""Desired trajectory q_d(t) of the base attitude and joints (Table 1: q_d is the terminal
configuration; the paper plots tracking of a set-point from q(0) != q_d)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Tuple

import numpy as np

from plant import table1
from plant.fmu_parameters import FmuParameter, ParameterError, ParameterTable

from . import chosen_values as cv

PROFILES = ("constant", "quintic")


@dataclass(frozen=True)
class ReferenceParameters:
    """profile "constant": q_d(t) = q_desired; "quintic": q_start -> q_desired over `duration`
    seconds with zero velocity and acceleration at both ends, then constant."""

    q_desired: Tuple[float, ...] = table1.Q_DESIRED
    profile: str = cv.REFERENCE_PROFILE
    q_start: Tuple[float, ...] = table1.Q_INITIAL
    duration: float = cv.REFERENCE_DURATION

    def __post_init__(self):
        for name in ("q_desired", "q_start"):
            v = getattr(self, name)
            try:
                v = tuple(float(x) for x in v)
            except (TypeError, ValueError) as exc:
                raise ParameterError(name, v, "expected numbers") from exc
            for i, x in enumerate(v):
                if not math.isfinite(x):
                    raise ParameterError(name, x, "must be finite", index=i)
            object.__setattr__(self, name, v)
        if len(self.q_start) != len(self.q_desired):
            raise ParameterError("q_start", self.q_start, f"expected {len(self.q_desired)} values")
        if self.profile not in PROFILES:
            raise ParameterError("profile", self.profile, f"must be one of {PROFILES}")
        try:
            d = float(self.duration)
        except (TypeError, ValueError):
            raise ParameterError("duration", self.duration, "expected a number") from None
        if not (math.isfinite(d) and d > 0):
            raise ParameterError("duration", self.duration, "must be finite and > 0")
        object.__setattr__(self, "duration", d)

    @classmethod
    def from_fmu_parameters(cls, fields: dict) -> "ReferenceParameters":
        """From `reference_table(n1).fields(values)`."""
        return cls(**fields)


def reference_table(n1: int) -> ParameterTable:
    """The Reference FMU's parameters: q_desired_i (Table 1 q_d), q_start_i (Table 1 q(0)), the
    profile (an integer code) and the quintic's duration (controllers/chosen_values.py)."""
    d = ReferenceParameters()
    rows = [FmuParameter(f"q_desired{i}", "q_desired", i, "rad", f"Desired final q{i} (Table 1 q_d)", d.q_desired[i])
            for i in range(n1)]
    rows += [FmuParameter(f"q_start{i}", "q_start", i, "rad", f"Start of the quintic profile for q{i}", d.q_start[i])
             for i in range(n1)]
    rows += [FmuParameter("profile", "profile", None, "1",
                          "Reference profile: 0 constant set-point q_d, 1 quintic from q_start to q_d", d.profile,
                          kind="integer", choices=PROFILES),
             FmuParameter("duration", "duration", None, "s", "Duration of the quintic profile", d.duration)]
    return ParameterTable(rows)


class Reference:
    def __init__(self, params: ReferenceParameters | None = None):
        self.params = p = ReferenceParameters() if params is None else params
        self._qd = np.array(p.q_desired)
        self._q0 = np.array(p.q_start)
        self._zero = np.zeros_like(self._qd)

    def at(self, t: float):
        """(q_d, q_d', q_d'') at time t (new arrays)."""
        p = self.params
        if p.profile == "constant":
            return self._qd.copy(), self._zero.copy(), self._zero.copy()
        T = p.duration
        s = min(max(t / T, 0.0), 1.0)
        d = self._qd - self._q0
        pos = 10 * s**3 - 15 * s**4 + 6 * s**5
        vel = (30 * s**2 - 60 * s**3 + 30 * s**4) / T
        acc = (60 * s - 180 * s**2 + 120 * s**3) / T**2
        return self._q0 + d * pos, d * vel, d * acc
