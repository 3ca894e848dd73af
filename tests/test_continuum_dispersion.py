"""Analytic and semi-discrete dispersion relations of the continuum model (no ODE solves)."""

from decimal import Decimal, getcontext

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import continuum as cm
from continuum import Grid, rhs

Q = np.logspace(-6, 3, 37)

PARAM_SETS = {
    "bridge": dict(),
    "stiff": dict(E=1e3, C=1.0, alpha=1.0, rho0=2.0, F_star=1.0),
    "weak": dict(F_star=1e-3),
    "soft": dict(E=0.1, C=3.0, alpha=0.5, rho0=0.7, F_star=4.0),
}


def _decimal_rates(q, E, C, alpha, rho0, sp, D):
    """Textbook quadratic formula in 50-digit decimal arithmetic (independent reference)."""
    getcontext().prec = 50
    q, E, C, alpha, rho0, sp, D = (Decimal(float(v)) for v in (q, E, C, alpha, rho0, sp, D))
    q2 = q * q
    b = C + E * q2 / alpha
    a = C * sp * rho0 / alpha
    B = b + D * q2
    c = q2 * (D * b - a)
    r = (B * B - 4 * c).sqrt()
    return float((-B + r) / 2), float((-B - r) / 2)


def _reference(q, p, sp=None, D=0.0):
    sp = float(p.F_star) if sp is None else sp
    out = [
        _decimal_rates(qq, float(p.E), float(p.C), float(p.alpha), float(p.rho0), sp, D) for qq in q
    ]
    return np.array([o[0] for o in out]), np.array([o[1] for o in out])


@pytest.mark.parametrize("name", sorted(PARAM_SETS))
def test_float64_matches_50_digit_reference(name):
    p = cm.MaxwellParams(**PARAM_SETS[name])
    sp, sm = cm.dispersion_relation(jnp.asarray(Q), p)
    rp, rm = _reference(Q, p)
    assert np.all(np.asarray(sp) > 0) and np.all(np.asarray(sm) < 0)
    np.testing.assert_allclose(np.asarray(sp), rp, rtol=8 * np.finfo(np.float64).eps, atol=0)
    np.testing.assert_allclose(np.asarray(sm), rm, rtol=8 * np.finfo(np.float64).eps, atol=0)


def test_naive_formula_would_lose_digits():
    # Guards the point of the stable form: the textbook root is wrong at small q.
    p = cm.MaxwellParams()
    q = 1e-6
    b = float(p.C) + float(p.E) * q**2 / float(p.alpha)
    a = float(p.C) * float(p.F_star) * float(p.rho0) / float(p.alpha)
    naive = 0.5 * (-b + np.sqrt(b * b + 4 * a * q * q))
    ref, _ = _reference([q], p)
    stable, _ = cm.dispersion_relation(q, p)
    assert abs(naive / ref[0] - 1) > 1e-6
    assert abs(float(stable) / ref[0] - 1) < 1e-15


@pytest.mark.parametrize("name", sorted(PARAM_SETS))
def test_float32_exact_to_a_few_ulps(name):
    p32 = cm.MaxwellParams(**PARAM_SETS[name]).astype(jnp.float32)
    q32 = jnp.asarray(Q, jnp.float32)
    sp, sm = cm.dispersion_relation(q32, p32)
    assert sp.dtype == jnp.float32 and sm.dtype == jnp.float32
    # Reference from the float32-rounded inputs, in 50-digit arithmetic.
    rp, rm = _reference(np.asarray(q32, np.float64), p32)
    ulp = np.finfo(np.float32).eps
    np.testing.assert_allclose(np.asarray(sp, np.float64), rp, rtol=6 * ulp, atol=0)
    np.testing.assert_allclose(np.asarray(sm, np.float64), rm, rtol=6 * ulp, atol=0)


def test_extended_relation_with_diffusion_and_saturation_matches_reference():
    law = cm.SaturatingStress(rho_sat=1.5)
    p = cm.MaxwellParams(D_rho=0.05, stress_law=law)
    spr = float(p.F_star) / (1 + float(p.rho0) / 1.5) ** 2  # σ*'(ρ0) by hand
    assert float(p.dsigma_star(p.rho0)) == pytest.approx(spr, rel=1e-15)
    sp, sm = cm.dispersion_relation(jnp.asarray(Q), p)
    rp, rm = _reference(Q, p, sp=spr, D=0.05)
    # Near the cut-off s+ crosses 0; compare relative to the rate scale there.
    scale = np.maximum(np.abs(rp), np.abs(rm) * 1e-12)
    assert np.all(np.abs(np.asarray(sp) - rp) <= 1e-14 * scale + 1e-15 * np.abs(rm))
    np.testing.assert_allclose(np.asarray(sm), rm, rtol=1e-14)


