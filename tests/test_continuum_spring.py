"""The substrate spring in series (``MaxwellParams.k0``): numeric growth against analytic.

The particle model tethers each cell to an anchor by a spring k0; the anchors drift at
the quasi-static velocity. Within (Ẽ/(k0 ρ0))^(1/2) and 1/(α k0) the continuum's pure
drag is wrong (docs/fitting.md, "Cross-validation of the routes"). These tests check the
model with the spring against the 2 × 2 linearisation written out here from the model
equations, not from the package's root formulas.
"""

import jax
import numpy as np
import pytest

import continuum as cm

cm.limit_blas_threads(1)

PPW = cm.DEFAULT_POINTS_PER_WAVELENGTH


def _dx(q, ppw=PPW):
    return 2 * np.pi / (np.asarray(q) * ppw)


def _eigen_rates(q, E, C, alpha, rho0, sp, k0, D=0.0):
    """Eigenvalues of the linearised (σ̂, ρ̂) system, from the equations
    s σ̂ = Ẽ iq v̂ − C̃(σ̂ − σ*'ρ̂),  s ρ̂ = −ρ0 iq v̂ − D q² ρ̂,
    (1 + ℓ²q²) v̂ = iq σ̂/α̃ − iq C̃(σ̂ − σ*'ρ̂)/(k0 ρ0),  ℓ² = Ẽ/(k0 ρ0)."""
    out = []
    for qq in np.atleast_1d(q):
        den = 1.0 + E / (k0 * rho0) * qq**2
        # iq v̂ = (−q²/den) [(1/α̃ − C̃/(k0ρ0)) σ̂ + (C̃σ*'/(k0ρ0)) ρ̂]
        a_s = -(qq**2) / den * (1.0 / alpha - C / (k0 * rho0))
        a_r = -(qq**2) / den * (C * sp / (k0 * rho0))
        m = np.array([[E * a_s - C, E * a_r + C * sp], [-rho0 * a_s, -rho0 * a_r - D * qq**2]])
        ev = np.linalg.eigvals(m)
        out.append(sorted(ev.real, reverse=True))
    return np.asarray(out).T


@pytest.mark.parametrize(
    "kw",
    [dict(k0=5.0), dict(k0=0.5, D_rho=0.02, stress_law=cm.SaturatingStress(1.5))],
    ids=["particle k0", "soft spring, diffusion, saturating"],
)
def test_spring_relation_is_the_linearised_model(kw):
    p = cm.MaxwellParams(**kw)
    q = np.array([1e-2, 0.3, 1.0, 3.0, 30.0])
    sp = float(p.dsigma_star(p.rho0))
    want = _eigen_rates(q, 10.0, 5 / 6, 10.0, 1.0, sp, kw["k0"], kw.get("D_rho", 0.0))
    got = np.asarray(cm.dispersion_relation(q, p))
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-15)
    # the product of the roots is the quasi-static one with α̃ → α̃(1 + Ẽq²/(ρ0k0)): the
    # drag law the particle layer shows (docs/bridge.md)
    if "D_rho" not in kw:
        ell2 = 10.0 / kw["k0"]
        det = -(5 / 6) * sp * q**2 / (10.0 * (1 + ell2 * q**2))
        np.testing.assert_allclose(got[0] * got[1], det, rtol=1e-9)
    # a stiff spring is the paper's drag
    stiff = np.asarray(cm.dispersion_relation(q, p.replace(k0=1e10)))
    qs = np.asarray(cm.dispersion_relation(q, p.replace(k0=None)))
    np.testing.assert_allclose(stiff[0], qs[0], rtol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("bc", ["periodic", "noflux"])
def test_spring_numeric_growth_matches_semi_discrete_and_continuous(bc):
    """The simulated modes (tangent-linear diffrax runs of the very rhs that solve uses)
    against the semi-discrete relation (exact, rtol 1e-6) and the continuous one (1e-3).
    A spring term left out of the face velocity's right-hand side (the C̃/(k0ρ0) part)
    moves the rates by ~1e-2 and fails."""
    p = cm.MaxwellParams(k0=5.0)
    q = np.array([0.03, 0.3, 1.0, 3.0])
    sp, sm = cm.measure_growth_rates(q, p, bc=bc)
    hp, hm = cm.semi_discrete_dispersion_relation(q, p, _dx(q))
    np.testing.assert_allclose(np.asarray(sp), np.asarray(hp), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(sm), np.asarray(hm), rtol=1e-6)
    cp, cmi = cm.dispersion_relation(q, p)
    np.testing.assert_allclose(np.asarray(sp), np.asarray(cp), rtol=1e-3)
    np.testing.assert_allclose(np.asarray(sm), np.asarray(cmi), rtol=1e-3)
    # the spring bounds the fast branch by the anchor relaxation rate k0ρ0/α̃ (+ C̃ at most)
    assert np.all(np.asarray(sm) > -(5.0 / 10.0 + 5 / 6))


def test_spring_needs_a_non_imex_solver_and_a_valid_k0():
    with pytest.raises(ValueError, match="k0=-1.0 is invalid"):
        cm.MaxwellParams(k0=-1.0)
    p = cm.MaxwellParams(k0=5.0)
    rho = 1.0 + 0.01 * np.cos(np.linspace(0, 2 * np.pi, 32, endpoint=False))
    with pytest.raises(ValueError, match="k0 .*needs a non-IMEX solver"):
        cm.solve(p, rho, 2.0 * rho, t_end=0.1, length=10.0, solver="kencarp4")


def test_spring_solve_conserves_mass_and_gradients_are_finite():
    """A no-flux band with the spring: Σρ dx conserved to rounding, and a finite
    derivative with respect to k0 (the tridiagonal solve differentiates)."""
    x = (np.arange(32) + 0.5) * 20.0 / 32
    rho = 1e-3 + 0.5 * (np.tanh((x - 6.0) / 0.5) - np.tanh((x - 14.0) / 0.5))

    def mass_and_width(k0):
        p = cm.MaxwellParams(k0=k0)
        sol = cm.solve(
            p, rho, 0.0 * rho, t_end=1.0, length=20.0, bc="noflux", ts=[0.0, 1.0], solver="tsit5"
        )
        r = sol.rho
        return r[-1].sum(), (r[-1] > 0.5).sum() * 1.0, jax.numpy.sum(r[-1] ** 2)

    m, _, _ = mass_and_width(5.0)
    assert abs(float(m) - rho.sum()) < 1e-10 * rho.sum()
    g = jax.grad(lambda k: mass_and_width(k)[2])(5.0)
    assert np.isfinite(float(g)) and float(g) != 0.0
