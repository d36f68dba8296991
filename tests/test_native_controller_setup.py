"""fmus/native/rigid_fit.c, slow_setup.c and fast_setup.c (the controllers' set-up in C) against
what controllers/compiled.py packs from the Python controllers (SlowController: the nominal
rigid model's fit, the fuzzy centres and widths, the exact-update constants; FastController:
the slow-manifold fit, 1/eps, 1/eps^2, 1/diag(K~)) and FastController's hold_spectral_radius /
largest_stable_step. Every native value comes from the native chain (plant_setup.c's tensors,
plant/kernel.c's M and c, the fits here), nothing of the numpy model.

Tolerances and why:
- the fits (K0, Kc, Ks; the manifold's coefficients): 1e-12 of the fit's largest coefficient
  (the rigid fit's; each of the manifold's two parts, M and c, on its own; entries that vanish
  in exact arithmetic, like all of Ks, come out as rounding). Both fits are exact (the basis
  spans the functions) and well conditioned least squares, but on other samples (numpy's PCG64
  against splitmix64 here) and by another method (SVD against Householder QR), on M and c that
  agree to ~1e-15: measured at most 1.7e-15 (rigid), 1.5e-15 (manifold);
- the centres, widths, step constants, 1/eps, 1/eps^2, 1/diag(K~): exactly (the same IEEE
  operations in the same order, the same libm functions), from the same inputs; the last three
  from plant_setup.c's stiffness diagonal to 1e-14 (that diagonal agrees to 1e-15: the cantilever
  roots; tests/test_native_plant_setup.py);
- hold_spectral_radius, on 30 holds from 1 us to 0.1 s: 5e-14 relative up to the largest stable
  step, 3e-12 beyond. expm here is a degree-6 Pade approximant on the matrix scaled to norm 1/2
  and squared back (scipy: degree 13, its own scaling), and the radius here ||Phi^p||^(1/p)
  (numpy: the eigenvalues); the squarings amplify both sides' rounding as the hold grows:
  measured at most 1.5e-14 up to the stable step (the discrete design), 1.05e-12 at 0.1 s (400
  times the paper's stable step, radius 2.7);
- largest_stable_step: 1e-12 relative (the same scan and bisection; a decision could differ only
  where the spectral radius is within ~1e-14 of 1, then by at most rtol = 1e-3): measured equal
  to the last bit in all five configurations.
"""
import numpy as np
import pytest

from controllers.dsc import SlowController, SlowControllerParameters
from controllers.lqr import FastController, FastControllerParameters
from plant.parameters import PlantParameters

from . import native_loader as nl
from .test_kernels import PLANTS

try:
    nl.library()
except Exception as exc:
    pytest.skip(f"native sources not compiled here: {exc}", allow_module_level=True)


def _rel(a, b):
    b = np.asarray(b)
    return float(np.max(np.abs(np.asarray(a) - b)) / max(np.max(np.abs(b)), 1e-300))


SLOW_CASES = {
    "paper": SlowControllerParameters(),
    "other factors and rules": SlowControllerParameters(nominal_mass_factor=1.3, nominal_inertia_factor=0.7, n_rules=7,
                                                        fuzzy_centre_min=-1.5, fuzzy_centre_max=3.25, fuzzy_widths=0.4),
    "one rule": SlowControllerParameters(n_rules=1),
    "two rules, equal ends": SlowControllerParameters(n_rules=2, fuzzy_centre_min=0.5, fuzzy_centre_max=0.5),
    "hubs": SlowControllerParameters(plant=PLANTS["hubs and damping"]),
    "three links": SlowControllerParameters(plant=PLANTS["three links, one rigid"]),
    "one link": SlowControllerParameters(plant=PLANTS["one link"]),
}


@pytest.mark.parametrize("name", list(SLOW_CASES))
def test_slow_controller_constants_match_what_compiled_packs(name):
    p = SLOW_CASES[name]
    ctrl = SlowController(p)
    rigid, basis = ctrl.rigid, ctrl.basis
    nominal = nl.nominal_plant(p.plant, p.nominal_mass_factor, p.nominal_inertia_factor)
    ref = p.nominal_plant
    for k, v in nominal.items():
        assert v == getattr(ref, k), k                      # the same products
    native = nl.plant_setup(PlantParameters(modes=p.plant.modes, modal_damping=p.plant.modal_damping, **nominal))
    code, S, K0, Kc, Ks, res = nl.rigid_fit(native)
    assert code == 0 and res < 1e-12
    assert S.tolist() == rigid._S.tolist()
    scale = max(np.max(np.abs(rigid._K0)), np.max(np.abs(rigid._Kc)), np.max(np.abs(rigid._Ks)))
    for mine, theirs in ((K0, rigid._K0), (Kc, rigid._Kc), (Ks, rigid._Ks)):    # (Ks vanishes: M_ss is even)
        assert np.max(np.abs(mine - theirs)) < 1e-12 * scale
    n1 = ctrl.n_q
    code, centres, inv2w2 = nl.fuzzy_centres(p.n_rules, p.fuzzy_centre_min, p.fuzzy_centre_max, 4 * n1, p.fuzzy_widths)
    assert code == 0
    assert centres.tolist() == basis.centres.tolist() and inv2w2.tolist() == basis._inv2w2.tolist()
    for h in (0.0, 1e-9, 5e-5, 1e-3, 0.0123, 1.0, 1e3):
        assert nl.slow_step_constants(p.eta2, p.lambda1, p.lambda2, h).tolist() == list(ctrl._step_constants(h)), h


