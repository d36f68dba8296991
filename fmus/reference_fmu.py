"""FMU `Reference`: the desired trajectory q_d(t), q_d'(t), q_d''(t) (controllers/reference.py).

No inputs. Outputs are functions of time, valid at the FMU's current communication point.
Parameters: controllers/reference.py `reference_table` (q_d of Table 1, the profile: 0 constant
set-point, 1 quintic point-to-point from q_start over `duration`, q_start of Table 1's q(0)).
"""
from __future__ import annotations

import numpy as np

from controllers.reference import Reference as ReferenceModel, ReferenceParameters, reference_table
from fmus.base import SpaceRobotSlave
from plant import table1


class Reference(SpaceRobotSlave):
    description = "Desired trajectory of base attitude and joint angles (Table 1 set-point or quintic)"
    N_Q = len(table1.MODES) + 1
    state_attributes = {}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        n1 = self.N_Q
        self.u = np.zeros(0)
        self.out = np.zeros(3 * n1)
        self.register_table(reference_table(n1))
        for k, (prefix, unit, what) in enumerate([("qd", "rad", "Desired"), ("dqd", "rad/s", "Desired rate of"),
                                                  ("ddqd", "rad/s2", "Desired acceleration of")]):
            for i in range(n1):
                self.add_output(f"{prefix}{i}", unit, f"{what} q{i}", array="out", index=k * n1 + i)

    def _build(self):
        self.reference = ReferenceModel(ReferenceParameters.from_fmu_parameters(self.parameter_fields()))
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
