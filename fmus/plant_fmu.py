"""FMU `SpaceRobotPlant`: a thin wrapper over plant/ (docs/conventions.md interface).

Inputs tau0..taun (N m); outputs the state q, dq, xi, dxi, chi, dchi (no direct feedthrough)
plus the total energy and the angular momentum about the centre of mass, for validation.
Parameters: plant/setup.py `plant_fmu_table` (every Table 1 plant value, optional hubs and
modal damping, the initial state, the integrator's substep fraction, the small-deflection
bound, the kernel switch). `doStep` integrates Eq. 8 with the torques held (RK4 with a substep
from the highest natural frequency, plant/integrator.py), in one call of the compiled kernel
(plant/kernel.c) when the FMU carries one for this platform (`compiled_kernels`), else with the
numpy model.
"""
from __future__ import annotations

import numpy as np
from pythonfmu.enums import Fmi2Status

from fmus.base import SpaceRobotSlave, StepFailure
from fmus.fmu_state import ARRAY
from plant import compiled, table1
from plant.parameters import StateLayout
from plant.setup import DIVERGENCE_LIMIT, build_plant, plant_fmu_table


class SpaceRobotPlant(SpaceRobotSlave):
    """Planar free-floating space robot with elastic base and flexible links (Eqs. 1-8)."""

    description = "Planar free-floating space robot, elastic base, flexible links (assumed modes)"
    MODES = table1.MODES                       # structure: fixed when the FMU is built
    state_attributes = {"y": ARRAY}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.layout = lay = StateLayout(self.MODES)
        self.u = np.zeros(lay.n_q)
        self.y = np.zeros(2 * lay.n)            # [x; x'], updated in place (the kernel points to it)
        self._scratch = np.zeros(2 * lay.n)
        self._bound = np.zeros(2 * lay.n)
        self._kernel = None
        self._invariants_key = None       # the state (bytes of y) the cached invariants belong to
        self._invariants_out = np.zeros(2)     # energy, angular momentum: written by the kernel
        self.register_table(plant_fmu_table(self.MODES, compiled_default=compiled.library()[0] is not None))
        self.add_inputs([(f"tau{i}", "N.m", f"Torque on q{i} ({'base' if i == 0 else f'joint {i}'}, Eq. 8)")
                         for i in range(lay.n_q)])
        names, N = lay.names(), lay.n
        for k, name in enumerate(names):
            self.add_output(name, "rad" if k < lay.n_q else "m", f"Generalized coordinate {name}", array="y", index=k,
                            initial_depends_on=[f"{name}_start"])
        for k, name in enumerate(names):
            self.add_output(f"d{name}", "rad/s" if k < lay.n_q else "m/s", f"Time derivative of {name}", array="y",
                            index=N + k, initial_depends_on=[f"d{name}_start"])
        self.add_output("energy", "J", "Total energy T + U (Eqs. 6-7)", getter=self._energy)
        self.add_output("angular_momentum", "kg.m2/s", "Angular momentum about the system centre of mass",
                        getter=self._momentum)

    # ------------------------------------------------------------------ hooks
    def _build(self):
        built = build_plant(self.parameter_values(), self.MODES, compiled=None if self.compiled_kernels else False)
        self.model, self.integrator, self._built = built.model, built.integrator, built
        self._invariants_key = None       # a new model: the cached invariants are stale
        self._deflection_bound = built.deflection_bound
        self._bound[:] = built.state_bound
        kernel = self.integrator.kernel
        if self.compiled_kernels and kernel is None:
            self.log(f"{self.instance_name}: {self.integrator.kernel_note}", Fmi2Status.warning)
        # sizes, dtypes and contiguity checked once here: these arrays are never rebound or resized
        self._kernel = None if kernel is None else kernel.bind_step(self.y, self.u, self._bound, self._scratch)
        self._invariants_kernel = None if kernel is None else kernel.bind_invariants(self.y, self._invariants_out)

    def _reset_state(self):
        setup = self.parameter_fields()["setup"]      # (also when other parameters are invalid)
        self.y[:] = setup["x0"] + setup["v0"]

    def _step(self, t, h):
        if self._kernel is not None:        # one compiled call: RK4 substeps and the state checks
            step, sp, py, pu, pbound, pscratch = self._kernel
            info = step(sp, py, pu, h, self.integrator.substeps(h), pbound, pscratch)
            if info == 0:
                return
            if info > 0:
                self._diverged_within(t, h, f"mass matrix not positive definite (Cholesky pivot {info - 1})")
            self._check_state(self._scratch, t, h)
            self._diverged_within(t, h, f"state {-info - 1} at its bound")   # (only at equality)
        try:
            with np.errstate(all="ignore"):     # a diverging step is reported below, not warned about
                y = self.integrator.step_numpy(self.y, self.u, h)
        except (np.linalg.LinAlgError, ArithmeticError, ValueError) as exc:
            # the state blew up within the step (e.g. the mass matrix lost definiteness)
            self._diverged_within(t, h, str(exc).split(" at x=")[0].splitlines()[0] if str(exc) else type(exc).__name__)
        self._check_state(y, t, h)
        self.y[:] = y

    def _diverged_within(self, t, h, why):
        raise StepFailure(f"plant state diverged between t={t} and t={t + h} ({why}) under the torques "
                          f"{self._input_summary()} (communication step {h} too large for the closed "
                          f"loop, or torques beyond any actuator?)")

    def _check_state(self, y, t, h):
        """Raise StepFailure naming the first state beyond the divergence limit or the first
        deflection beyond the small-deflection bound."""
        lay = self.layout
        if not np.all(np.abs(y) < DIVERGENCE_LIMIT):
            bad = int(np.argmax(~(np.abs(y) < DIVERGENCE_LIMIT)))
            names = lay.names()
            name = names[bad] if bad < len(names) else "d" + names[bad - len(names)]
            raise StepFailure(f"plant state diverged: {name}={float(y[bad])!r} at t={t + h} "
                              f"(communication step {h} too large for the closed loop?)")
        flex = np.abs(y[lay.n_q:lay.n])
        if np.any(flex > self._deflection_bound):
            j = int(np.argmax(flex / self._deflection_bound))
            name = lay.names()[lay.n_q + j]
            raise StepFailure(f"{name}={y[lay.n_q + j]:.4g} m at t={t + h:.9g}: beyond the small-deflection "
                              f"bound {self._deflection_bound[j]:.3g} m (deflection_limit x length); the closed "
                              f"loop has diverged (communication step {h} too large?)")

    def _invariants(self):
        """(energy, angular momentum) of the current state, computed once per state (a master
        that records both reads them one after the other). The energy is v'Mv/2 + x'Kx/2
        (Eqs. 6-7); the angular momentum about the centre of mass is the momentum conjugate to
        the base angle, (M v)_0 (rotating the whole robot changes q0 alone: the joint angles are
        relative), in one kernel call when there is a kernel. tests/test_plant_model.py checks
        (M v)_0 against the model's direct integral over the mass distribution,
        tests/test_kernels.py the kernel against the model."""
        key = self.y.tobytes()
        if key != self._invariants_key:
            if self._invariants_kernel is not None:
                call, sp, py, pout = self._invariants_kernel
                call(sp, py, pout)
                self._invariants_value = (float(self._invariants_out[0]), float(self._invariants_out[1]))
            else:
                N = self.layout.n
                x, v = self.y[:N], self.y[N:]
                p = self.model.mass_matrix(x) @ v
                self._invariants_value = (0.5 * float(v @ p) + self.model.potential_energy(x), float(p[0]))
            self._invariants_key = key
        return self._invariants_value

    def _energy(self):
        return self._invariants()[0]

    def _momentum(self):
        return self._invariants()[1]
