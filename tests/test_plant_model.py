"""Pure-model tests of plant/ (Eqs. 1-8): closed forms, residuals and invariants.

Each tolerance is stated with its reason. Random states use fixed seeds.
"""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from plant import ParameterError, PlantParameters, SpaceRobotModel, table1
from plant.shapes import cantilever_roots
from plant.singular_perturbation import RigidModel

RNG = np.random.default_rng(20261214)


@pytest.fixture(scope="module")
def model():
    return SpaceRobotModel()


def random_state(model, rng, scale_q=1.5, scale_delta=0.05, scale_v=1.0):
    lay = model.layout
    x = np.zeros(lay.n)
    x[lay.q] = rng.uniform(-scale_q, scale_q, lay.n_q) * np.pi / 2
    x[lay.delta] = rng.normal(0.0, scale_delta, lay.n - lay.n_q)
    v = rng.normal(0.0, scale_v, lay.n)
    v[lay.delta] *= 0.1
    return x, v


def test_table1_defaults_and_layout(model):
    p = model.params
    assert p.lengths == table1.LINK_LENGTHS and p.m0 == table1.M0 and p.modes == (2, 2)
    assert model.layout.names() == ["q0", "q1", "q2", "xi1_1", "xi1_2", "xi2_1", "xi2_2", "chi"]


def test_mass_matrix_symmetric_positive_definite(model):
    rng = np.random.default_rng(1)
    for _ in range(50):
        x, _ = random_state(model, rng)
        M = model.mass_matrix(x)
        # Symmetric to round-off: M is assembled as Re(F^H T F) with T Hermitian-symmetric.
        assert np.max(np.abs(M - M.T)) <= 1e-13 * np.max(np.abs(M))
        assert np.linalg.eigvalsh(M).min() > 0.0


def test_feature_form_equals_row_form(model):
    """The hot-path (feature tensor) M and c equal the direct Jacobian-row formulas."""
    rng = np.random.default_rng(2)
    for _ in range(20):
        x, v = random_state(model, rng)
        M, c = model.mass_and_velocity_terms(x, v)
        # Two algebraically identical assemblies: agreement to ~100 ulp of the entries.
        assert np.allclose(M, model.mass_matrix_rows(x), rtol=0, atol=1e-12 * np.abs(M).max())
        c_rows = model.velocity_terms_rows(x, v)
        assert np.allclose(c, c_rows, rtol=0, atol=1e-12 * max(1.0, np.abs(c_rows).max()))


def _derivative(f, h=1e-3):
    """Fourth-order central difference of f(s) at s = 0: truncation ~h^4 |f^(5)| / 30 ~ 1e-13 |M|,
    round-off ~ 1e-16 |M| / h ~ 1e-13 |M| (M is trigonometric in the angles, entries up to ~50)."""
    return (8 * (f(h) - f(-h)) - (f(2 * h) - f(-2 * h))) / (12 * h)


def _dM_dx(model, x):
    N = x.size
    out = np.empty((N, N, N))
    for k in range(N):
        e = np.zeros(N)
        e[k] = 1.0
        out[:, :, k] = _derivative(lambda s: model.mass_matrix(x + s * e))
    return out


def test_velocity_terms_follow_from_lagrange(model):
    """c_i = sum_jk (dM_ij/dx_k - 1/2 dM_jk/dx_i) v_j v_k, with dM by finite differences."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        x, v = random_state(model, rng)
        dM = _dM_dx(model, x)
        c_fd = np.einsum("ijk,j,k->i", dM, v, v) - 0.5 * np.einsum("jki,j,k->i", dM, v, v)
        # finite-difference error ~1e-12 of |M| |v|^2 (see _derivative); |M| ~ 50, |v| ~ 3
        assert np.allclose(model.velocity_terms(x, v), c_fd, rtol=0, atol=1e-9)


def test_rigid_coriolis_skew_symmetry(model):
    """M_ss' - 2 h_ss is skew-symmetric (Christoffel form, needed by the DSC proof, Eq. 44)."""
    rigid = RigidModel(model)
    rng = np.random.default_rng(4)
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, 3)
        dq = rng.normal(0, 1, 3)
        Mdot = _derivative(lambda s: rigid.M_ss(q + s * dq))
        S = Mdot - 2 * rigid.h_ss(q, dq)
        # Mdot by the fourth-order difference: ~1e-11 absolute error; the skew part is O(0.1).
        assert np.max(np.abs(S + S.T)) < 1e-9
        assert np.max(np.abs(S)) > 1e-3       # not trivially zero


