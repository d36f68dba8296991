"""FMU `DeadZoneActuator`: the joint actuators' dead zone (Eqs. 19-22, controllers/dead_zone.py).

Inputs tau_c0..n (slow command, Eq. 34) and tau_f0..n (fast command, Eq. 57); outputs
tau0..n applied to the plant, direct feedthrough. The base channel has no dead zone.
`arrangement`: 0 on the slow command only (Eqs. 13, 19), 1 on the whole joint command (a
physical actuator); the default is chosen in controllers/chosen_values.py. Computed by the
compiled kernel (controllers/kernel.c) when the FMU carries one (`compiled_kernels`).
"""
from __future__ import annotations

import numpy as np

from pythonfmu.enums import Fmi2Status

from controllers import compiled
from controllers.dead_zone import ARRANGEMENTS, DeadZoneParameters, actuator_output
from fmus.base import SpaceRobotSlave
from plant import table1
from plant.parameters import ParameterError


class DeadZoneActuator(SpaceRobotSlave):
    description = "Joint actuators with dead zone (Eq. 21); base channel without"
    N_Q = len(table1.Q_DESIRED)
    state_attributes = ()

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        n1 = self.N_Q
        d = DeadZoneParameters(n_joints=n1 - 1)
        self.u = np.zeros(2 * n1)
        self.out = np.zeros(n1)
        self._kernel = None
        for j in range(1, n1):
            self.add_parameter(f"b_l{j}", d.b_l[j - 1], "N.m", f"Left width of joint {j}'s dead zone (< 0)")
            self.add_parameter(f"b_r{j}", d.b_r[j - 1], "N.m", f"Right width of joint {j}'s dead zone (> 0)")
            self.add_parameter(f"m_l{j}", d.m_l[j - 1], "1", f"Left slope of joint {j}'s dead zone (> 0)")
            self.add_parameter(f"m_r{j}", d.m_r[j - 1], "1", f"Right slope of joint {j}'s dead zone (> 0)")
        self.add_switch("arrangement", ARRANGEMENTS.index(d.arrangement),
                        "Dead zone on 0: the slow command only (Eqs. 13, 19); 1: the whole joint command")
        self.add_switch("compiled_kernels", compiled.library()[0] is not None,
                        "Compute with the compiled kernel this FMU carries (start value true: it carries one for "
                        "the platform it was built on); false: the numpy reference path", kind="boolean")
        deps = self.add_inputs([(f"tau_c{i}", "N.m", f"Slow command for q{i} (Eq. 34)") for i in range(n1)]
                               + [(f"tau_f{i}", "N.m", f"Fast (vibration) command for q{i} (Eq. 57)") for i in range(n1)])
        for i in range(n1):
            self.add_output(f"tau{i}", "N.m", f"Torque applied to q{i}", array="out", index=i, depends_on=deps)

    def _field_aliases(self):
        return {f: [f"{f}{j}" for j in range(1, self.N_Q)] for f in ("b_l", "b_r", "m_l", "m_r")}

    def _build(self):
        n1 = self.N_Q
        if self.arrangement not in range(len(ARRANGEMENTS)):
            raise ParameterError(f"arrangement={self.arrangement!r}: must be 0 (slow_command) or 1 (joint_command)")
        get = lambda f: tuple(getattr(self, f"{f}{j}") for j in range(1, n1))
        self.params = DeadZoneParameters(b_l=get("b_l"), b_r=get("b_r"), m_l=get("m_l"), m_r=get("m_r"),
                                         arrangement=ARRANGEMENTS[self.arrangement], n_joints=n1 - 1)
        self._kernel = None
        if self.compiled_kernels:
            lib, why = compiled.library()
            if lib is None:
                self.log(f"{self.instance_name}: {why}", Fmi2Status.warning)
            else:
                self._kernel = compiled.CompiledDeadZone(self.params, lib).bind(self.u, self.out)

    def _reset_state(self):
        pass

    def _compute_outputs(self):
        if self._kernel is not None:
            self._kernel()
            return
        n1 = self.N_Q
        self.out[:] = actuator_output(self.u[:n1], self.u[n1:], self.params)

    def _step(self, t, h):
        pass
