"""FMU `SpaceRobotPlant`: a thin wrapper over plant/ (CONVENTIONS.md interface).

Inputs tau0..taun (N m); outputs the state q, dq, xi, dxi, chi, dchi (no direct feedthrough)
plus the total energy and the angular momentum about the centre of mass, for validation.
Parameters: every Table 1 plant value, optional hubs and modal damping, the initial state, and
the integrator's substep fraction. `doStep` integrates Eq. 8 with the torques held (RK4 with a
substep from the highest natural frequency, plant/integrator.py), in one call of the compiled
kernel (plant/kernel.c) when the FMU carries one for this platform (`compiled_kernels`), else
with the numpy model.
"""
from __future__ import annotations

import numpy as np

from pythonfmu.enums import Fmi2Status

from fmus.base import SpaceRobotSlave, StepFailure
from plant import compiled, native, table1
from plant.integrator import SUBSTEP_FRACTION, PlantIntegrator
from plant.model import SpaceRobotModel
from plant.parameters import ParameterError, PlantParameters, StateLayout

# A state this large means the integration has diverged (the plant has no such motion).
DIVERGENCE_LIMIT = 1e6
# Assumed modes and a linear spring are small-deflection models: a modal coordinate (or chi)
# beyond this fraction of its link length (of l0 for chi) is outside their validity, and in
# practice means a diverged closed loop (the paper's largest transient is 0.11 m on 1.5 m).
DEFLECTION_LIMIT = 0.5


