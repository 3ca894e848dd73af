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


def _decimal_roots(q, E, C, alpha, rho0, sp, D):
    """Both roots by the textbook quadratic formula in decimal arithmetic, with enough
    digits that its cancellation (−B + r, about 2·log10 q digits lost at large q) leaves
    40; for complex roots, their common real part (extensile laws, a < 0)."""
    getcontext().prec = 50 + 4 * max(0, int(np.log10(max(float(q), 1.0))))
    q, E, C, alpha, rho0, sp, D = (Decimal(float(v)) for v in (q, E, C, alpha, rho0, sp, D))
    q2 = q * q
    b = C + E * q2 / alpha
    a = C * sp * rho0 / alpha
    B = b + D * q2
    disc = B * B - 4 * q2 * (D * b - a)
    if disc < 0:
        return float(-B / 2), float(-B / 2)
    r = disc.sqrt()
    return float((-B + r) / 2), float((-B - r) / 2)


# Regimes the bridge's parameters never reach, each a different branch of the stable
# formula: no elasticity (the roots grow like sqrt(a) q and never plateau), extensile laws
# (F* < 0: a < 0, complex roots), and Ẽ/α̃ = D (b − Dq² = C̃ for every q).
EXTREME_SETS = {
    "no-elasticity": dict(E=0.0),
    "no-elasticity-extensile": dict(E=0.0, F_star=-1.0),
    "no-elasticity-no-tension": dict(E=0.0, F_star=0.0),
    "no-elasticity-diffusive": dict(E=0.0, D_rho=0.05),
    "extensile": dict(F_star=-1.0),
    "extensile-diffusive": dict(F_star=-2.0, D_rho=0.05),
    "extensile-balanced": dict(E=2.0, alpha=4.0, F_star=-1.0, D_rho=0.5),
}
Q_WIDE = np.concatenate([[0.0], np.logspace(-6, 300, 69)])


@pytest.mark.parametrize("name", sorted(EXTREME_SETS))
def test_extreme_regimes_match_50_digit_roots_up_to_q_1e300(name):
    # Catches: the s+ scale that underflowed the O(q) term for Ẽ = 0 (s+ = 0, s− = NaN at
    # q > 1e154), a discriminant formed as a square (overflow), the complex test on the
    # wrong sign of a, and s− scaled back by 0·inf. Where the true root overflows, the
    # reference is ±inf too (float(Decimal) of a number beyond the float64 range).
    p = cm.MaxwellParams(**EXTREME_SETS[name])
    D = 0.0 if p.D_rho is None else float(p.D_rho)
    ref = [_decimal_roots(q, p.E, p.C, p.alpha, p.rho0, p.dsigma_star(p.rho0), D) for q in Q_WIDE]
    sp, sm = cm.dispersion_relation(jnp.asarray(Q_WIDE), p)
    for got, want in ((sp, [r[0] for r in ref]), (sm, [r[1] for r in ref])):
        got, want = np.asarray(got), np.asarray(want)
        assert not np.any(np.isnan(got))
        np.testing.assert_allclose(got, want, rtol=16 * np.finfo(np.float64).eps, atol=0)


@pytest.mark.parametrize(
    "kw, s_plus, s_minus",
    [
        # Ẽ > 0, D = 0: s+ plateaus at C̃σ*'ρ0/Ẽ (negative for F* < 0), s− → −inf
        (dict(), "plateau", -np.inf),
        (dict(F_star=-1.0), "plateau", -np.inf),
        # Ẽ = D = 0: s± = ±sqrt(a) q for a > 0; roots 0 and −C̃ for a = 0 at every q;
        # complex with real part −C̃/2 for a < 0
        (dict(E=0.0), np.inf, -np.inf),
        (dict(E=0.0, F_star=0.0), 0.0, "-C"),
        (dict(E=0.0, F_star=-1.0), "-C/2", "-C/2"),
        # D > 0: both roots → −inf, real or complex (Ẽ/α̃ = D)
        (dict(D_rho=0.05), -np.inf, -np.inf),
        (dict(E=2.0, alpha=4.0, F_star=-1.0, D_rho=0.5), -np.inf, -np.inf),
    ],
)
def test_limits_at_infinite_q(kw, s_plus, s_minus):
    p = cm.MaxwellParams(**kw)
    named = {
        "plateau": lambda: float(p.C) * float(p.F_star) * float(p.rho0) / float(p.E),
        "-C": lambda: -float(p.C),
        "-C/2": lambda: -0.5 * float(p.C),
    }
    sp, sm = cm.dispersion_relation(jnp.inf, p)
    for got, want in ((sp, s_plus), (sm, s_minus)):
        want = named[want]() if isinstance(want, str) else want
        assert float(got) == pytest.approx(want, rel=1e-14), (kw, float(got), want)


