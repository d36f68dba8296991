"""Equations of motion of the planar space robot with elastic base and flexible links.

Eq. 8:  M(x) x'' + c(x, x') + K x + D x' = [tau; 0],  x = [q; xi; chi]  (docs/conventions.md).

Derivation used here (equivalent to Eqs. 2-8, but cheap to evaluate):
Planar vectors are complex numbers, E_j = exp(i theta_j) = e_xj and i E_j = e_yj. Relative to
the base centre r0 a point at abscissa X of link i is (Eq. 2)

    w_i(X) = P_i + X E_i + sigma_i(X) i E_i,   P_i = (l0 + chi) E_0 + sum_{0<j<i} l_j E_j,

i.e. w_i(X) = sum_b f_b(X) W_b(x) with the basis f = [1, X, phi_1..phi_k] of `shapes.py`.
Its velocity is w_i' = sum_b f_b(X) C_b(x) x', with complex Jacobian rows C_b:
    d/dq_m  (m <= i):  i (W_b - [b = 1] P_m)       (rotation about joint m; P_0 = 0)
    d/dchi          :  E_0 for b = 1
    d/dxi_ik        :  i E_i for b = phi_k.
The centre of mass stays at the origin (Eqs. 3-4): r0 = -(m . W) / M_tot. Substituting into
Eq. 6 gives T = 1/2 J0 q0'^2 + 1/2 sum_hubs J_h theta_i'^2 + 1/2 |w'|_S^2 - |m . w'|^2 / (2 M_tot),
hence
    M = Re(C^H S C) - Re(g^H g) / M_tot + rotational part,     g = m^T C,
    c = Re(C^H S d) - Re(g^H (m . d)) / M_tot,
with d_b = (d/dt)^2 W_b at x'' = 0 (the velocity-product accelerations). S and m are the shape
integrals: after set-up, no integral over X is evaluated again.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.linalg import lapack

from .parameters import PlantParameters, StateLayout
from .shapes import LinkShapes


@lru_cache(maxsize=8)
def _leggauss(n: int):
    return np.polynomial.legendre.leggauss(n)


class SpaceRobotModel:
    """The plant model for any n >= 1 links and k_i >= 0 modes per link (pure numpy)."""

    def __init__(self, params: PlantParameters | None = None):
        self.params = p = params if params is not None else PlantParameters()
        self.layout = lay = StateLayout(p.modes)
        n, N = p.n_links, lay.n
        self.links = [LinkShapes(p.lengths[i], p.rho[i], p.EI[i], p.modes[i],
                                 cantilever=(i == n - 1), hub_mass=p.hub_mass[i]) for i in range(n)]
        nb = sum(2 + k for k in p.modes)
        self.n_basis = nb

        S = np.zeros((nb, nb))
        m = np.zeros(nb)
        row_one, row_x, row_phi, phi_link, phi_col = [], [], [], [], []
        r = 0
        for i, (link, k) in enumerate(zip(self.links, p.modes), start=1):
            S[r:r + 2 + k, r:r + 2 + k] = link.gram
            m[r:r + 2 + k] = link.moment
            row_one.append(r)
            row_x.append(r + 1)
            row_phi += list(range(r + 2, r + 2 + k))
            phi_link += [i] * k
            phi_col += list(range(lay.xi_of_link(i).start, lay.xi_of_link(i).stop))
            r += 2 + k
        self.S, self.m = S, m
        self.total_mass = p.m0 + sum(link.moment[0] for link in self.links)
        self._row_one = np.array(row_one)
        self._row_x = np.array(row_x)
        self._row_phi = np.array(row_phi, dtype=int)
        self._phi_link = np.array(phi_link, dtype=int)
        self._phi_col = np.array(phi_col, dtype=int)
        links = np.arange(1, n + 1)
        cols = np.arange(n + 1)
        # theta_i = q0 + .. + qi depends on q_m for m <= i.
        self._mask_pivot = (cols[None, :] < links[:, None]).astype(float)       # row 1_i, q_m, m < i
        self._mask_rot = (cols[None, :] <= links[:, None]).astype(float)        # rows X_i, q_m, m <= i
        self._mask_rot_phi = self._mask_rot[self._phi_link - 1] if len(phi_link) else np.zeros((0, n + 1))
        self._lengths = np.array((p.l0,) + tuple(p.lengths[:-1]))              # L_0 .. L_{n-1}

        # Rotational inertias: J0 on theta_0 = q0, hub inertias on theta_i.
        R = np.zeros((N, N))
        R[0, 0] = p.J0
        for i in range(1, n + 1):
            a = (cols <= i).astype(float)
            R[:n + 1, :n + 1] += p.hub_inertia[i - 1] * np.outer(a, a)
        self._rotational = R

        K = np.zeros((N, N))
        for i, link in enumerate(self.links, start=1):
            s = lay.xi_of_link(i)
            K[s, s] = link.stiffness
        K[lay.chi, lay.chi] = p.k_chi
        self.K = K
        self._build_feature_tensors()
        # Modal damping 2 zeta sqrt(K_jj M0_jj) on the flexible coordinates (zero by default).
        M0 = self.mass_matrix(np.zeros(N))
        dvec = np.zeros(N)
        kd = np.diag(K)[lay.delta]
        dvec[lay.delta] = 2.0 * np.asarray(p.modal_damping) * np.sqrt(kd * np.diag(M0)[lay.delta])
        self.damping = np.diag(dvec)
        self._has_damping = bool(np.any(dvec))
        self._k_diag = np.diag(K).copy()
        self._d_diag = dvec

    # ------------------------------------------------------------------ kinematics
    def _kinematics(self, x):
        """Angles, unit vectors E_j, joint positions P_j (relative to base centre) and rows C."""
        p, lay = self.params, self.layout
        n = p.n_links
        q = x[:n + 1]
        theta = np.cumsum(q)
        E = np.exp(1j * theta)
        L = self._lengths.copy()
        L[0] += x[lay.chi]
        LE = L * E[:n]
        P = np.empty(n + 1, dtype=complex)     # P_0 = 0 (base centre) .. P_n = O_n
        P[0] = 0.0
        np.cumsum(LE, out=P[1:])
        xi = x[lay.xi]

        C = np.zeros((self.n_basis, lay.n), dtype=complex)
        C[self._row_one, :n + 1] = 1j * (P[1:, None] - P[None, :]) * self._mask_pivot
        C[self._row_one, lay.chi] = E[0]
        C[self._row_x, :n + 1] = (1j * E[1:])[:, None] * self._mask_rot
        if self._row_phi.size:
            Ephi = E[self._phi_link]
            C[self._row_phi, :n + 1] = (-xi * Ephi)[:, None] * self._mask_rot_phi
            C[self._row_phi, self._phi_col] = 1j * Ephi
        return theta, E, L, LE, P, C

    def _velocity_products(self, x, v, E, L, LE):
        """d_b = (d/dt)^2 W_b with x'' = 0; v of shape (N,) or (N, B) -> (nb,) or (nb, B)."""
        lay = self.layout
        n = self.params.n_links
        dtheta = np.cumsum(v[:n + 1], axis=0)
        batch = v.shape[1:]
        d = np.empty((self.n_basis,) + batch, dtype=complex)
        ex = (slice(None),) + (None,) * len(batch)
        dth2 = dtheta**2
        cum = np.cumsum(LE[ex] * dth2[:n], axis=0)            # sum_{j<i} L_j theta_j'^2 E_j
        d[self._row_one] = 2j * v[lay.chi] * dtheta[0] * E[0] - cum
        d[self._row_x] = -dth2[1:] * E[1:][ex]
        if self._row_phi.size:
            dth_phi = dtheta[self._phi_link]
            Ephi = E[self._phi_link][ex]
            xi = x[lay.xi][ex]
            d[self._row_phi] = (-2.0 * v[lay.xi] * dth_phi - 1j * xi * dth_phi**2) * Ephi
        return d

    # ------------------------------------------------------------------ feature tensors
    def _build_feature_tensors(self):
        """Fold the state dependence of the Jacobian rows into a few complex "features".

        C(x) = sum_f F_f(x) A_f with F = [E_0 .. E_n, xi_1 E_(link 1) .. xi_r E_(link r), chi E_0]
        and constant A_f (read off the row formulas of the module docstring). Then
            M(x) = Re(sum_fg conj(F_f) F_g T_fg) + R,
            T_fg = A_f^H S A_g - (m^T A_f)^H (m^T A_g) / M_tot,
        a single small matrix product per evaluation. The feature order matches x[n+1:], so
        the scalar factors of F are [1 .. 1, x[n+1:]].
        """
        p, lay = self.params, self.layout
        n, N, nb = p.n_links, lay.n, self.n_basis
        nf = n + 1 + lay.n_xi + 1
        f_angle = np.concatenate([np.arange(n + 1), self._phi_link, [0]]).astype(int)
        A = np.zeros((nf, nb, N), dtype=complex)
        f_chi = nf - 1
        lengths = self._lengths
        for i in range(1, n + 1):
            r1, rx = self._row_one[i - 1], self._row_x[i - 1]
            for m in range(i):                      # C[1_i, q_m] = i sum_{m<=j<i} L_j E_j
                for j in range(m, i):
                    A[j, r1, m] += 1j * lengths[j]
                if m == 0:
                    A[f_chi, r1, 0] += 1j          # the chi part of L_0
            A[0, r1, lay.chi] += 1.0               # C[1_i, chi] = E_0
            for m in range(i + 1):
                A[i, rx, m] += 1j                  # C[X_i, q_m] = i E_i
        for r, (row, link, col) in enumerate(zip(self._row_phi, self._phi_link, self._phi_col)):
            for m in range(link + 1):
                A[n + 1 + r, row, m] += -1.0       # C[phi_r, q_m] = -xi_r E_link
            A[link, row, col] += 1j                # C[phi_r, xi_r] = i E_link
        mA = np.einsum("b,fbj->fj", self.m, A)
        SA = np.einsum("ab,gbj->gaj", self.S, A)
        T = np.einsum("fai,gaj->fgij", A.conj(), SA) - np.einsum("fi,gj->fgij", mA.conj(), mA) / self.total_mass
        self._nf = nf
        self._f_angle = f_angle
        self._T_mass = T.reshape(nf * nf, N * N)
        # Real forms for the hot path: Re(w @ T) = w.view(float) @ T_mass_real (rows interleave
        # Re T and -Im T), avoiding complex products where only the real part is needed.
        T_mass_real = np.empty((2 * nf * nf, N * N))
        T_mass_real[0::2] = self._T_mass.real
        T_mass_real[1::2] = -self._T_mass.imag
        self._T_mass_real = T_mass_real
        # (T_fg + T_fg^T) v gives both Mdot v and the gradient of v^T M v in one product;
        # stored so that v @ _T_sym_real, viewed as complex, is that product.
        T_sym = (T + T.transpose(0, 1, 3, 2)).reshape(nf * nf * N, N)
        self._T_sym = T_sym
        self._T_sym_real = np.ascontiguousarray(T_sym.T).view(np.float64)
        cols = np.arange(N)
        self._feature_rot_mask = ((cols[None, :] <= f_angle[:, None]) & (cols[None, :] <= n)).astype(float)
        self._scal = np.ones(nf)
        self._delta_rows = np.arange(n + 1, nf)      # dF_f / d x_(n+1+r) = E_angle(f)

    def _features(self, x, v):
        """F, its Jacobian J_F = dF/dx (nf, N) and F' = J_F v (used off the hot path)."""
        n1 = self.layout.n_q
        mask = self._feature_rot_mask
        Ef = np.exp(1j * (mask @ x))               # E of each feature's angle
        self._scal[n1:] = x[n1:]
        F = Ef * self._scal
        iF = 1j * F
        J = iF[:, None] * mask
        J[self._delta_rows, self._delta_rows] = Ef[n1:]
        Fdot = iF * (mask @ v)
        Fdot[n1:] += Ef[n1:] * v[n1:]
        return F, J, Fdot

    # ------------------------------------------------------------------ dynamics
    def mass_matrix(self, x) -> np.ndarray:
        """M(x), symmetric positive definite (Eq. 8)."""
        x = np.asarray(x, dtype=float)
        n1 = self.layout.n_q
        E = np.exp(1j * np.cumsum(x[:n1]))
        scal = np.concatenate([np.ones(n1), x[n1:]])
        F = E[self._f_angle] * scal
        N = self.layout.n
        return (np.outer(F.conj(), F).ravel() @ self._T_mass).real.reshape(N, N) + self._rotational

    def mass_and_velocity_terms(self, x, v):
        """M(x) and c(x, x') = Mdot x' - 1/2 d(x'^T M x')/dx (Lagrange, Eq. 8): the hot path.

        With the feature form of M: Mdot = Z + Z^T, Z = Re(sum conj(F_f) F'_g T_fg), and
        1/2 d(v^T M v)/dx_i = Re(sum conj(F_f) Q_fg dF_g/dx_i), Q_fg = v^T T_fg v. The Jacobian
        dF/dx is never formed: it is i F times the rotation mask plus E on the delta diagonal.
        """
        N, nf, n1 = self.layout.n, self._nf, self.layout.n_q
        mask = self._feature_rot_mask
        Ef = np.exp(1j * (mask @ x))
        scal = self._scal
        scal[n1:] = x[n1:]
        F = Ef * scal
        iF = 1j * F
        Fdot = iF * (mask @ v)
        Fdot[n1:] += Ef[n1:] * v[n1:]
        Fc = F.conj()
        M = (np.outer(Fc, F).ravel().view(np.float64) @ self._T_mass_real).reshape(N, N)
        M += self._rotational
        Y = (v @ self._T_sym_real).view(np.complex128).reshape(nf * nf, N)
        u = Fc @ (0.5 * (Y @ v)).reshape(nf, nf)
        c = (np.outer(Fc, Fdot).ravel() @ Y).real
        c -= ((u * iF) @ mask).real
        c[n1:] -= (u[n1:] * Ef[n1:]).real
        return M, c

    def velocity_terms(self, x, v) -> np.ndarray:
        """c(x, x'): Coriolis and centrifugal terms of Eq. 8."""
        return self.mass_and_velocity_terms(np.asarray(x, float), np.asarray(v, float))[1]

    def coriolis_matrix(self, x, v) -> np.ndarray:
        """h(x, x') from Christoffel symbols: h_ij = sum_k 1/2 (dM_ij/dx_k + dM_ik/dx_j
        - dM_jk/dx_i) v_k, so that h v = c and Mdot - 2 h is skew-symmetric."""
        x = np.asarray(x, dtype=float)
        v = np.asarray(v, dtype=float)
        N, nf = self.layout.n, self._nf
        F, J, Fdot = self._features(x, v)
        Fc = F.conj()
        T3 = self._T_mass.reshape(nf, nf, N, N)
        Z = np.einsum("f,g,fgij->ij", Fc, Fdot, T3).real
        Y = (self._T_sym @ v).reshape(nf, nf, N)
        X = (np.tensordot(Fc, Y, axes=1).T @ J).real          # X_ij = (dM/dx_j v)_i
        return 0.5 * (Z + Z.T + X - X.T)

    def mass_matrix_rows(self, x) -> np.ndarray:
        """M(x) from the Jacobian rows C directly (the module docstring's formula). Slower;
        kept as an independent check of the feature-tensor form used on the hot path."""
        C = self._kinematics(np.asarray(x, dtype=float))[-1]
        SC = self.S @ C
        g = self.m @ C
        return (C.conj().T @ SC).real - np.outer(g.conj(), g).real / self.total_mass + self._rotational

    def velocity_terms_rows(self, x, v) -> np.ndarray:
        """c(x, x') from the rows C and velocity-product accelerations d (independent check)."""
        x = np.asarray(x, dtype=float)
        v = np.asarray(v, dtype=float)
        theta, E, L, LE, P, C = self._kinematics(x)
        d = self._velocity_products(x, v, E, L, LE)
        g = self.m @ C
        return (C.conj().T @ (self.S @ d)).real - (g.conj() * (self.m @ d)).real / self.total_mass

    def accelerations(self, x, v, tau) -> np.ndarray:
        """x'' from Eq. 8 for torques tau = [tau0 .. taun]."""
        x = np.asarray(x, dtype=float)
        v = np.asarray(v, dtype=float)
        M, c = self.mass_and_velocity_terms(x, v)
        rhs = -c - self._k_diag * x
        if self._has_damping:
            rhs -= self._d_diag * v
        rhs[: self.layout.n_q] += tau
        # M is SPD: Cholesky solve through LAPACK directly (scipy's wrappers add ~10 us of checks).
        _, a, info = lapack.dposv(M, rhs, overwrite_a=True, overwrite_b=True)
        if info != 0:
            raise np.linalg.LinAlgError(f"mass matrix not positive definite (dposv info={info}) at x={x!r}")
        return a

    def rhs(self, t, y, tau) -> np.ndarray:
        """First-order form y = [x; x'] for ODE solvers; tau held constant."""
        N = self.layout.n
        return np.concatenate((y[N:], self.accelerations(y[:N], y[N:], tau)))

    # ------------------------------------------------------------------ invariants
    def kinetic_energy(self, x, v) -> float:
        v = np.asarray(v, dtype=float)
        return 0.5 * v @ self.mass_matrix(x) @ v

    def potential_energy(self, x) -> float:
        x = np.asarray(x, dtype=float)
        return 0.5 * x @ self.K @ x

    def energy(self, x, v) -> float:
        """Total energy T + U (Eqs. 6-7)."""
        return self.kinetic_energy(x, v) + self.potential_energy(x)

    def angular_momentum(self, x, v) -> float:
        """Angular momentum about the system centre of mass, computed from the mass
        distribution directly (not from M), so that it checks the equations of motion."""
        x = np.asarray(x, dtype=float)
        v = np.asarray(v, dtype=float)
        theta, E, L, LE, P, C = self._kinematics(x)
        W = self._basis_positions(x, E, P)
        V = C @ v
        r0 = -(self.m @ W) / self.total_mass
        dr0 = -(self.m @ V) / self.total_mass
        # sum over all mass of cross(r, r') = Im(conj(r) r'), r = r0 + sum_b f_b W_b.
        z = (self.total_mass * np.conj(r0) * dr0 + np.conj(r0) * (self.m @ V)
             + np.conj(self.m @ W) * dr0 + W.conj() @ self.S @ V)
        dtheta = np.cumsum(v[: self.layout.n_q])
        spin = self.params.J0 * v[0] + np.dot(self.params.hub_inertia, dtheta[1:])
        return float(z.imag + spin)

    def _basis_positions(self, x, E, P):
        W = np.zeros(self.n_basis, dtype=complex)
        W[self._row_one] = P[1:]
        W[self._row_x] = E[1:]
        if self._row_phi.size:
            W[self._row_phi] = 1j * x[self.layout.xi] * E[self._phi_link]
        return W

    # ------------------------------------------------------------------ geometry
    def centre_of_mass(self, x, n_points: int = 400) -> np.ndarray:
        """System centre of mass by direct quadrature of Eq. 3 (independent of the shape
        integrals; trapezoid-free Gauss rule on each link)."""
        x = np.asarray(x, dtype=float)
        pos = self.positions(x, n_points=n_points, gauss=True)
        total = self.params.m0 * pos["base"]
        for i, link in enumerate(self.links):
            pts, w = pos["links"][i], pos["weights"][i]
            total = total + link.rho * (w @ pts) + self.params.hub_mass[i] * pos["joints"][i]
        return total / self.total_mass

    def positions(self, x, n_points: int = 21, gauss: bool = False) -> dict:
        """Points for plotting: base centre, joints O_1..O_n, points along each link, tip."""
        x = np.asarray(x, dtype=float)
        lay = self.layout
        theta, E, L, LE, P, C = self._kinematics(x)
        r0c = -(self.m @ self._basis_positions(x, E, P)) / self.total_mass
        out = {"base": np.array([r0c.real, r0c.imag]), "joints": [], "links": [], "weights": []}
        for i, link in enumerate(self.links, start=1):
            if gauss:
                Xg, wg = _leggauss(n_points)
                X, w = 0.5 * link.length * (Xg + 1), 0.5 * link.length * wg
            else:
                X, w = np.linspace(0.0, link.length, n_points), None
            sigma = x[lay.xi_of_link(i)] @ link.shapes_at(X) if link.k else np.zeros_like(X)
            pts = r0c + P[i] + (X + 1j * sigma) * E[i]
            out["joints"].append(np.array([(r0c + P[i]).real, (r0c + P[i]).imag]))
            out["links"].append(np.column_stack([pts.real, pts.imag]))
            out["weights"].append(w)
        tip = out["links"][-1][-1] if not gauss else None
        out["tip"] = tip
        return out

    def natural_frequencies(self, x=None) -> np.ndarray:
        """Undamped natural frequencies (rad/s) of the model linearized about x at rest,
        ascending; the rigid-body (zero) modes are included as zeros."""
        from scipy.linalg import eigh
        x = np.zeros(self.layout.n) if x is None else np.asarray(x, dtype=float)
        lam = eigh(self.K, self.mass_matrix(x), eigvals_only=True)
        return np.sqrt(np.clip(lam, 0.0, None))