@pytest.mark.parametrize("T", [1.0, pytest.param(10.0, marks=pytest.mark.slow)])
def test_energy_conserved_without_torque(model, T):
    """tau = 0, no damping: T + U constant to 1e-8 relative over 1 s (quick) and 10 s (slow)
    (DOP853, rtol 1e-12)."""
    rng = np.random.default_rng(5)
    x, v = random_state(model, rng, scale_delta=0.01, scale_v=0.5)
    y0 = np.concatenate([x, v])
    tau = np.zeros(3)
    sol = solve_ivp(model.rhs, (0, T), y0, method="DOP853", rtol=1e-12, atol=1e-12, args=(tau,),
                    dense_output=False, t_eval=np.linspace(0, T, 21))
    assert sol.success
    N = model.layout.n
    E = np.array([model.energy(y[:N], y[N:]) for y in sol.y.T])
    drift = np.max(np.abs(E - E[0])) / abs(E[0])
    assert drift < 1e-8, drift
    assert np.max(np.abs(sol.y[N:, -1])) > 0.01      # it really moved


@pytest.mark.parametrize("T", [0.4, pytest.param(2.0, marks=pytest.mark.slow)])
def test_angular_momentum(model, T):
    """About the centre of mass: conserved with tau0 = 0 and arbitrary joint torques; its
    rate equals tau0 otherwise (no external force, only the base torque is external); over
    0.4 s (quick) and 2 s (slow)."""
    rng = np.random.default_rng(6)
    x, v = random_state(model, rng, scale_delta=0.01, scale_v=0.5)
    y0 = np.concatenate([x, v])
    N = model.layout.n
    for tau in (np.array([0.0, 3.0, -2.0]), np.array([1.5, 3.0, -2.0])):
        sol = solve_ivp(model.rhs, (0, T), y0, method="DOP853", rtol=1e-12, atol=1e-12, args=(tau,),
                        t_eval=np.linspace(0, T, 11))
        H = np.array([model.angular_momentum(y[:N], y[N:]) for y in sol.y.T])
        expected = H[0] + tau[0] * sol.t
        # Integration error of the tight solver: ~1e-10 of the momentum scale.
        scale = max(1.0, np.abs(H).max())
        assert np.max(np.abs(H - expected)) < 1e-8 * scale


def test_angular_momentum_equals_generalized_momentum(model):
    """The direct sum of r x r' over the mass equals (M x')_0, the momentum conjugate to q0."""
    rng = np.random.default_rng(7)
    for _ in range(10):
        x, v = random_state(model, rng)
        assert np.isclose(model.angular_momentum(x, v), (model.mass_matrix(x) @ v)[0], rtol=1e-12, atol=1e-12)


def test_centre_of_mass_at_origin(model):
    """Eq. 3 with r_c = 0, by an independent 400-point Gauss rule over the links."""
    rng = np.random.default_rng(8)
    for _ in range(20):
        x, _ = random_state(model, rng, scale_delta=0.1)
        com = model.centre_of_mass(x)
        assert np.linalg.norm(com) < 1e-12 * model.total_mass


def test_cantilever_frequencies():
    """One cantilever link on a base that cannot move (huge mass, inertia, spring) with its joint
    held by a huge hub inertia: the natural frequencies are those of a clamped-free
    Euler-Bernoulli beam, (b_j l)^2 sqrt(EI / (rho l^4)). The assumed modes are its exact
    eigenfunctions, so the only error is the coupling to the 1e9-times-heavier supports."""
    big = 1e9
    length, rho, EI = 1.0, 1.1, 50.0
    p = PlantParameters(lengths=(length,), rho=(rho,), EI=(EI,), modes=(4,), m0=big, J0=big, k_chi=big,
                        hub_inertia=(big,))
    omega = SpaceRobotModel(p).natural_frequencies()
    exact = cantilever_roots(4) ** 2 * np.sqrt(EI / (rho * length**4))
    found = np.array([omega[np.argmin(np.abs(omega - w))] for w in exact])
    assert np.max(np.abs(found / exact - 1)) < 1e-6


