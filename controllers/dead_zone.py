"""Joint-torque dead zone (Eqs. 19-22) and the actuator that applies it.

Eq. 21, per joint i (the base channel has no dead zone, Eq. 19):
    D(tau_i) = m_ri (tau_i - b_ri)   for tau_i >= b_ri
             = 0                     for b_li < tau_i < b_ri
             = m_li (tau_i - b_li)   for tau_i <= b_li,        b_li < 0 < b_ri, m_li, m_ri > 0.
Eq. 22: D_delta = tau_r - D(tau_r).

Two arrangements (docs/conventions.md):
- "slow_command" (Eqs. 13 and 19 as written): tau = [tau_c0; D(tau_c_r)] + tau_f;
- "joint_command" (a physical actuator):      tau = [tau_c0 + tau_f0; D(tau_c_r + tau_f_r)].
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Tuple

import numpy as np

from plant.fmu_parameters import FmuParameter, ParameterError, ParameterTable

ARRANGEMENTS = ("slow_command", "joint_command")


def _tuple(name, value, n=None):
    if isinstance(value, (int, float, np.floating, np.integer)):
        value = (float(value),) * (1 if n is None else n)
    try:
        value = tuple(float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise ParameterError(name, value, "expected numbers") from exc
    for i, v in enumerate(value):
        if not math.isfinite(v):
            raise ParameterError(name, v, "must be finite", index=i)
    return value


@dataclass(frozen=True)
class DeadZoneParameters:
    """Dead-zone widths and slopes per joint (n entries; the base channel has none).

    Defaults: controllers/chosen_values.py (the paper gives no numbers). A scalar given for a
    field is broadcast over `n_joints` joints.
    """

    b_l: Tuple[float, ...] = None
    b_r: Tuple[float, ...] = None
    m_l: Tuple[float, ...] = None
    m_r: Tuple[float, ...] = None
    arrangement: str = None
    n_joints: int = None

    def __post_init__(self):
        from . import chosen_values as cv
        set_ = lambda k, v: object.__setattr__(self, k, v)
        defaults = {"b_l": cv.DEAD_ZONE_B_L, "b_r": cv.DEAD_ZONE_B_R,
                    "m_l": cv.DEAD_ZONE_M_L, "m_r": cv.DEAD_ZONE_M_R}
        n = self.n_joints
        if n is None:
            for name in defaults:
                v = getattr(self, name)
                if v is not None and not isinstance(v, (int, float)):
                    n = len(tuple(v))
                    break
            else:
                n = len(cv.DEAD_ZONE_B_L)
        if isinstance(n, bool) or not float(n).is_integer() or n < 1:
            raise ParameterError("n_joints", n, "must be an integer >= 1")
        n = int(n)
        set_("n_joints", n)
        for name, default in defaults.items():
            v = getattr(self, name)
            v = default if v is None else v
            if not isinstance(v, (int, float)) and len(tuple(v)) != n:
                raise ParameterError(name, v, f"expected {n} values (one per joint)")
            set_(name, _tuple(name, v, n))
        arr = cv.DEAD_ZONE_ARRANGEMENT if self.arrangement is None else self.arrangement
        if arr not in ARRANGEMENTS:
            raise ParameterError("arrangement", arr, f"must be one of {ARRANGEMENTS}")
        set_("arrangement", arr)
        for i, v in enumerate(self.b_l):
            if not v < 0:
                raise ParameterError("b_l", v, "must be < 0 (left width, Eq. 21)", index=i)
        for i, v in enumerate(self.b_r):
            if not v > 0:
                raise ParameterError("b_r", v, "must be > 0 (right width, Eq. 21)", index=i)
        for name in ("m_l", "m_r"):
            for i, v in enumerate(getattr(self, name)):
                if not v > 0:
                    raise ParameterError(name, v, "must be > 0 (slope, Eq. 21)", index=i)
        # numpy copies for the hot path
        set_("_bl", np.array(self.b_l))
        set_("_br", np.array(self.b_r))
        set_("_ml", np.array(self.m_l))
        set_("_mr", np.array(self.m_r))

    @classmethod
    def from_fmu_parameters(cls, fields: dict, n_joints: int) -> "DeadZoneParameters":
        """From `dead_zone_table(n_joints).fields(values)`."""
        return cls(n_joints=n_joints, **fields)


def dead_zone_table(n_joints: int) -> ParameterTable:
    """The DeadZoneActuator FMU's parameters: per joint j the widths b_lj, b_rj and slopes
    m_lj, m_rj (controllers/chosen_values.py defaults) and the arrangement (an integer code)."""
    d = DeadZoneParameters(n_joints=n_joints)
    rows = []
    for j in range(1, n_joints + 1):
        k = j - 1
        rows += [FmuParameter(f"b_l{j}", "b_l", k, "N.m", f"Left width of joint {j}'s dead zone (< 0)", d.b_l[k]),
                 FmuParameter(f"b_r{j}", "b_r", k, "N.m", f"Right width of joint {j}'s dead zone (> 0)", d.b_r[k]),
                 FmuParameter(f"m_l{j}", "m_l", k, "1", f"Left slope of joint {j}'s dead zone (> 0)", d.m_l[k]),
                 FmuParameter(f"m_r{j}", "m_r", k, "1", f"Right slope of joint {j}'s dead zone (> 0)", d.m_r[k])]
    rows.append(FmuParameter("arrangement", "arrangement", None, "1",
                             "Dead zone on 0: the slow command only (Eqs. 13, 19); 1: the whole joint command",
                             d.arrangement, kind="integer", choices=ARRANGEMENTS))
    return ParameterTable(rows)


def dead_zone(tau_r, p: DeadZoneParameters) -> np.ndarray:
    """D(tau_r) of Eq. 21, vectorized over the n joints (tau_r has length n)."""
    t = np.asarray(tau_r, dtype=float)
    out = np.where(t >= p._br, p._mr * (t - p._br), 0.0)
    return np.where(t <= p._bl, p._ml * (t - p._bl), out)


def dead_zone_difference(tau_r, p: DeadZoneParameters) -> np.ndarray:
    """D_delta = tau_r - D(tau_r) (Eq. 22)."""
    t = np.asarray(tau_r, dtype=float)
    return t - dead_zone(t, p)


def actuator_output(tau_c, tau_f, p: DeadZoneParameters, D=None) -> np.ndarray:
    """Torque applied to the plant (length n+1) from the slow command tau_c (Eq. 34) and the
    fast command tau_f (Eq. 57).

    "slow_command":  tau = [tau_c0; D(tau_c_r)] + tau_f    (Eqs. 13, 19)
    "joint_command": tau = [tau_c0 + tau_f0; D(tau_c_r + tau_f_r)]

    D is the joint map, Eq. 21's dead zone by default; the stability analysis passes its slope
    (orchestrator/stability.py) to study the loop outside the dead band.
    """
    D = (lambda t: dead_zone(t, p)) if D is None else D
    tau_c = np.asarray(tau_c, dtype=float)
    tau_f = np.asarray(tau_f, dtype=float)
    out = np.empty(tau_c.shape[0])
    if p.arrangement == "slow_command":
        out[0] = tau_c[0]
        out[1:] = D(tau_c[1:])
        out += tau_f
    else:
        s = tau_c + tau_f
        out[0] = s[0]
        out[1:] = D(s[1:])
    return out
