"""FMU `Reference`: the desired trajectory q_d(t), q_d'(t), q_d''(t) (controllers/reference.py).

No inputs. Outputs are functions of time, valid at the FMU's current communication point.
Parameters: q_d (Table 1), the profile (0 constant set-point, 1 quintic point-to-point from
q_start over `duration`), q_start (Table 1's q(0)), duration.
"""
from __future__ import annotations

import numpy as np

from controllers.reference import PROFILES, Reference as ReferenceModel, ReferenceParameters
from fmus.base import SpaceRobotSlave
from plant import table1
from plant.parameters import ParameterError


class Reference(SpaceRobotSlave):
    description = "Desired trajectory of base attitude and joint angles (Table 1 set-point or quintic)"
    N_Q = len(table1.Q_DESIRED)
    state_attributes = ()

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        n1 = self.N_Q
        defaults = ReferenceParameters()
        self.u = np.zeros(0)
        self.out = np.zeros(3 * n1)
        for i in range(n1):
            self.add_parameter(f"q_desired{i}", defaults.q_desired[i], "rad", f"Desired final q{i} (Table 1 q_d)")
        for i in range(n1):
            self.add_parameter(f"q_start{i}", defaults.q_start[i], "rad", f"Start of the quintic profile for q{i}")
        self.add_switch("profile", PROFILES.index(defaults.profile),
                        "Reference profile: 0 constant set-point q_d, 1 quintic from q_start to q_d")
        self.add_parameter("duration", defaults.duration, "s", "Duration of the quintic profile")
        for k, (prefix, unit, what) in enumerate([("qd", "rad", "Desired"), ("dqd", "rad/s", "Desired rate of"),
                                                  ("ddqd", "rad/s2", "Desired acceleration of")]):
            for i in range(n1):
                self.add_output(f"{prefix}{i}", unit, f"{what} q{i}", array="out", index=k * n1 + i)

    def _build(self):
        n1 = self.N_Q
        if self.profile not in range(len(PROFILES)):
            raise ParameterError(f"profile={self.profile!r}: must be 0 (constant) or 1 (quintic)")
        self.reference = ReferenceModel(ReferenceParameters(
            q_desired=tuple(getattr(self, f"q_desired{i}") for i in range(n1)),
            q_start=tuple(getattr(self, f"q_start{i}") for i in range(n1)),
            profile=PROFILES[self.profile], duration=self.duration))
        self._evaluate()

    def _reset_state(self):
        self._evaluate()

    def _evaluate(self):
        self.out[:] = np.concatenate(self.reference.at(self.time))

    def _step(self, t, h):
        self.time = t + h
        if self.reference.params.profile != "constant":     # a set-point's outputs never change
            self._evaluate()

    def _set_fmu_state(self, state):
        super()._set_fmu_state(state)
        if self._initialized:
            self._evaluate()