def test_paper_configuration_frequencies(model):
    """Regression of the measured facts the controller design rests on: top frequency about
    504 rad/s at q_d, cantilever joint effective inertia about 1.6e-3 kg m^2 with modes free."""
    x = np.zeros(8)
    x[:3] = table1.Q_DESIRED
    omega = model.natural_frequencies(x)
    assert 500 < omega.max() < 510
    assert 1.5e-3 < 1.0 / np.linalg.inv(model.mass_matrix(x))[2, 2] < 1.7e-3


def _torque(t):
    """Smooth torque profile, zero with zero rate at t = 0 so no mode is kicked."""
    ramp = 1.0 - np.exp(-((t / 0.2) ** 2))
    return ramp * np.array([2.0 * np.sin(1.3 * t), 1.0 * np.cos(0.7 * t), 0.3 * np.sin(2.1 * t)])


def test_rigid_limit():
    """Stiff links and spring reproduce the rigid-model motion: the q error falls with the
    stiffness (quasi-static deflection ~ load / stiffness)."""
    rigid = RigidModel(SpaceRobotModel())
    q0 = np.array(table1.Q_INITIAL)

    def rigid_rhs(t, y):
        q, dq = y[:3], y[3:]
        M, h = rigid.M_h(q, dq)
        return np.concatenate([dq, np.linalg.solve(M, _torque(t) - h @ dq)])

    T = 1.0
    ref = solve_ivp(rigid_rhs, (0, T), np.concatenate([q0, np.zeros(3)]), method="DOP853", rtol=1e-11, atol=1e-11)
    errors = []
    for scale in (1e2, 1e4):
        p = PlantParameters(EI=tuple(e * scale for e in table1.EI), k_chi=table1.K_CHI * scale)
        m = SpaceRobotModel(p)
        y0 = np.zeros(16)
        y0[:3] = q0
        sol = solve_ivp(lambda t, y: m.rhs(t, y, _torque(t)), (0, T), y0, method="Radau", rtol=1e-9, atol=1e-11)
        errors.append(np.max(np.abs(sol.y[:3, -1] - ref.y[:3, -1])))
    assert errors[1] < 1e-4, errors
    assert errors[1] < errors[0] / 10, errors


@pytest.mark.parametrize("field,value", [
    ("m0", 0.0), ("J0", -1.0), ("k_chi", 0.0), ("l0", -1.0), ("lengths", (1.5, 0.0)),
    ("rho", (3.5, -1.0)), ("EI", (0.0, 50.0)), ("modes", (2, -1)), ("modes", (2, 1.5)),
    ("hub_inertia", (-0.1, 0.0)), ("m0", float("nan")), ("lengths", ()),
])
def test_invalid_parameters_name_the_field(field, value):
    with pytest.raises(ParameterError, match=field.rstrip("s") if field == "lengths" else field):
        PlantParameters(**{field: value})


def test_other_sizes():
    """Any n >= 1 and k_i >= 0: shapes and invariants hold for 1, 3 links, 0 and 3 modes."""
    rng = np.random.default_rng(9)
    for modes in [(0,), (3,), (1, 0, 2), (0, 0)]:
        m = SpaceRobotModel(PlantParameters.for_structure(modes))
        x, v = random_state(m, rng)
        M, c = m.mass_and_velocity_terms(x, v)
        assert np.linalg.eigvalsh(M).min() > 0
        assert np.allclose(M, m.mass_matrix_rows(x), atol=1e-12 * np.abs(M).max())
        assert np.allclose(c, m.velocity_terms_rows(x, v), atol=1e-11 * max(1, np.abs(c).max()))
        assert np.isclose(m.angular_momentum(x, v), (M @ v)[0], rtol=1e-12, atol=1e-12)