class SpaceRobotPlant(SpaceRobotSlave):
    """Planar free-floating space robot with elastic base and flexible links (Eqs. 1-8)."""

    description = "Planar free-floating space robot, elastic base, flexible links (assumed modes)"
    MODES = table1.MODES                       # structure: fixed when the FMU is built
    state_attributes = ("y",)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        defaults = PlantParameters.for_structure(self.MODES)
        self.layout = lay = StateLayout(defaults.modes)
        n = defaults.n_links
        self.u = np.zeros(lay.n_q)
        self.y = np.zeros(2 * lay.n)            # [x; x'], updated in place
        self._scratch = np.zeros(2 * lay.n)
        self._bound = np.zeros(2 * lay.n)
        self._kernel = None

        P = self.add_parameter
        P("l0", defaults.l0, "m", "Distance O0-O1, base centre to joint 1, at chi = 0")
        P("m0", defaults.m0, "kg", "Base mass")
        P("J0", defaults.J0, "kg.m2", "Base moment of inertia about its centre of mass")
        P("k_chi", defaults.k_chi, "N/m", "Base spring stiffness")
        for i in range(1, n + 1):
            P(f"l{i}", defaults.lengths[i - 1], "m", f"Length of link {i}")
            P(f"rho{i}", defaults.rho[i - 1], "kg/m", f"Linear density of link {i}")
            P(f"EI{i}", defaults.EI[i - 1], "N.m2", f"Bending stiffness of link {i}")
            P(f"hub_mass{i}", 0.0, "kg", f"Hub mass at joint {i} (0 in the paper)")
            P(f"hub_inertia{i}", 0.0, "kg.m2", f"Hub inertia at joint {i}, rotating with link {i} (0 in the paper)")
        self._flex_names = lay.names()[lay.n_q:]
        for name in self._flex_names:
            P(f"zeta_{name}", 0.0, "1", f"Modal damping ratio of {name} (0 in the paper)")
        P("deflection_limit", DEFLECTION_LIMIT, "1",
          "Largest |xi| (|chi|) as a fraction of its link length (l0): beyond, doStep fails")
        P("substep_fraction", SUBSTEP_FRACTION, "1",
          "Integrator substep times the highest natural frequency (RK4; see plant/integrator.py for its error table)")
        self.add_switch("compiled_kernels", compiled.library()[0] is not None,
                        "Integrate with the compiled kernel this FMU carries (start value true: it carries one for "
                        "the platform it was built on); false: the numpy reference path", kind="boolean")

        names = lay.names()
        self._init_names = []
        for k, name in enumerate(names):
            unit = "rad" if k < lay.n_q else "m"
            # Table 1's q(0) for the paper's structure; zero otherwise (other sizes have no paper values).
            start = table1.Q_INITIAL[k] if (k < lay.n_q and n == len(table1.LINK_LENGTHS)) else (
                table1.CHI_INITIAL if name == "chi" else 0.0)
            P(f"{name}_start", start, unit, f"Initial value of {name}")
            self._init_names.append(f"{name}_start")
        for k, name in enumerate(names):
            unit = "rad/s" if k < lay.n_q else "m/s"
            P(f"d{name}_start", 0.0, unit, f"Initial value of d{name}/dt")
            self._init_names.append(f"d{name}_start")

        self.add_inputs([(f"tau{i}", "N.m", f"Torque on q{i} ({'base' if i == 0 else f'joint {i}'}, Eq. 8)")
                         for i in range(lay.n_q)])

        N = lay.n
        for k, name in enumerate(names):
            unit = "rad" if k < lay.n_q else "m"
            self.add_output(name, unit, f"Generalized coordinate {name}", array="y", index=k,
                            initial_depends_on=[self._init_names[k]])
        for k, name in enumerate(names):
            unit = "rad/s" if k < lay.n_q else "m/s"
            self.add_output(f"d{name}", unit, f"Time derivative of {name}", array="y", index=N + k,
                            initial_depends_on=[self._init_names[N + k]])
        self.add_output("energy", "J", "Total energy T + U (Eqs. 6-7)", getter=self._energy)
        self.add_output("angular_momentum", "kg.m2/s", "Angular momentum about the system centre of mass",
                        getter=self._momentum)

    # ------------------------------------------------------------------ hooks
    def _parameters_object(self) -> PlantParameters:
        n = len(self.MODES)
        get = lambda fmt: tuple(getattr(self, fmt.format(i)) for i in range(1, n + 1))
        return PlantParameters(l0=self.l0, lengths=get("l{}"), m0=self.m0, J0=self.J0, rho=get("rho{}"),
                               EI=get("EI{}"), k_chi=self.k_chi, modes=self.MODES,
                               hub_mass=get("hub_mass{}"), hub_inertia=get("hub_inertia{}"),
                               modal_damping=tuple(getattr(self, f"zeta_{s}") for s in self._flex_names))

    def _field_aliases(self):
        n = len(self.MODES)
        per_link = lambda prefix: [f"{prefix}{i}" for i in range(1, n + 1)]
        return {"lengths": per_link("l"), "rho": per_link("rho"), "EI": per_link("EI"),
                "hub_mass": per_link("hub_mass"), "hub_inertia": per_link("hub_inertia"),
                "modal_damping": [f"zeta_{s}" for s in self._flex_names]}

    def _build(self):
        params = self._parameters_object()
        if not (0.0 < self.substep_fraction <= 1.0):
            raise ParameterError(f"substep_fraction={self.substep_fraction!r}: must be in (0, 1]")
        for name in self._init_names:
            if not np.isfinite(getattr(self, name)):
                raise ParameterError(f"{name}={getattr(self, name)!r}: must be finite")
        self.model = SpaceRobotModel(params)
        x0 = np.array([getattr(self, n) for n in self._init_names[: self.layout.n]])
        if not self.deflection_limit > 0:
            raise ParameterError(f"deflection_limit={self.deflection_limit!r}: must be > 0")
        lay = self.layout
        bound = np.zeros(lay.n)
        for i in range(1, params.n_links + 1):
            bound[lay.xi_of_link(i)] = self.deflection_limit * params.lengths[i - 1]
        bound[lay.chi] = self.deflection_limit * params.l0
        self._deflection_bound = bound[lay.n_q:]
        # one bound per state for the kernel's check: the deflection bounds on xi, chi, else the
        # divergence limit (the failure message is then worked out by `_check_state`)
        self._bound[:] = DIVERGENCE_LIMIT
        self._bound[lay.n_q:lay.n] = np.minimum(self._deflection_bound, DIVERGENCE_LIMIT)
        self.integrator = PlantIntegrator(self.model, x_ref=np.where(np.arange(x0.size) < self.layout.n_q, x0, 0.0),
                                          substep_fraction=self.substep_fraction,
                                          compiled=None if self.compiled_kernels else False)
        kernel = self.integrator.kernel
        if self.compiled_kernels and kernel is None:
            self.log(f"{self.instance_name}: {self.integrator.kernel_note}", Fmi2Status.warning)
        self._kernel = None if kernel is None else (
            kernel._rk4_step, kernel._sp, self.y.ctypes.data, self.u.ctypes.data, self._bound.ctypes.data,
            self._scratch.ctypes.data)

    def _reset_state(self):
        self.y[:] = [getattr(self, n) for n in self._init_names]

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
        if not np.all(np.abs(y) < DIVERGENCE_LIMIT):
            bad = int(np.argmax(~(np.abs(y) < DIVERGENCE_LIMIT)))
            names = self.layout.names()
            name = names[bad] if bad < len(names) else "d" + names[bad - len(names)]
            raise StepFailure(f"plant state diverged: {name}={float(y[bad])!r} at t={t + h} "
                              f"(communication step {h} too large for the closed loop?)")
        flex = np.abs(y[self.layout.n_q:self.layout.n])
        if np.any(flex > self._deflection_bound):
            j = int(np.argmax(flex / self._deflection_bound))
            name = self.layout.names()[self.layout.n_q + j]
            raise StepFailure(f"{name}={y[self.layout.n_q + j]:.4g} m at t={t + h:.9g}: beyond the small-deflection "
                              f"bound {self._deflection_bound[j]:.3g} m (deflection_limit x length); the closed "
                              f"loop has diverged (communication step {h} too large?)")

    def _energy(self):
        N = self.layout.n
        return self.model.energy(self.y[:N], self.y[N:])

    def _momentum(self):
        N = self.layout.n
        return self.model.angular_momentum(self.y[:N], self.y[N:])
