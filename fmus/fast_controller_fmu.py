"""FMU `FastController`: LQR vibration control of the fast subsystem (Eqs. 14, 55-58,
controllers/lqr.py).

Inputs q, dq, xi, dxi, chi, dchi (plant) and tau_c (slow command); outputs tau_f = -K P
(Eq. 57), direct feedthrough. The gain is computed when initialization ends at q_design
(default: the reference's final configuration q_d), by the paper's continuous-time LQR
(`design` 0) or a discrete-time LQR for `sample_period` (`design` 1; set it to the
communication step); `reschedule_interval` > 0 recomputes it along the trajectory. tau_f is
computed by the compiled kernel (controllers/kernel.c) when the FMU carries one
(`compiled_kernels`), else in numpy.
"""
from __future__ import annotations

import numpy as np

from pythonfmu.enums import Fmi2Status

from controllers import compiled
from controllers.lqr import DESIGNS, FastController as FastControllerModel, FastControllerParameters
from fmus.base import SpaceRobotSlave, StepFailure
from plant import table1
from plant.parameters import ParameterError, PlantParameters, StateLayout


class FastController(SpaceRobotSlave):
    description = "LQR on the singular-perturbation fast subsystem (Eqs. 55-58)"
    MODES = table1.MODES
    state_attributes = ("_gain_state",)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        lay = self.layout = StateLayout(self.MODES)
        n1, nd = lay.n_q, lay.n - lay.n_q
        d = FastControllerParameters()
        self.u = np.zeros(2 * lay.n + n1)
        self.out = np.zeros(n1)
        self._gain_state = None
        self._kernel = None
        P = self.add_parameter
        P("Q", d.Q, "1", "State weight: Q = diag(Q) (Eq. 56, Table 1)")
        P("R", d.R, "1", "Control weight: R = diag(R) (Eq. 56, Table 1)")
        self.add_switch("design", DESIGNS.index(d.design),
                        "LQR design: 0 continuous (the paper's), 1 discrete for sample_period (ZOH)")
        P("sample_period", d.sample_period, "s", "Sample period of the discrete design (use the communication step)")
        P("reschedule_interval", d.reschedule_interval, "s", "Gain recomputed every this many seconds (0: fixed)")
        for i in range(n1):
            P(f"q_design{i}", table1.Q_DESIRED[i], "rad", f"q{i} of the design configuration (Table 1 q_d)")
        self.add_switch("compiled_kernels", compiled.library()[0] is not None,
                        "Compute with the compiled kernel this FMU carries (start value true: it carries one for "
                        "the platform it was built on); false: the numpy reference path", kind="boolean")
        names = lay.names()
        inputs = []
        for k, name in enumerate(names):
            unit = "rad" if k < n1 else "m"
            inputs.append((name, unit, f"Measured {name}"))
        for k, name in enumerate(names):
            unit = "rad/s" if k < n1 else "m/s"
            inputs.append((f"d{name}", unit, f"Measured d{name}/dt"))
        inputs += [(f"tau_c{i}", "N.m", f"Slow command for q{i} (used for z_bar, Eq. 14)") for i in range(n1)]
        deps = self.add_inputs(inputs)
        for i in range(n1):
            self.add_output(f"tau_f{i}", "N.m", f"Vibration-suppression torque on q{i} (Eq. 57)",
                            array="out", index=i, depends_on=deps)

    def _build(self):
        lay = self.layout
        if self.design not in range(len(DESIGNS)):
            raise ParameterError(f"design={self.design!r}: must be 0 (continuous) or 1 (discrete)")
        params = FastControllerParameters(Q=self.Q, R=self.R, design=DESIGNS[self.design],
                                          sample_period=self.sample_period,
                                          reschedule_interval=self.reschedule_interval,
                                          nominal_plant=PlantParameters.for_structure(self.MODES))
        q_design = [getattr(self, f"q_design{i}") for i in range(lay.n_q)]
        self.controller = FastControllerModel(params, q_design=q_design)
        self._kernel = None
        if self.compiled_kernels:
            lib, why = compiled.library()
            if lib is None:
                self.log(f"{self.instance_name}: {why}", Fmi2Status.warning)
            else:
                self._compiled = compiled.CompiledFastController(self.controller, lib)
                self._kernel = self._compiled.bind(self.u, self.out)

    def _after_restore(self):
        self.controller.restore_gain_state(self._gain_state)     # the scheduled gain too
        self._gain_changed()

    def _gain_changed(self):
        if self._kernel is not None:
            self._compiled.set_gain(self.controller.K)

    def _reset_state(self):
        self._gain_state = self.controller.gain_state()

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
        # Gain scheduling happens at communication points, with the q measured there.
        if self.controller.maybe_reschedule(t + h, self.u[: self.layout.n_q]):
            self._gain_changed()
            self._outputs_dirty = True
            self._gain_state = self.controller.gain_state()
