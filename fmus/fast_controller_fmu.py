"""FMU `FastController`: LQR vibration control of the fast subsystem (Eqs. 14, 55-58,
controllers/lqr.py).

Inputs q, dq, xi, dxi, chi, dchi (plant) and tau_c (slow command); outputs tau_f = -K P
(Eq. 57), direct feedthrough. The gain is computed when initialization ends at q_design
(default: the reference's final configuration q_d), on the flexible model of the plant it
controls (its physical parameters are this FMU's too: controllers/lqr.py `fast_table`), by the
paper's continuous-time LQR (`design` 0) or a discrete-time LQR for `sample_period` (`design` 1;
set it to the communication step); `reschedule_interval` > 0 recomputes it along the
trajectory. tau_f is computed by the compiled kernel (controllers/kernel.c) when the FMU carries
one (`compiled_kernels`), else in numpy.

When initialization ends the FMU also computes the largest communication step its own sampled
fast subsystem tolerates with this gain (FastController.largest_stable_step), and the first
doStep with a longer step logs a warning naming both: a host that picks a step the design
cannot hold hears it from the FMU (the whole loop's limit can be lower still). Once per
instance and step size: steps within a relative STEP_TOLERANCE of one already warned about
are the same step (libcosim and fmpy jitter the step by an ulp or so).
"""
from __future__ import annotations

import numpy as np
from pythonfmu.enums import Fmi2Status

from controllers import compiled
from controllers.lqr import FastController as FastControllerModel, FastControllerParameters, fast_table
from fmus.base import SpaceRobotSlave, StepFailure
from fmus.fmu_state import ARRAY, INT, Field
from plant import table1
from plant.parameters import StateLayout

STEP_TOLERANCE = 1e-9       # relative: steps this close to a warned one are not warned about again


class FastController(SpaceRobotSlave):
    description = "LQR on the singular-perturbation fast subsystem (Eqs. 55-58)"
    MODES = table1.MODES
    # the gain in force and its schedule (controllers/lqr.py gain_state), the step limit
    state_attributes = {"_gain_K": ARRAY, "_gain_next": Field(("float64",), finite=False), "_gain_count": INT,
                        "_step_limit": Field(("float64",), finite=False)}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        lay = self.layout = StateLayout(self.MODES)
        n1 = lay.n_q
        self.u = np.zeros(2 * lay.n + n1)
        self.out = np.zeros(n1)
        self._gain_K = np.zeros((n1, 2 * (lay.n - n1)))     # (updated in place)
        self._gain_next, self._gain_count = float("inf"), 0
        self._kernel = None
        self._step_limit = float("inf")
        self._checked_step = None
        self._warned_steps = []         # the too-large steps warned about (per instance, not state)
        self.register_table(fast_table(self.MODES))
        self.register_table(compiled.kernel_switch("tau_f"))
        names = lay.names()
        inputs = [(name, "rad" if k < n1 else "m", f"Measured {name}") for k, name in enumerate(names)]
        inputs += [(f"d{name}", "rad/s" if k < n1 else "m/s", f"Measured d{name}/dt") for k, name in enumerate(names)]
        inputs += [(f"tau_c{i}", "N.m", f"Slow command for q{i} (used for z_bar, Eq. 14)") for i in range(n1)]
        deps = self.add_inputs(inputs)
        for i in range(n1):
            self.add_output(f"tau_f{i}", "N.m", f"Vibration-suppression torque on q{i} (Eq. 57)",
                            array="out", index=i, depends_on=deps)

    def _build(self):
        fields = self.parameter_fields()
        self.controller = FastControllerModel(FastControllerParameters.from_fmu_parameters(fields, self.MODES))
        lib = self.compiled_library(compiled.library)
        self._kernel = None
        if lib is not None:
            self._compiled = compiled.CompiledFastController(self.controller, lib)
            self._kernel = self._compiled.bind(self.u, self.out)

    def _after_restore(self):
        self.controller.restore_gain_state((self._gain_K, self._gain_next, self._gain_count))   # the scheduled gain too
        self._gain_changed()

    def _gain_changed(self):
        if self._kernel is not None:
            self._compiled.set_gain(self.controller.K)

    def _reset_state(self):
        self._save_gain_state()
        self._step_limit = self.controller.largest_stable_step()
        self._checked_step = None

    def _compute_outputs(self):
        if self._kernel is not None:
            if self._kernel():
                raise StepFailure(f"M_ss not positive definite at q={self.u[:self.layout.n_q].tolist()} "
                                  f"(t={self.time})")
            return
        lay = self.layout
        N, n1 = lay.n, lay.n_q
        u = self.u
        self.out[:] = self.controller.output(u[:n1], u[N:N + n1], u[n1:N], u[N + n1:2 * N], u[2 * N:])

    def _step(self, t, h):
        if h != self._checked_step:
            self._checked_step = h
            if h > self._step_limit and not any(abs(h - w) <= STEP_TOLERANCE * w for w in self._warned_steps):
                self._warned_steps.append(h)
                design = self.controller.params.design
                self.log(f"{self.instance_name}: communication step {h:g} s at t={t:g} is beyond {self._step_limit:.3g} s, "
                         f"the largest step the {design} LQR's fast subsystem tolerates when its output is held "
                         f"over a step: expect divergence or torque chatter (use a shorter step, or design=1 with "
                         f"sample_period={h:g})", Fmi2Status.warning)
        # Gain scheduling happens at communication points, with the q measured there.
        if self.controller.maybe_reschedule(t + h, self.u[: self.layout.n_q]):
            self._gain_changed()
            self._outputs_dirty = True
            self._save_gain_state()

    def _save_gain_state(self):
        K, self._gain_next, self._gain_count = self.controller.gain_state()
        if K.shape != self._gain_K.shape:
            raise RuntimeError(f"gain of shape {K.shape}, the FMU state holds {self._gain_K.shape}")
        self._gain_K[...] = K
