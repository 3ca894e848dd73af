"""Each rule kernel of ``_core/_rules.py`` against the paper's equation, written out here.

The expected values are independent: NumPy formulas typed from the paper's model section
(eqs. link_removal, fl, link_insert, link_adjust, noise, alpha), or a brute-force
integration of the paper's ODE, or sampling statistics with stated tolerances. None uses the
code's own intermediate quantities. Mutants each test catches are named in its docstring.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxnodule import Params
from jaxnodule.internal import (
    Particles,
    adapt_rest_lengths,
    bounded_exp,
    choose_event,
    drift_anchors,
    log_insertion_rates,
    log_removal_rates,
    log_total_rate,
    new_link,
    rest_length_noise,
    waiting_time,
)

jax.config.update("jax_enable_x64", True)

P = Params(A=0.01, B=1.3, C=0.4, D=0.02, k=8.0, F0=1.5, F_star=1.7, d_max=2.1, alpha=0.3)


def test_bell_removal_rate_is_a_exp_f_over_f0():
    """Eq. (link_removal): R = A exp(F/F0) for a stretched link, A for a compressed one.

    Catches: F/F0 → F (F0 dropped), compressed links using their negative tension, free
    slots with a nonzero rate.
    """
    f = np.array([-3.0, 0.0, 0.7, 4.0, 40.0])
    active = np.array([True, True, True, True, False])
    got = np.asarray(log_removal_rates(jnp.asarray(f), jnp.asarray(active), P))
    want = np.log(P.A * np.exp(np.maximum(f, 0.0) / P.F0))
    np.testing.assert_allclose(got[:4], want[:4], rtol=1e-14)
    assert got[4] == -np.inf
    # log space: a tension that would overflow exp() stays finite
    huge = log_removal_rates(jnp.asarray([1e6]), jnp.asarray([True]), P)
    assert np.isfinite(huge[0]) and huge[0] == pytest.approx(math.log(P.A) + 1e6 / P.F0)


def test_insertion_rate_is_b_one_minus_d_over_dmax():
    """Eq. (link_insert): R = B (1 − d/d_max) below d_max, 0 at and beyond it.

    Catches: a missing (1 − d/d_max) factor, d/d_max squared, pairs at d ≥ d_max allowed,
    non-candidates allowed.
    """
    d = np.array([0.0, 0.5, 1.0, 2.0, 2.1, 3.0, 1.0])
    ok = np.array([True] * 6 + [False])
    got = np.exp(np.asarray(log_insertion_rates(jnp.asarray(d), jnp.asarray(ok), P)))
    want = np.where(ok & (d < P.d_max), P.B * (1.0 - d / P.d_max), 0.0)
    np.testing.assert_allclose(got, want, rtol=1e-14, atol=0)


def _euler_rest_length(ell, d, p, dt, steps=200_000):
    """The paper's eq. (link_adjust), dℓ/dt = C d0 (F − F*)/F* with F = k max(d − ℓ, 0),
    integrated with many tiny explicit Euler steps (d frozen)."""
    h = dt / steps
    ell = np.array(ell, float)
    for _ in range(steps):
        force = p.k * np.maximum(d - ell, 0.0)
        ell = ell + h * p.C * (force - p.F_star) / p.F_star
    return ell


def test_rest_length_adaptation_solves_the_paper_ode():
    """Eq. (link_adjust) for frozen d, from stretched, slack and compressed starts.

    The kernel's closed form must agree with a brute-force integration of the ODE to the
    Euler error (O(h) = 1e-6 relative here). Catches: rate λ = C k/F* wrong (e.g. C alone),
    the fixed point ℓ* = d − F*/k wrong, the compressed phase (F = 0, dℓ/dt = −C) skipped.
    """
    d = np.array([1.0, 1.0, 1.0, 0.8])
    ell = np.array([0.5, 0.95, 1.3, 1.2])  # stretched, nearly slack, compressed, compressed
    dt = 3.0
    got = np.asarray(adapt_rest_lengths(jnp.asarray(ell), jnp.asarray(d), P, dt))
    want = _euler_rest_length(ell, d, P, dt)
    np.testing.assert_allclose(got, want, rtol=2e-5, atol=2e-6)
    # long times: every link reaches tension F*
    late = np.asarray(adapt_rest_lengths(jnp.asarray(ell), jnp.asarray(d), P, 1e3))
    np.testing.assert_allclose(P.k * (d - late), P.F_star, rtol=1e-10)


def test_rest_length_adaptation_switched_off_is_the_identity_with_finite_gradients():
    """C = 0 (adaptation off, e.g. a fit's lower bound): ℓ is unchanged and ∂ℓ'/∂ℓ = 1,
    ∂ℓ'/∂d = 0, with no NaN. The compressed-phase time (ℓ − d)/C is guarded by a
    double ``where``; a guard that lets C = 0 through to the division (rate ≥ 0, or a
    0.0 placeholder, found by mutation testing) leaves the value right but makes the
    reverse-mode gradient 0 · inf = NaN."""
    p0 = P._replace(C=0.0)
    ell = jnp.asarray([0.5, 1.0, 1.3])  # stretched, slack, compressed
    d = jnp.ones(3)
    np.testing.assert_allclose(adapt_rest_lengths(ell, d, p0, 2.0), ell, rtol=1e-15)
    g_ell, g_d = jax.grad(lambda a, b: jnp.sum(adapt_rest_lengths(a, b, p0, 2.0)), (0, 1))(ell, d)
    np.testing.assert_allclose(g_ell, np.ones(3), rtol=1e-15)  # NaN fails assert_allclose
    np.testing.assert_allclose(g_d, np.zeros(3), atol=1e-15)


def test_anchor_drift_solves_the_paper_ode():
    """Eq. (alpha): dr⁰/dt = α d0/F0 · k0 (r − r⁰) and its angular twin with β, g0.

    Catches: α k0/F0 replaced by α, β taken for the positions, drift away from the cell.
    """
    n = 3
    rng = np.random.default_rng(0)
    r, r0 = rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
    phi, phi0 = rng.normal(size=n), rng.normal(size=n)
    p = P._replace(beta=0.05, k0=2.0, g0=0.7)
    part = Particles(
        r=jnp.asarray(r),
        phi=jnp.asarray(phi),
        r0=jnp.asarray(r0),
        phi0=jnp.asarray(phi0),
        fixed=jnp.zeros(n, bool),
    )
    dt = 2.0
    out = drift_anchors(part, p, dt)
    rate_r = p.alpha * p.k0 / p.F0
    rate_phi = p.beta * p.g0 / p.F0
    np.testing.assert_allclose(out.r0, r - (r - r0) * np.exp(-rate_r * dt), rtol=1e-13)
    np.testing.assert_allclose(out.phi0, phi - (phi - phi0) * np.exp(-rate_phi * dt), rtol=1e-13)


def test_rest_length_noise_has_variance_d_dt():
    """Eq. (noise): ℓ ← ℓ + √(D Δt) ξ. 200,000 draws: the sample variance is within
    5 s.e. of D Δt (s.e. = D Δt √(2/(n−1)) for a Gaussian), the mean within 5 s.e. of 0.

    Catches: √D Δt (variance D Δt²), D without Δt, a non-unit ξ.
    """
    n, dt = 200_000, 0.37
    ell = jnp.zeros(n)
    x = np.asarray(rest_length_noise(ell, P, dt, jax.random.PRNGKey(1)))
    var = P.D * dt
    assert abs(x.var(ddof=1) - var) < 5 * var * math.sqrt(2 / (n - 1))
    assert abs(x.mean()) < 5 * math.sqrt(var / n)


def test_gillespie_choice_and_waiting_time_statistics():
    """The next event is i with probability R_i/R, after an Exp(R) waiting time.

    20,000 independent draws: Pearson χ² of the choice counts against R_i/R with 3 degrees
    of freedom (4 categories; the threshold 16.27 is the 0.999 quantile), and the mean
    waiting time within 5 s.e. of 1/R (Exp: s.e. = 1/(R √n)). A masked event (−inf) is
    never chosen. Catches: argmax without Gumbel noise (always the largest), a Gumbel
    scale error (probabilities ∝ R_i^c), τ = E·R instead of E/R.
    """
    rates = np.array([0.5, 1.0, 2.5, 0.0, 4.0])
    logr = jnp.log(jnp.asarray(rates))
    keys = jax.random.split(jax.random.PRNGKey(7), 20_000)
    picks = np.asarray(jax.vmap(lambda k: choose_event(logr, k))(keys))
    taus = np.asarray(jax.vmap(lambda k: waiting_time(logr, k))(keys))
    assert not np.any(picks == 3)
    total = rates.sum()
    counts = np.bincount(picks, minlength=5)[[0, 1, 2, 4]]
    expected = len(keys) * rates[[0, 1, 2, 4]] / total
    chi2 = float(np.sum((counts - expected) ** 2 / expected))
    assert chi2 < 16.27, (counts, expected, chi2)
    assert abs(taus.mean() - 1 / total) < 5 / (total * math.sqrt(len(keys)))
    # no possible event: no waiting time
    assert waiting_time(jnp.full(3, -jnp.inf), keys[0]) == jnp.inf


def test_new_link_is_stress_free_and_torque_free():
    """An inserted link takes the current distance as rest length, and its anchoring angles
    the link direction relative to each cell's orientation (so F = 0 and M = 0 at birth).

    Off the origin, with unequal components (|Δ| = (0.6, 1.7)): catches the angle at j
    measured from j→i without the π, angles not relative to φ, r_b + r_a for the
    separation and a non-Euclidean length such as Σ Δ³ (found by mutation testing: the
    earlier pair (0, 0)–(1, 1) could not tell r_b + r_a, or Δ³, from the right answer).
    """
    r = jnp.asarray([[2.0, -1.0], [2.6, 0.7]])
    phi = jnp.asarray([0.3, -0.2])
    part = Particles(r=r, phi=phi, r0=r, phi0=phi, fixed=jnp.zeros(2, bool))
    i, j, ell, th_i, th_j = new_link(part, jnp.asarray(0), jnp.asarray(1))
    assert (int(i), int(j)) == (0, 1)
    np.testing.assert_allclose(ell, math.hypot(0.6, 1.7), rtol=1e-15)
    ang = math.atan2(1.7, 0.6)
    np.testing.assert_allclose(th_i, ang - 0.3, rtol=1e-14)
    # from j the link points along −(0.6, 1.7): angle ang + π
    np.testing.assert_allclose(th_j, ang + math.pi + 0.2, rtol=1e-14)
    # (P,) index arrays: one link per entry (a reduction over the wrong axis would mix them)
    i2, j2, ell2, *_ = new_link(part, jnp.asarray([0, 1]), jnp.asarray([1, 0]))
    np.testing.assert_array_equal(np.asarray(i2), [0, 1])
    np.testing.assert_allclose(ell2, [math.hypot(0.6, 1.7)] * 2, rtol=1e-15)


def test_bounded_exp_keeps_products_with_zero_finite():
    """The diagnostic exp is exact below its cap and finite above it, in both dtypes, so
    that exp(log R) · 0 is 0, never inf · 0 = nan. Catches a cap at or above
    log(float max) (e.g. 0.5 + log max, found by mutation testing)."""
    for dt in (jnp.float32, jnp.float64):
        x = jnp.asarray([-3.0, 0.0, 20.0], dt)
        np.testing.assert_allclose(bounded_exp(x), np.exp(np.asarray(x, float)), rtol=1e-6)
        big = bounded_exp(jnp.asarray([1e4, jnp.inf], dt))
        assert bool(jnp.all(jnp.isfinite(big))) and bool(jnp.all(big * 0 == 0)), big


def test_total_rate_has_a_finite_tangent_when_no_event_is_possible():
    """log Σ R_i and its forward tangent, against the sum written out.

    Catches: ``jax.nn.logsumexp`` itself (its tangent at an all −inf vector is NaN, which
    made every exact-mode score ∂log P/∂θ NaN: a patch often has no insertion candidate).
    """
    x = jnp.array([0.3, -jnp.inf, -1.2, 2.0])
    dx = jnp.array([1.0, 0.0, -2.0, 0.5])  # −inf entries carry a zero tangent
    val, tan = jax.jvp(log_total_rate, (x,), (dx,))
    w = np.exp(np.array([0.3, -1.2, 2.0]))
    assert float(val) == pytest.approx(math.log(w.sum()), rel=1e-14)
    assert float(tan) == pytest.approx(float(w @ np.array([1.0, -2.0, 0.5]) / w.sum()), rel=1e-13)
    none = jnp.full(3, -jnp.inf)
    val, tan = jax.jvp(log_total_rate, (none,), (jnp.zeros(3),))
    assert float(val) == -np.inf and float(tan) == 0.0
    # and through exp, as the loop's R_total Δt uses it
    _, tan = jax.jvp(lambda v: bounded_exp(log_total_rate(v)) * 0.7, (none,), (jnp.zeros(3),))
    assert float(tan) == 0.0
