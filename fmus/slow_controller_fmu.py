"""FMU `SlowController`: anti-dead-zone adaptive fuzzy dynamic surface control (Eqs. 24-36,
controllers/dsc.py).

Inputs q, dq (plant) and qd, dqd (reference); outputs tau_c (Eq. 34, the command before the dead
zone), direct feedthrough. Internal state v2d, W_hat, mu_hat, integrated over each step with the
inputs held by the exact solution of Eqs. 26, 35, 36 (valid for any step size). The state is
initialized (v2d(0) = v2~(0), Eq. 26) from the inputs at the first communication point.
`use_approximator` false gives the paper's DSC-woAFA baseline. Output and update run in the
compiled kernel (controllers/kernel.c) when the FMU carries one (`compiled_kernels`), else in
numpy.
"""
from __future__ import annotations

import numpy as np

from pythonfmu.enums import Fmi2Status

from controllers import chosen_values as cv
from controllers import compiled
from controllers.dsc import (SlowController as SlowControllerModel, SlowControllerParameters,
                             evenly_spaced_centres, nominal_plant_parameters)
from fmus.base import SpaceRobotSlave, StepFailure
from plant import table1
from plant.parameters import ParameterError, PlantParameters


class SlowController(SpaceRobotSlave):
    description = "Dynamic surface control with adaptive fuzzy approximator (Eqs. 24-36)"
    N_Q = len(table1.Q_DESIRED)
    state_attributes = ("x", "_started")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        n1 = self.N_Q
        d = SlowControllerParameters()
        self.u = np.zeros(4 * n1)
        self.out = np.zeros(n1)
        self.x = np.zeros(0)            # [v2d, W_hat, mu_hat], sized by _build, updated in place
        self._scratch = np.zeros(0)
        self._started = False
        self._kernel = None
        P = self.add_parameter
        P("c1", d.c1, "1/s", "First surface gain c1 (Eq. 25, Table 1)")
        P("c2", d.c2, "N.m.s", "Second surface gain c2 (Eq. 34, Table 1; N m per rad/s)")
        P("eta2", d.eta2, "s", "Filter time constant eta2 (Eq. 26)")
        P("beta1", d.beta1, "1", "Adaptation gain beta1 = diag(beta1) (Eq. 35, Table 1)")
        P("beta2", d.beta2[0], "1", "Adaptation gain beta2 = diag(beta2) (Eq. 36, Table 1)")
        P("lambda1", d.lambda1, "1/s", "Leakage of W_hat (Eq. 35, Table 1)")
        P("lambda2", d.lambda2, "1/s", "Leakage of mu_hat (Eq. 36, Table 1)")
        self.add_switch("n_rules", d.n_rules, "Number of fuzzy rules gamma (Table 1)")
        self.add_switch("use_approximator", True, "Adaptive fuzzy approximator on (DSC-wAFA) or off (DSC-woAFA)",
                        kind="boolean")
        P("fuzzy_centre_min", cv.FUZZY_CENTRE_RANGE[0], "1", "Centre of the first fuzzy rule (rules evenly spaced)")
        P("fuzzy_centre_max", cv.FUZZY_CENTRE_RANGE[1], "1", "Centre of the last fuzzy rule")
        P("fuzzy_width", cv.FUZZY_WIDTH, "1", "Width b of every Gaussian membership (Eq. 31)")
        P("nominal_mass_factor", cv.NOMINAL_MASS_FACTOR, "1", "Nominal/true ratio of m0 and rho in M_ss_hat")
        P("nominal_inertia_factor", cv.NOMINAL_INERTIA_FACTOR, "1", "Nominal/true ratio of J0 in M_ss_hat")
        self.add_switch("compiled_kernels", compiled.library()[0] is not None,
                        "Compute with the compiled kernel this FMU carries (start value true: it carries one for "
                        "the platform it was built on); false: the numpy reference path", kind="boolean")
        names = [(f"q{i}", "rad", f"Measured q{i}") for i in range(n1)]
        names += [(f"dq{i}", "rad/s", f"Measured dq{i}/dt") for i in range(n1)]
        names += [(f"qd{i}", "rad", f"Desired q{i}") for i in range(n1)]
        names += [(f"dqd{i}", "rad/s", f"Desired dq{i}/dt") for i in range(n1)]
        deps = self.add_inputs(names)
        for i in range(n1):
            self.add_output(f"tau_c{i}", "N.m", f"Slow command for q{i} before the dead zone (Eq. 34)",
                            array="out", index=i, depends_on=deps)

    def _field_aliases(self):
        return {"fuzzy_widths": ["fuzzy_width"]}

    def _build(self):
        n1 = self.N_Q
        if self.n_rules < 1:
            raise ParameterError(f"n_rules={self.n_rules!r}: must be an integer >= 1 (Table 1: 5)")
        for name in ("nominal_mass_factor", "nominal_inertia_factor"):
            if not getattr(self, name) > 0:
                raise ParameterError(f"{name}={getattr(self, name)!r}: must be > 0")
        true = PlantParameters.for_structure(table1.MODES if n1 == len(table1.Q_DESIRED) else (2,) * (n1 - 1))
        nominal = nominal_plant_parameters(true, self.nominal_mass_factor, self.nominal_inertia_factor)
        centres = evenly_spaced_centres(self.n_rules, self.fuzzy_centre_min, self.fuzzy_centre_max)
        self.params = SlowControllerParameters(
            c1=self.c1, c2=self.c2, eta2=self.eta2, beta1=self.beta1, beta2=self.beta2, lambda1=self.lambda1,
            lambda2=self.lambda2, n_rules=self.n_rules, fuzzy_centres=centres, fuzzy_widths=self.fuzzy_width,
            use_approximator=self.use_approximator, nominal_plant=nominal)
        self.controller = SlowControllerModel(self.params)
        n = self.controller.n_state
        if self.x.shape != (n,):
            self.x = np.zeros(n)
            self._scratch = np.zeros(n)
        self._kernel = None
        if self.compiled_kernels:
            lib, why = compiled.library()
            if lib is None:
                self.log(f"{self.instance_name}: {why}", Fmi2Status.warning)
            else:
                self._kernel = compiled.CompiledSlowController(self.controller, lib).bind(
                    self.x, self.u, self.out, self._scratch)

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
