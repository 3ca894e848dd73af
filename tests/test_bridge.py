"""The layer's elastic modulus Ẽ = λ + 2μ, measured by a virtual step-strain experiment.

``elastic_modulus`` strains a layer uniaxially (ε_xx = ±1e-3, 2e-3) through its fixed band,
relaxes it with ``equilibrate`` (events, adaptation and substrate off) and reads the stress
from the window-averaged virial of the link forces, bending shear forces included.

The closed form it must reproduce is derived here independently of jaxnodule's energy
code: a hand-written NumPy energy density of the affinely strained triangular lattice
(the paper's eq. Hook and eq. Mbend, rotations relaxed), differentiated twice by finite
differences, and checked against the hand formulas

    C11 = λ + 2μ = 3√3 k/4 + √3 g/(2a²),   C12 = λ = √3 k/4 − √3 g/(2a²).

On the lattice the measurement has no statistical error: the affine state is an exact
equilibrium (every particle is a centre of inversion; mirror symmetry keeps φ = 0) and the
window spans whole lattice periods, so the line-fraction weights integrate the periodic
virial exactly. What is left is the O(ε²) = 1e-6 error of the central difference and the
solver residual (≤ 1e-8 F0 against link forces kε = 1e-2 F0): the 1e-4 tolerance is 100x
that, and far below what any of these mutants changes (g = 1 F0·d0, k = 10 F0/d0):

* virial summed over ordered particle pairs without the 1/2 (double counting): C × 2;
* the whole box (or the free region) as A instead of the window: C × ~3 (× ~1.9);
* bending shear forces left out of the virial: C11 −6.3 %, C12 +25 %;
* bending shear force with the wrong sign, or the torque g(t × u) without its shear
  force (so links no longer balance torque): C11 −12.5 %, or no equilibrium at the
  affine state;
* Hooke energy k δ² instead of k δ²/2, or k/2 in the force: C × 2 or × 1/2;
* the substrate left on with its anchors fixed: the band's strain is screened within
  ~1.6 d0, the window barely strains (C11 ≪ closed form);
* strain imposed on the band only, free particles not relaxed: window unstrained, C = 0
  (the lattice runs with ``affine_guess=False``, so the solve must carry the strain in);
* a wrong prefactor in the hand formula (e.g. λ = √3 k/2): the finite-difference check.

The paper's random layer has no closed form; its checks (3 seeds) are what is robust:
positive, linear, below the affine bound, within a factor of the lattice and link-density
estimates, and stiffer than the docs' single-chain Ẽ = k d0.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from _layers import lattice_window, triangular_layer
from scipy.optimize import minimize_scalar

import jaxnodule as jn
from jaxnodule.internal import elastic_modulus, modulus_ensemble

SQ3 = math.sqrt(3.0)


# ---------------------------------------------------------------- closed form, by hand


def _lattice_energy_density(k, g, exx, eyy, a=1.0):
    """Energy per reference area of the affinely strained triangular lattice (NumPy).

    Per particle three links, reference directions 0, 60°, 120°, rest length a, preferred
    directions t along them (stress-free). Under F = diag(1 + exx, 1 + eyy) a link turns to
    angle θ(F) and has length |F e|; all particles rotate by the same φ (uniform strain),
    chosen to minimise the energy. Paper's energy per link: k(|r_j − r_i| − ℓ)²/2 (eq. Hook)
    plus g[(1 − t_i·u_ij) + (1 − t_j·u_ji)] (eq. Mbend), with t_j = −t_i here, i.e.
    2g(1 − cos(θ − θ0 − φ)).
    """
    th0 = np.array([0.0, np.pi / 3, 2 * np.pi / 3])
    e = a * np.stack([np.cos(th0), np.sin(th0)], axis=1)
    fe = e * np.array([1 + exx, 1 + eyy])
    length = np.linalg.norm(fe, axis=1)
    th = np.arctan2(fe[:, 1], fe[:, 0])
    hooke = 0.5 * k * np.sum((length - a) ** 2)

    def bend(phi):
        return 2 * g * np.sum(1 - np.cos(th - th0 - phi))

    phi = minimize_scalar(bend, bounds=(-0.1, 0.1), method="bounded", options={"xatol": 1e-12}).x
    return (hooke + bend(phi)) / (SQ3 / 2 * a * a)


def _closed_form(k, g, a=1.0):
    return 3 * SQ3 / 4 * k + SQ3 / 2 * g / a**2, SQ3 / 4 * k - SQ3 / 2 * g / a**2


@pytest.mark.parametrize("g", [0.0, 1.0])
def test_hand_formula_is_the_lattice_energy_curvature(g):
    """The hand formulas equal the second derivatives of the lattice energy density."""
    k, h = 10.0, 1e-4
    w = lambda x, y: _lattice_energy_density(k, g, x, y)  # noqa: E731
    c11 = (w(h, 0) - 2 * w(0, 0) + w(-h, 0)) / h**2
    c12 = (w(h, h) - w(h, -h) - w(-h, h) + w(-h, -h)) / (4 * h * h)
    e11, e12 = _closed_form(k, g)
    assert c11 == pytest.approx(e11, rel=1e-5)
    assert c12 == pytest.approx(e12, rel=1e-5, abs=1e-5 * e11)


# ---------------------------------------------------------------- the lattice, measured


@pytest.fixture(scope="module")
def lattice():
    state, _ = triangular_layer()
    return state, lattice_window()


@pytest.mark.parametrize("g", [0.0, jn.Params().g])
def test_lattice_modulus_equals_closed_form(lattice, g):
    state, window = lattice
    params = jn.Params(g=g)
    res = elastic_modulus(state, params, window=window, affine_guess=False)
    e11, e12 = _closed_form(params.k, g)
    assert res.modulus == pytest.approx(e11, rel=1e-4)
    assert res.c12 == pytest.approx(e12, abs=1e-4 * e11)
    assert res.mu == pytest.approx((e11 - e12) / 2, rel=1e-4)
    # the split by energy term: springs give λ = μ = √3 k/4, bending adds μ_b = √3 g/2
    assert res.hooke.c11 == pytest.approx(3 * SQ3 / 4 * params.k, rel=1e-4)
    assert res.bending.c11 == pytest.approx(SQ3 / 2 * g, abs=1e-4 * e11)
    assert res.bending.c12 == pytest.approx(-SQ3 / 2 * g, abs=1e-4 * e11)
    assert res.repulsion.c11 == 0.0  # d_core = 0.5 < a: no overlaps
    assert res.linearity_error < 1e-2  # O(ε): 5e-4 observed
    assert res.asymmetry < 1e-6
    # the affine estimate is exact on the lattice (the window spans whole periods)
    assert res.affine.total.c11 == pytest.approx(e11, rel=1e-9)
    assert res.affine.chain_factor == pytest.approx(2 * SQ3, rel=1e-9)
    assert res.n_cells == 13 * 10
    assert res.window == window


def test_lattice_substrate_with_affine_anchors_is_unloaded(lattice):
    """Substrate on, anchors moved with the strain: the affine state stays the equilibrium."""
    state, window = lattice
    m = jn.Mechanisms(
        substrate=True,
        anchor_drift=False,
        rest_length_adaptation=False,
        noise=False,
        removal=False,
        insertion=False,
    )
    res = elastic_modulus(state, jn.Params(), window=window, mechanisms=m, affine_guess=False)
    assert res.modulus == pytest.approx(_closed_form(10.0, 1.0)[0], rel=1e-4)


def test_lattice_compressed_by_the_soft_core(lattice):
    """d_core = 1.05 a: every linked pair also overlaps, so the reference is pre-stressed.

    Hand closed form for a central pair force T(ℓ) (here T = −k_rep (d_core − a) = −2.5 F0,
    T' = k + k_rep = 60 F0/d0 for link and core together): σ = (1/A) Σ T ℓ u⊗u with the
    current area A = A0 (1 + ε) gives, per bond, C11 = T'ℓ²c_x⁴ + Tℓ c_x² c_y² and
    C12 = T'ℓ²c_x²c_y² − Tℓ c_x²c_y² − Tℓ c_y²; over the three bonds of a particle (Σ c_x⁴
    = 9/8, Σ c_x²c_y² = 3/8, Σ c_y² = 3/2) in √3/2: C11 = (2/√3)(9T'/8 + 3T/8) and
    C12 = (2/√3)(3T'/8 − 15T/8). Bending is unstressed at the reference and adds ±√3 g/2.
    Catches a soft-core virial left out, counted twice (the (N, K) neighbour rows count
    every pair twice), or taken over the reference instead of the current area.
    """
    state, window = lattice
    params = jn.Params(d_core=1.05)
    res = elastic_modulus(state, params, window=window, affine_guess=False)
    t, dt = -params.k_rep * (params.d_core - 1.0), params.k + params.k_rep
    e11 = 2 / SQ3 * (9 * dt / 8 + 3 * t / 8) + SQ3 / 2 * params.g
    e12 = 2 / SQ3 * (3 * dt / 8 - 15 * t / 8) - SQ3 / 2 * params.g
    assert res.modulus == pytest.approx(e11, rel=1e-4)
    assert res.c12 == pytest.approx(e12, rel=1e-4)
    assert res.hooke.c11 == pytest.approx(3 * SQ3 / 4 * params.k, rel=1e-4)
    assert res.repulsion.c11 == pytest.approx(2 / SQ3 * (9 * params.k_rep + 3 * t) / 8, rel=1e-4)


# ---------------------------------------------------------------- the paper's random layer


# The paper's N, in L = (N/ρ)^(1/2): the same shape (N, M, pair slots) as the 20 x 20
# lattice, so it reuses that compilation and costs less than a smaller layer would.
N_RANDOM = 400
SEEDS = (0, 1, 2)


@pytest.mark.parametrize("density", [0.7, 1.0])
def test_random_layer_modulus(density):
    """Random layers at two densities, 3 seeds (d_min = 0.8, window inset d_max = 2).

    Estimates at density ρ: the lattice closed form 3√3 k/4 + 3gρ/4 (13.5 and 13.7 F0/d0),
    the link-density estimate (3/8) k n_l⟨ℓ²⟩ (the single chain k d0 times the areal factor
    (3/8) n_l⟨ℓ²⟩ d0 that isotropic affine springs give; 1.30 for the lattice), and the
    docs' single chain Ẽ = k d0 = 10 F0. Observed (benchmarks/bridge_modulus.py, 16 seeds):
    C11 = 10.96 ± 0.14 at ρ = 0.7 and 13.45 ± 0.10 at ρ = 1 (seeds 0–2: 10.33 ± 0.19 and
    13.34 ± 0.36); C11/affine 0.78–0.91 per seed; linearity error ≤ 1.1e-3.
    """
    params = jn.Params()
    box = math.sqrt(N_RANDOM / density)
    # the seed ensemble as executor tasks (in process here; tests/test_distributed.py runs
    # tasks on Dask); the last seed is held against a direct call (catches a grid mix-up)
    results = modulus_ensemble(params, n=N_RANDOM, densities=[density], seeds=SEEDS)[0]
    direct = elastic_modulus(
        jn.init_state(seed=SEEDS[-1], n=N_RANDOM, box=box, params=params), params, box=box
    )
    assert results[-1].modulus == direct.modulus and results[0].modulus != direct.modulus
    rows = []
    for res in results:
        assert res.modulus > 0 and res.mu > 0
        assert res.linearity_error < 1e-2
        assert res.asymmetry < 5e-2
        assert res.residual <= 1e-8
        assert res.hooke.c11 > 0 and 0 < res.bending.c11 < res.hooke.c11
        # non-affine relaxation lowers the modulus below the affine bound
        assert 0.5 * res.affine.total.c11 < res.modulus < res.affine.total.c11
        rows.append((res.modulus, 0.375 * params.k * res.affine.chain_factor))
    c11, link_est = np.array(rows).T
    mean, se = c11.mean(), c11.std(ddof=1) / math.sqrt(len(c11))
    lattice = 3 * SQ3 / 4 * params.k + 0.75 * params.g * density
    print(
        f"rho={density}: C11 = {mean:.2f} ± {se:.2f} F0/d0 (lattice {lattice:.2f}, "
        f"link density {link_est.mean():.2f}, single chain k d0 = {params.k:.1f})"
    )
    assert lattice / 1.5 < mean < 1.5 * lattice
    assert 0.6 * link_est.mean() < mean < 1.2 * link_est.mean()
    if density == 1.0:
        # the docs' single-chain Ẽ = k d0 underestimates the 2D layer (13.45 ± 0.10, 16 seeds)
        assert mean > params.k