def test_equal_rates_take_the_series_branch():
    """_int_exp's two branches (d < 1e-8: the series) exactly, lambda = 1/eta2 included."""
    p = SlowControllerParameters(eta2=0.5, lambda1=2.0, lambda2=2.0 + 1e-12)
    ctrl = SlowController(p)
    for h in (1e-3, 1.0):
        assert nl.slow_step_constants(p.eta2, p.lambda1, p.lambda2, h).tolist() == list(ctrl._step_constants(h))


FAST_CASES = {
    "paper": FastControllerParameters(),
    "discrete": FastControllerParameters(design="discrete"),
    "hubs and damping": FastControllerParameters(plant=PLANTS["hubs and damping"]),
    "three links": FastControllerParameters(plant=PLANTS["three links, one rigid"], q_design=(-0.5, 1.0, 0.5, 0.25)),
    "one link": FastControllerParameters(plant=PLANTS["one link"], q_design=(0.3, 0.9)),
}


@pytest.fixture(scope="module", params=list(FAST_CASES))
def fast(request):
    p = FAST_CASES[request.param]
    return p, FastController(p)


def test_fast_controller_constants_and_manifold(fast):
    p, ctrl = fast
    native = nl.plant_setup(p.plant)
    man = ctrl.manifold
    code, coef, res = nl.manifold_fit(native)
    assert code == 0 and res < 1e-12
    nM = man.N * man.n_q
    assert _rel(coef[:, :nM], man._coef[:, :nM]) < 1e-12
    assert _rel(coef[:, nM:], man._coef[:, nM:]) < 1e-12
    code, eps, inv_eps, inv_eps2, inv_kt = nl.fast_constants(ctrl.model._k_diag, man.n_q)     # the same operations
    assert code == 0
    assert (eps, inv_eps, inv_eps2) == (ctrl.eps, ctrl._inv_eps, ctrl._inv_eps2)
    assert inv_kt.tolist() == ctrl._inv_Ktilde.tolist()
    native_constants = nl.fast_constants(native["k_diag"], man.n_q)         # on the native stiffness
    assert _rel(native_constants[1:4], (ctrl.eps, ctrl._inv_eps, ctrl._inv_eps2)) < 1e-14
    assert _rel(native_constants[4], ctrl._inv_Ktilde) < 1e-14


def test_hold_spectral_radius_and_largest_stable_step(fast):
    p, ctrl = fast
    fs = ctrl.fast_subsystem
    top = ctrl.largest_stable_step()
    for h in np.geomspace(1e-6, 0.1, 30):
        mine = nl.hold_spectral_radius(fs.A, fs.B, ctrl.eps, ctrl.K, h)
        theirs = ctrl.hold_spectral_radius(h)
        assert abs(mine - theirs) <= (5e-14 if h <= top else 3e-12) * theirs, (h, mine, theirs)
    mine, theirs = nl.largest_stable_step(fs.A, fs.B, ctrl.eps, ctrl.K), ctrl.largest_stable_step()
    assert abs(mine - theirs) <= 1e-12 * theirs, (mine, theirs)
    # the ends of the scan: a range that is all stable, and one that starts unstable
    assert nl.largest_stable_step(fs.A, fs.B, ctrl.eps, ctrl.K, 1e-7, top / 2) == top / 2 == \
        ctrl.largest_stable_step(1e-7, top / 2)
    assert nl.largest_stable_step(fs.A, fs.B, ctrl.eps, ctrl.K, 2 * top, 1.0) == 0.0 == \
        ctrl.largest_stable_step(2 * top, 1.0)


def test_fit_refusals():
    lib = nl.library()
    native = nl.plant_setup(PlantParameters())
    fn, ctx, _keep = nl._mass_callback(native)
    work = np.zeros(10)
    assert lib.sr_rigid_fit(0, 8, fn, ctx, nl.ctypes.c_ulonglong(1), None, None, None, None, nl._ptr(work)) == 1
    assert lib.sr_manifold_fit(3, 2, fn, ctx, nl.ctypes.c_ulonglong(1), None, None, nl._ptr(work)) == 1
    assert lib.sr_fast_constants(8, 3, nl._ptr(np.array([0, 0, 0, 1, 1, 0.0, 1, 1])), None, None, None, None) == 1
