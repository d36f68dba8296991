"""Fixed-step integration of the plant over one communication step (inputs held).

Classical RK4 on y = [x; x'] with a substep derived from the highest natural frequency of the
model linearized at the configuration where the integrator is set up:

    h_sub <= SUBSTEP_FRACTION / omega_max,   n_sub = ceil(h / h_sub).

Why RK4 and this fraction: the stiff part of the plant is its top vibration mode (504 rad/s in
the paper configuration, carried mostly by the nearly massless cantilever joint). RK4's phase
error per unit time for an oscillator is about omega (omega h)^4 / 120, and the global error
scales as h^4. Measured (paper configuration, a smooth torque sampled at 1 ms): positions and
velocities against solve_ivp (DOP853, rtol 1e-11) over 2 s, max over all states; and the
work-energy balance |E(20) - E(0) - W| / |W| over 20 s (W the work of the held torques). The
20 s trajectory is chaotic (initial states 1e-12 rad apart end O(1) apart), so the balance is
a spread: the median and the maximum over 8 such neighbouring trajectories:

    fraction   substeps per 1 ms   position error   velocity error   energy balance, 20 s
                                                                     median     max
    0.050      13                  2.2e-10          1.2e-7           1.2e-6     3.7e-6
    0.040      16                  9.6e-11          5.0e-8           2.4e-7     1.5e-6
    0.035      18                  6.0e-11          3.1e-8           3.7e-8     1.5e-7   <- default
    0.030      21                  3.2e-11          1.6e-8           4.9e-8     1.2e-7

The energy balance is the binding requirement (1e-6 on every trajectory): 0.035 meets it with
a factor 6.7 on the worst of the eight and keeps the states 3000 (velocities) and 16000
(positions) times below their 1e-4 / 1e-6 bounds, for any communication step (tested from
20 us to 10 ms). (0.05, the earlier default, met it on one trajectory by luck: 5.5e-7 there,
3.7e-6 on a neighbour.) A 50 us step stays one substep (h_max = 56 us at 504 rad/s).
"""
from __future__ import annotations

import math

import numpy as np

from .compiled import CompiledPlant, library
from .model import SpaceRobotModel

SUBSTEP_FRACTION = 0.035
# The top frequency moves with the relative joint angles (paper configuration: 502 rad/s at
# q(0), 538 rad/s with the arm straight); the margin keeps omega h <= SUBSTEP_FRACTION over that range.
FREQUENCY_MARGIN = 1.25
# The substep count of one communication step is a C int in the kernel (plant/kernel.c).
MAX_SUBSTEPS = 2 ** 31 - 1


class PlantIntegrator:
    """Advances y = [x; x'] over [t, t + h] with torques held constant.

    compiled: None uses the compiled kernel (plant/kernel.c) when one is available, True
    requires it, False always uses numpy (`step_numpy`, the reference the kernel is tested
    against). `kernel` is the CompiledPlant in use, or None.
    """

    def __init__(self, model: SpaceRobotModel, x_ref=None, substep_fraction: float = SUBSTEP_FRACTION,
                 compiled: bool | None = None):
        self.model = model
        self.N = model.layout.n
        omega_max = float(np.max(model.natural_frequencies(x_ref)))
        # Rigid-only models (no modes, infinite stiffness) still need a finite substep.
        self.omega_max = FREQUENCY_MARGIN * max(omega_max, 1.0)
        self.h_max = substep_fraction / self.omega_max
        self.kernel = None
        self.kernel_note = "numpy path (not requested)"
        if compiled is not False:
            lib, self.kernel_note = library()
            if lib is not None:
                self.kernel = CompiledPlant(model, lib)
            elif compiled:
                raise RuntimeError(f"compiled plant kernel requested but not available: {self.kernel_note}")
        self._h_sub = (None, 1)

    def substeps(self, h: float) -> int:
        if h == self._h_sub[0]:
            return self._h_sub[1]
        n = max(1, math.ceil(h / self.h_max - 1e-9))
        if n > MAX_SUBSTEPS:
            raise ValueError(f"communication step {h!r} needs {n} RK4 substeps of {self.h_max:.3g} s "
                             f"(substep_fraction), more than the kernel's {MAX_SUBSTEPS}: use a smaller step")
        self._h_sub = (h, n)
        return n

    def _f(self, y, tau):
        N = self.N
        a = self.model.accelerations(y[:N], y[N:], tau)
        return np.concatenate((y[N:], a))

    def step(self, y, tau, h: float) -> np.ndarray:
        """y(t + h) from y(t) by n_sub RK4 substeps; returns a new array. Raises
        numpy.linalg.LinAlgError when the mass matrix stops being positive definite."""
        if self.kernel is None:
            return self.step_numpy(y, tau, h)
        y = np.ascontiguousarray(y, dtype=float)
        out = np.empty_like(y)
        info = self.kernel.rk4(y, np.ascontiguousarray(tau, dtype=float), h, self.substeps(h), out)
        if info:
            raise np.linalg.LinAlgError(f"mass matrix not positive definite (Cholesky pivot {info - 1})")
        return out

    def step_numpy(self, y, tau, h: float) -> np.ndarray:
        """The numpy reference of `step`."""
        n_sub = self.substeps(h)
        dt = h / n_sub
        f = self._f
        y = np.array(y, dtype=float)
        for _ in range(n_sub):
            k1 = f(y, tau)
            k2 = f(y + 0.5 * dt * k1, tau)
            k3 = f(y + 0.5 * dt * k2, tau)
            k4 = f(y + dt * k3, tau)
            y = y + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return y