def test_integer_wavenumbers_are_promoted_to_the_parameters_float_dtype():
    p = cm.MaxwellParams()
    sp_i, sm_i = cm.dispersion_relation(jnp.arange(5), p)
    sp_f, sm_f = cm.dispersion_relation(jnp.arange(5, dtype=jnp.float64), p)
    assert sp_i.dtype == jnp.float64 and sm_i.dtype == jnp.float64
    np.testing.assert_array_equal(np.asarray(sp_i), np.asarray(sp_f))
    np.testing.assert_array_equal(np.asarray(sm_i), np.asarray(sm_f))


def test_plateau_is_minus_infinity_with_any_diffusion_and_finite_without():
    p = cm.MaxwellParams()
    expect = float(p.C) * float(p.F_star) * float(p.rho0) / float(p.E)
    assert float(cm.growth_rate_plateau(p.replace(D_rho=0.0))) == pytest.approx(expect, 1e-14)
    assert float(cm.growth_rate_plateau(p.replace(D_rho=1e-9))) == -np.inf


def _quadratic_partials(s, q, p, D):
    """∂P/∂θ of P(s) = s² + s(b + Dq²) + q²(Db − a), b = C + Eq²/α, a = C F* ρ0/α
    (linear law), by hand: with dP = 0, ds/dθ = −(∂P/∂θ)/(∂P/∂s)."""
    E, C, al, rho0, F = (float(v) for v in (p.E, p.C, p.alpha, p.rho0, p.F_star))
    b, a = C + E * q * q / al, C * F * rho0 / al
    return {
        "s": 2 * s + b + D * q * q,
        "q": s * (2 * E * q / al + 2 * D * q) + 2 * q * (D * b - a) + q**2 * D * 2 * E * q / al,
        "E": s * q * q / al + q**2 * D * q * q / al,
        "C": s + q**2 * (D - F * rho0 / al),
        "alpha": -s * E * q * q / al**2 + q**2 * (-D * E * q * q / al**2 + C * F * rho0 / al**2),
        "F_star": -(q**2) * C * rho0 / al,
        "rho0": -(q**2) * C * F / al,
        "D_rho": s * q * q + q**2 * b,
    }


@pytest.mark.parametrize("q", [0.3, 0.9, 1.5, 7.0])
def test_gradients_match_implicit_differentiation_of_the_quadratic(q):
    # Catches a scale w = max(1, |q|) whose guard puts 1/0 in the unselected branch (a NaN
    # cotangent at |q| < 1), and any root formula whose derivatives are off.
    p = cm.MaxwellParams(E=3.0, C=0.8, alpha=1.7, rho0=1.2, F_star=0.9, D_rho=0.05)
    for k, root in enumerate(("s+", "s-")):
        s = float(cm.dispersion_relation(q, p)[k])
        dP = _quadratic_partials(s, q, p, 0.05)
        dq = jax.grad(lambda qq, k=k: cm.dispersion_relation(qq, p)[k])(q)
        g = jax.grad(lambda pp, k=k: cm.dispersion_relation(q, pp)[k])(p)
        got = {"q": float(dq), **{n: float(getattr(g, n)) for n in dP if n not in ("s", "q")}}
        for name, val in got.items():
            assert val == pytest.approx(-dP[name] / dP["s"], rel=1e-10, abs=1e-14), (root, name)


def test_discrete_symbol_is_the_spectrum_of_the_periodic_three_point_laplacian():
    n, dx = 16, 0.4
    lap = (np.roll(np.eye(n), 1, 0) + np.roll(np.eye(n), -1, 0) - 2 * np.eye(n)) / dx**2
    q = 2 * np.pi * np.arange(n) / (n * dx)
    got = np.asarray(cm.discrete_wavenumber_squared(jnp.asarray(q), dx))
    np.testing.assert_allclose(np.sort(-got), np.sort(np.linalg.eigvalsh(lap)), atol=1e-10)
    # ... and tends to q² for q dx → 0
    assert float(cm.discrete_wavenumber_squared(1e-3, dx)) == pytest.approx(1e-6, rel=1e-7)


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