def test_diffusion_gives_a_cutoff_and_saturation_lowers_rates():
    base = cm.MaxwellParams()
    q = jnp.logspace(-2, 3, 200)
    s0, _ = cm.dispersion_relation(q, base)
    assert np.all(np.asarray(s0) > 0)  # unconditional instability, no cut-off
    D = 0.01
    sd, _ = cm.dispersion_relation(q, base.replace(D_rho=D))
    # q_c² = C̃(σ*'ρ0 − Dα̃)/(DẼ), derived in docs/continuum.md.
    qc = np.sqrt(float(base.C) * (float(base.F_star) * 1.0 - D * float(base.alpha)) / (D * 10.0))
    qn = np.asarray(q)
    assert np.all(np.asarray(sd)[qn < 0.99 * qc] > 0) and np.all(np.asarray(sd)[qn > 1.01 * qc] < 0)
    # Fully stable when Dα̃ > σ*'ρ0.
    sstab, _ = cm.dispersion_relation(q, base.replace(D_rho=0.3))
    assert np.all(np.asarray(sstab) < 0)
    ss, _ = cm.dispersion_relation(q, base.replace(stress_law=cm.SaturatingStress(1.0)))
    assert np.all(np.asarray(ss) < np.asarray(s0)) and np.all(np.asarray(ss) > 0)


def test_plateau_limit():
    for kw in PARAM_SETS.values():
        p = cm.MaxwellParams(**kw)
        sp, _ = cm.dispersion_relation(1e8, p)
        expect = float(p.C) * float(p.F_star) * float(p.rho0) / float(p.E)
        assert float(sp) == pytest.approx(expect, rel=1e-6)
        assert float(cm.growth_rate_plateau(p)) == pytest.approx(expect, rel=1e-14)


def test_dimensional_consistency_under_change_of_units():
    # Lengths ×λ, times ×τ, forces ×φ: every rate must scale as 1/τ.
    lam, tau, phi = 3.7, 0.23, 11.0
    p = cm.MaxwellParams(E=2.0, C=0.7, alpha=1.3, rho0=1.1, F_star=0.9, D_rho=0.02)
    pu = cm.MaxwellParams(
        E=2.0 * phi,
        C=0.7 / tau,
        alpha=1.3 * phi * tau / lam**2,
        rho0=1.1 / lam,
        F_star=0.9 * phi * lam,
        D_rho=0.02 * lam**2 / tau,
    )
    q = jnp.logspace(-3, 2, 11)
    sp, sm = cm.dispersion_relation(q, p)
    spu, smu = cm.dispersion_relation(q / lam, pu)
    np.testing.assert_allclose(np.asarray(spu), np.asarray(sp) / tau, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(smu), np.asarray(sm) / tau, rtol=1e-12)


def _jacobian_eigs(p, n, length, bc):
    grid = Grid(n, length, bc)
    rho = jnp.full((n,), p.rho0)
    y0 = (rho, p.sigma_star(rho))
    J = jax.jacfwd(lambda y: rhs(0.0, y, (p, grid)))(y0)
    M = np.block(
        [[np.asarray(J[0][0]), np.asarray(J[0][1])], [np.asarray(J[1][0]), np.asarray(J[1][1])]]
    )
    return np.sort(np.linalg.eigvals(M).real), grid.dx


@pytest.mark.parametrize("bc", ["periodic", "noflux"])
@pytest.mark.parametrize(
    "kw",
    [dict(), dict(E=1e2, alpha=0.5), dict(D_rho=0.05), dict(stress_law=cm.SaturatingStress(2.0))],
)
def test_semi_discrete_relation_is_exact_spectrum_of_discrete_linearisation(bc, kw):
    p = cm.MaxwellParams(**kw)
    n, length = 24, 7.0
    eigs, dx = _jacobian_eigs(p, n, length, bc)
    if bc == "periodic":
        k = np.concatenate([np.arange(0, n // 2 + 1), np.arange(1, (n + 1) // 2)])
        q = 2 * np.pi * k / length
    else:
        q = np.pi * np.arange(n) / length
    sp, sm = cm.semi_discrete_dispersion_relation(jnp.asarray(q), p, dx)
    pred = np.sort(np.concatenate([np.asarray(sp), np.asarray(sm)]))
    scale = np.max(np.abs(pred))
    np.testing.assert_allclose(eigs, pred, rtol=1e-10, atol=1e-12 * scale)
    # ... and it differs from the continuous relation by O((q dx)²), not exactly.
    cp, _ = cm.dispersion_relation(jnp.asarray(q[1:3]), p)
    assert np.all(np.abs(np.asarray(sp)[1:3] / np.asarray(cp) - 1) > 1e-6)


@pytest.mark.parametrize(
    "kw, name",
    [
        (dict(E=-1.0), "E"),
        (dict(C=0.0), "C"),
        (dict(alpha=0.0), "alpha"),
        (dict(alpha=-2.0), "alpha"),
        (dict(rho0=-1.0), "rho0"),
        (dict(F_star=np.nan), "F_star"),
        (dict(D_rho=-0.1), "D_rho"),
    ],
)
def test_bad_parameters_raise_naming_the_parameter(kw, name):
    with pytest.raises(ValueError, match=name):
        cm.MaxwellParams(**kw)


def test_unknown_replace_name_lists_valid_ones():
    with pytest.raises(ValueError, match="valid names are E, C, alpha"):
        cm.MaxwellParams().replace(Estar=1.0)


def test_saturating_law_validation():
    with pytest.raises(ValueError, match="rho_sat"):
        cm.SaturatingStress(rho_sat=0.0)
