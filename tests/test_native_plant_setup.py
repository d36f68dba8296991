"""fmus/native/plant_setup.c (the plant's set-up in C) against plant/shapes.py, plant/model.py
and the structural nonzeros plant/compiled.py packs, for the four plant configurations of
tests/test_kernels.py.

Tolerances and why: the same formulas term by term; the shape integrals sum up to 100 Gauss
terms in another order than numpy's BLAS, on nodes and weights that agree with numpy's leggauss
to a few ulps: measured at most 1.1e-15 relative (to each array's largest entry); held to
1e-14. The structure (which T_fg entries are nonzero, the pairs, f_angle) exactly; the roots
of 1 + cos s cosh s to 1e-15 (bisection to the last bit against brentq at xtol 1e-15); the
Gauss-Legendre weights to 1e-13 up to order 100, 5e-13 at 160 (two formulas; see the test).
"""
import numpy as np
import pytest

from plant.compiled import CompiledPlant, library
from plant.model import SpaceRobotModel
from plant.parameters import PlantParameters
from plant.shapes import cantilever_roots, mode_shapes

from . import native_loader as nl
from .test_kernels import PLANTS

try:
    nl.library()
except Exception as exc:
    pytest.skip(f"native sources not compiled here: {exc}", allow_module_level=True)

TOL = 1e-14


def _rel(a, b):
    b = np.asarray(b)
    return float(np.max(np.abs(np.asarray(a) - b)) / max(np.max(np.abs(b)), 1e-300))


def test_cantilever_roots_and_gauss_legendre():
    lib = nl.library()
    r = np.zeros(12)
    lib.sr_cantilever_roots(12, nl._ptr(r))
    assert _rel(r, cantilever_roots(12)) < 1e-15
    for order in (1, 2, 5, 64, 100, 160):
        x, w = np.zeros(order), np.zeros(order)
        assert lib.sr_leggauss(order, nl._ptr(x), nl._ptr(w)) == 0
        xr, wr = np.polynomial.legendre.leggauss(order)
        # weights: numpy's come from the normalized product P_(n-1) P_n' at the nodes, ours from
        # 2 / ((1 - x^2) P_n'^2); they differ by up to 4.4e-14 relative at order 64 (the shape
        # integrals' order for up to 4 modes), 2.1e-13 at order 160 (which is closer to the exact
        # weights is not measured here)
        assert np.max(np.abs(x - xr)) < 1e-15 and _rel(w, wr) < (1e-13 if order <= 100 else 5e-13), order


@pytest.mark.parametrize("cantilever", [False, True])
@pytest.mark.parametrize("derivative", [0, 2])
def test_mode_shapes(cantilever, derivative):
    lib = nl.library()
    k, L = 6, 1.3
    X = np.linspace(0.0, L, 57)
    roots = cantilever_roots(k)
    out = np.zeros((k, X.size))
    assert lib.sr_mode_shapes(X.size, nl._ptr(X), nl.ctypes.c_double(L), k, int(cantilever), derivative,
                              nl._ptr(roots), nl._ptr(out)) == 0
    assert _rel(out, mode_shapes(X, L, k, cantilever, derivative)) < TOL


@pytest.mark.parametrize("name", list(PLANTS))
def test_setup_matches_numpy_model(name):
    params = PLANTS[name]
    s = nl.plant_setup(params)
    model = SpaceRobotModel(params)
    assert s["code"] == 0
    N, nf = model.layout.n, model._nf
    assert (s["dims"].N, s["dims"].nf, s["dims"].nb) == (N, nf, model.n_basis)
    assert _rel(s["S"], model.S) < TOL and _rel(s["m"], model.m) < TOL
    assert abs(s["total_mass"] - model.total_mass) <= TOL * model.total_mass
    assert _rel(s["R"], model._rotational) < TOL
    assert _rel(s["k_diag"], model._k_diag) < TOL
    assert s["has_damping"] == model._has_damping
    assert (_rel(s["d_diag"], model._d_diag) < TOL) if model._has_damping else not np.any(s["d_diag"])
    T = model._T_mass.reshape(nf, nf, N, N)
    scale = np.max(np.abs(T))
    assert np.max(np.abs(s["Tr"] - T.real)) < TOL * scale and np.max(np.abs(s["Ti"] - T.imag)) < TOL * scale


@pytest.mark.parametrize("name", list(PLANTS))
def test_structural_nonzeros_match_compiled_plant(name):
    """The arrays plant/compiled.py hands to plant/kernel.c, made in C."""
    lib, why = library()
    if lib is None:
        pytest.skip(why)
    params = PLANTS[name]
    s = nl.plant_setup(params)
    ref = CompiledPlant(SpaceRobotModel(params), lib)._arrays
    for key in ("f_angle", "pair_f", "pair_g", "pair_start", "ij"):
        assert np.array_equal(s[key], ref[key]), key
    assert _rel(s["nz_r"], ref["Tr"]) < TOL and _rel(s["nz_i"], ref["Ti"]) < TOL


@pytest.mark.parametrize("name", list(PLANTS))
def test_kernel_on_native_setup_gives_the_models_mass_matrix(name):
    params = PLANTS[name]
    s = nl.plant_setup(params)
    model = SpaceRobotModel(params)
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = rng.normal(size=model.layout.n)
        x[model.layout.n_q:] *= 0.05
        assert _rel(nl.mass_matrix(s, x), model.mass_matrix(x)) < 1e-13
