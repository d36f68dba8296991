"""FMU `DeadZoneActuator`: the joint actuators' dead zone (Eqs. 19-22, controllers/dead_zone.py).

Inputs tau_c0..n (slow command, Eq. 34) and tau_f0..n (fast command, Eq. 57); outputs
tau0..n applied to the plant, direct feedthrough. The base channel has no dead zone.
Parameters: controllers/dead_zone.py `dead_zone_table` (widths, slopes, and the arrangement:
0 on the slow command only, Eqs. 13, 19; 1 on the whole joint command, the default chosen in
controllers/chosen_values.py). Computed by the compiled kernel (controllers/kernel.c) when the
FMU carries one (`compiled_kernels`).

Chatter watch: a sampled loop beyond its stable step does not always blow up; it can settle
into a torque that flips every communication step (~1e4 N m in the paper's loop, with small
deflections that trip no divergence check). The actuator sees every torque the plant gets, so
it watches for that signature: when a channel's step-to-step change reverses its sign on
CHATTER_STEPS consecutive steps, each change larger than CHATTER_MIN, it logs a warning naming
the channel, the amplitude, the time and the step (once).
"""
from __future__ import annotations

import numpy as np
from pythonfmu.enums import Fmi2Status

from controllers import compiled
from controllers.dead_zone import DeadZoneParameters, actuator_output, dead_zone_table
from fmus.base import SpaceRobotSlave
from plant import table1

CHATTER_STEPS = 20      # consecutive sign reversals of a torque's step-to-step change
CHATTER_MIN = 1.0       # N m: the smallest change that counts (the dead band is 5 N m wide)


class DeadZoneActuator(SpaceRobotSlave):
    description = "Joint actuators with dead zone (Eq. 21); base channel without"
    N_Q = len(table1.MODES) + 1
    state_attributes = {}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        n1 = self.N_Q
        self.u = np.zeros(2 * n1)
        self.out = np.zeros(n1)
        self._kernel = None
        self._watch = None
        self.register_table(dead_zone_table(n1 - 1))
        self.register_table(compiled.kernel_switch("the dead zone"))
        deps = self.add_inputs([(f"tau_c{i}", "N.m", f"Slow command for q{i} (Eq. 34)") for i in range(n1)]
                               + [(f"tau_f{i}", "N.m", f"Fast (vibration) command for q{i} (Eq. 57)") for i in range(n1)])
        for i in range(n1):
            self.add_output(f"tau{i}", "N.m", f"Torque applied to q{i}", array="out", index=i, depends_on=deps)

    def _build(self):
        fields = self.parameter_fields()
        self.params = DeadZoneParameters.from_fmu_parameters(fields, self.N_Q - 1)
        lib = self.compiled_library(compiled.library)
        self._kernel = None if lib is None else compiled.CompiledDeadZone(self.params, lib).bind(self.u, self.out)

    def _reset_state(self):
        n1 = self.N_Q
        self._watch = ([0.0] * n1, [0.0] * n1, [0] * n1, False)   # last torque, last change, reversals, warned

    def _compute_outputs(self):
        if self._kernel is not None:
            self._kernel()
            return
        n1 = self.N_Q
        self.out[:] = actuator_output(self.u[:n1], self.u[n1:], self.params)

    def _step(self, t, h):
        tau = self._good_out
        if tau is None or self._watch[3]:
            return
        last, change, reversals, _ = self._watch
        for i, v in enumerate(tau):
            d = v - last[i]
            reversals[i] = reversals[i] + 1 if (d * change[i] < 0.0 and abs(d) > CHATTER_MIN) else 0
            change[i], last[i] = d, v
            if reversals[i] >= CHATTER_STEPS:
                self.log(f"{self.instance_name}: tau{i} flips every communication step ({reversals[i]} steps in a "
                         f"row, last change {d:.3g} N m, t={t:g}): the sampled loop is unstable at step {h:g} s, a step "
                         f"beyond its stable limit (spacerobot stable-step); its results are not the loop's",
                         Fmi2Status.warning)
                self._watch = (last, change, reversals, True)
                return
