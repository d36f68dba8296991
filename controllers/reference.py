"""Desired trajectory q_d(t) of the base attitude and joints (Table 1: q_d is the terminal
configuration; the paper plots tracking of a set-point from q(0) != q_d)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Tuple

import numpy as np

from plant import table1
from plant.parameters import ParameterError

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
                raise ParameterError(f"{name}={v!r}: expected numbers") from exc
            if not all(math.isfinite(x) for x in v):
                raise ParameterError(f"{name}={v!r}: must be finite")
            object.__setattr__(self, name, v)
        if len(self.q_start) != len(self.q_desired):
            raise ParameterError(f"q_start={self.q_start!r}: expected {len(self.q_desired)} values")
        if self.profile not in PROFILES:
            raise ParameterError(f"profile={self.profile!r}: must be one of {PROFILES}")
        d = float(self.duration)
        if not (math.isfinite(d) and d > 0):
            raise ParameterError(f"duration={self.duration!r}: must be finite and > 0")
        object.__setattr__(self, "duration", d)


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
