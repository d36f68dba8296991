"""FMU `SlowController`: anti-dead-zone adaptive fuzzy dynamic surface control (Eqs. 24-36,
controllers/dsc.py).

Inputs q, dq (plant) and qd, dqd (reference); outputs tau_c (Eq. 34, the command before the dead
zone), direct feedthrough. Internal state v2d, W_hat, mu_hat, integrated over each step with the
inputs held by the exact solution of Eqs. 26, 35, 36 (valid for any step size). The state is
initialized (v2d(0) = v2~(0), Eq. 26) from the inputs at the first communication point.
`use_approximator` false gives the paper's DSC-woAFA baseline; `robust_term` true adds the robust
anti-dead-zone term, which is ours, not the paper's (off by default). Parameters: controllers/dsc.py
`slow_table` (gains, fuzzy rules, nominal-model factors, the controlled plant's rigid
parameters). Output and update run in the compiled kernel (controllers/kernel.c) when the FMU
carries one (`compiled_kernels`), else in numpy.
"""
from __future__ import annotations

import numpy as np

from controllers import compiled
from controllers.dsc import SlowController as SlowControllerModel, SlowControllerParameters, slow_table
from fmus.base import SpaceRobotSlave, StepFailure
from fmus.fmu_state import BOOL, Field
from plant import table1


class SlowController(SpaceRobotSlave):
    description = "Dynamic surface control with adaptive fuzzy approximator (Eqs. 24-36)"
    MODES = table1.MODES
    # x = [v2d, W_hat, mu_hat]: n1 (n_rules + 2) entries (controllers/dsc.py n_state)
    state_attributes = {"x": Field(("float64",), lambda f, n1=len(MODES) + 1: (n1 * (f["n_rules"] + 2),)),
                        "_started": BOOL}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        n1 = len(self.MODES) + 1
        self.N_Q = n1
        self.u = np.zeros(4 * n1)
        self.out = np.zeros(n1)
        self.x = np.zeros(0)            # [v2d, W_hat, mu_hat], sized by _build, updated in place
        self._scratch = np.zeros(0)
        self._started = False
        self._kernel = None
        self.register_table(slow_table(self.MODES))
        self.register_table(compiled.kernel_switch("tau_c and the state update"))
        names = [(f"q{i}", "rad", f"Measured q{i}") for i in range(n1)]
        names += [(f"dq{i}", "rad/s", f"Measured dq{i}/dt") for i in range(n1)]
        names += [(f"qd{i}", "rad", f"Desired q{i}") for i in range(n1)]
        names += [(f"dqd{i}", "rad/s", f"Desired dq{i}/dt") for i in range(n1)]
        deps = self.add_inputs(names)
        for i in range(n1):
            self.add_output(f"tau_c{i}", "N.m", f"Slow command for q{i} before the dead zone (Eq. 34)",
                            array="out", index=i, depends_on=deps)

    def _build(self):
        fields = self.parameter_fields()
        self.params = SlowControllerParameters.from_fmu_parameters(fields, self.MODES)
        self.controller = SlowControllerModel(self.params)
        n = self.controller.n_state
        if self.x.shape != (n,):
            self.x = np.zeros(n)
            self._scratch = np.zeros(n)
        lib = self.compiled_library(compiled.library)
        self._kernel = None if lib is None else compiled.CompiledSlowController(self.controller, lib).bind(
            self.x, self.u, self.out, self._scratch)

    def _state_value(self, name):
        if name == "x":         # before the first build, x is not sized yet: its start value, zeros
            n = self.N_Q * (self.n_rules + 2)
            if self.x.shape != (n,):
                return np.zeros(n)
        return super()._state_value(name)

    def _resize_state_arrays(self, fields):
        n = self.N_Q * (fields["n_rules"] + 2)
        if self.x.shape != (n,):
            self._kernel = None         # bound to the old arrays; _build binds the new ones
            self.x = np.zeros(n)
            self._scratch = np.zeros(n)

    def _reset_state(self):
        self.x[:] = 0.0
        self._started = False

    def _signals(self):
        n1 = self.N_Q
        u = self.u
        return u[:n1], u[n1:2 * n1], u[2 * n1:3 * n1], u[3 * n1:]

    def _start(self):
        if not self._started:
            self.x[:] = self.controller.initial_state(*self._signals())
            self._started = True

    def _compute_outputs(self):
        if not self._initialized:
            # Initialization mode: tau_c is an initial unknown of the inputs *as they are now*.
            # A master may iterate set/get here (libcosim does N rounds, starting from the
            # inputs' start values, all zero); latching v2d(0) from the first inputs seen
            # made the first step's torque wrong by kN m. The state is latched after
            # initialization, from the inputs of the first communication point.
            x = self.controller.initial_state(*self._signals())
            self.out[:] = self.controller.output(x, *self._signals())
            return
        self._start()
        if self._kernel is not None:
            self._kernel[0]()
        else:
            self.out[:] = self.controller.output(self.x, *self._signals())

    def _step(self, t, h):
        self._start()
        if self._kernel is not None:
            bad = self._kernel[1](h) - 1            # the state stays at its last finite value
            if bad >= 0:
                self._not_finite(self._scratch, bad, t + h)
            return
        x = self.controller.update(self.x, *self._signals(), h)
        if not np.isfinite(x).all():
            self._not_finite(x, int(np.argmax(~np.isfinite(x))), t + h)
        self.x[:] = x

    def _not_finite(self, x, bad, t):
        n1, g = self.N_Q, self.controller.n_rules
        what = "v2d" if bad < n1 else ("W_hat" if bad < n1 + g * n1 else "mu_hat")
        raise StepFailure(f"controller state {what} (entry {bad}) = {float(x[bad])!r} at t={t}: not finite "
                          f"(inputs {self._input_summary()})")
