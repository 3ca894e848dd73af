"""Dispersion relation of the uniform state, continuous and semi-discrete.

Linearising about ρ = ρ0, σ = σ*(ρ0), v = 0 with perturbations ∝ exp(st + iqx)
(derivation in ``docs/continuum.md``) gives for (ρ̂, σ̂)

    s ρ̂ = −D q² ρ̂ + (ρ0 q²/α̃) σ̂
    s σ̂ = C̃ σ*'(ρ0) ρ̂ − (C̃ + Ẽ q²/α̃) σ̂

so, with a = C̃ σ*'(ρ0) ρ0/α̃ (length²/time²) and b(q) = C̃ + Ẽ q²/α̃ (1/time),

    s² + s (b + D q²) + q² (D b − a) = 0,
    s± = ( −(b + Dq²) ± sqrt((b − Dq²)² + 4 a q²) ) / 2.

For D = 0 this is the paper's quadratic with its typos corrected:
s² + s (C̃ + Ẽ q²/α̃) − q² C̃ σ*'(ρ0) ρ0/α̃ = 0.
"""

from __future__ import annotations

import jax.numpy as jnp

from ._params import MaxwellParams

__all__ = [
    "dispersion_relation",
    "semi_discrete_dispersion_relation",
    "discrete_wavenumber_squared",
    "growth_rate_plateau",
]


def _coefficients(params: MaxwellParams, dtype):
    """(Ẽ, C̃, α̃, ρ0, σ*'(ρ0), D_ρ) cast to ``dtype``; D_ρ = 0 where it is not set."""
    rho0 = params.rho0.astype(dtype)
    D = jnp.zeros((), dtype) if params.D_rho is None else params.D_rho.astype(dtype)
    return (
        params.E.astype(dtype),
        params.C.astype(dtype),
        params.alpha.astype(dtype),
        rho0,
        params.dsigma_star(rho0).astype(dtype),
        D,
    )


def _rates(qa, params: MaxwellParams):
    """Stable roots of s² + s(b + Dq²) + q²(Db − a) = 0 as functions of |q| (any dtype).

    Cancellation-free forms (the textbook −b + sqrt(b² + ...) loses all digits when
    4aq² ≪ b², i.e. at small q and in the stiff regime):

        r  = sqrt((b − Dq²)² + 4aq²)     (evaluated with hypot, no overflow)
        s− = −(b + Dq² + r)/2
        s+ = 2q² (a − D b)/(b + Dq² + r) (= det/s−, Vieta)

    b + Dq² + r is a sum of non-negative terms whenever the roots are real, so neither
    root suffers cancellation. For extensile laws (a < 0) the roots may be complex; then
    both outputs are the common real part −(b + Dq²)/2.

    Overflow and the limit q → inf. s− and the real part are sums of non-negative terms:
    they are evaluated as they stand and overflow to −inf only where the value does.
    s+ is a ratio whose numerator and denominator both overflow (inf/inf), so it is
    evaluated with every term divided by w² = max(1, |q|)²: C̃/w², (Ẽ/α̃ ± D) q²/w² and
    2 sqrt|a| |q|/w², each bounded by its coefficient. Scaling by |q| rather than q²
    keeps the term 2 sqrt|a| |q| that dominates when Ẽ = D = 0 (there s+ grows like
    sqrt(a) |q| without bound; a scale of q² would underflow it to 0).
    """
    E, C, alpha, rho0, sp, D = _coefficients(params, qa.dtype)
    kappa = E / alpha  # elastic stress diffusivity Ẽ/α̃, length²/time
    a = C * sp * rho0 / alpha
    sqrt_abs_a = jnp.sqrt(jnp.abs(a))

    def times_q2(coef, q2):
        # coef·q² with 0·inf = 0: a zero coefficient removes its term at q = inf too
        return jnp.where(coef == 0, 0.0, coef * q2)

    # --- unscaled: s−, the real part, and which roots are complex ---
    q2 = qa * qa
    bmd_u = C + times_q2(kappa - D, q2)  # b − Dq², the q-independent part never subtracted
    half_tr = -0.5 * (C + times_q2(kappa + D, q2))  # −(b + Dq²)/2
    t_u = 2.0 * jnp.where(a == 0, 0.0, sqrt_abs_a * qa)  # 2 sqrt|a| |q|
    abs_u = jnp.abs(bmd_u)
    # a < 0: the roots are complex where |b − Dq²| < 2 sqrt|a| |q| (compared, not squared:
    # the squares could overflow or underflow)
    complex_roots = (a < 0) & (abs_u < t_u)
    # r = sqrt((b − Dq²)² + 4aq²): hypot for a ≥ 0; for a < 0 a product of square roots
    # (no square is formed), inf where |b − Dq²| is (it outgrows 2 sqrt|a| |q| there)
    r_ext_u = jnp.where(
        jnp.isinf(abs_u) | complex_roots,
        jnp.where(complex_roots, 0.0, jnp.inf),
        jnp.sqrt(jnp.maximum(abs_u - t_u, 0.0)) * jnp.sqrt(abs_u + t_u),
    )
    r_u = jnp.where(a >= 0, jnp.hypot(bmd_u, t_u), r_ext_u)
    s_minus = half_tr - 0.5 * r_u

    # --- s+, with every term divided by w² = max(1, |q|)² ---
    big = qa > 1.0
    u = jnp.where(big, 1.0 / jnp.where(big, qa, 1.0), 1.0)  # 1/w
    f = jnp.where(big, 1.0, qa)  # |q|/w
    bmd = C * u * u + (kappa - D) * f * f
    B = C * u * u + (kappa + D) * f * f
    t = 2.0 * sqrt_abs_a * f * u
    abmd = jnp.abs(bmd)
    r_ext = jnp.sqrt(jnp.maximum(abmd - t, 0.0)) * jnp.sqrt(abmd + t)
    r = jnp.where(a >= 0, jnp.hypot(bmd, t), r_ext)
    denom = B + r  # (b + Dq² + r)/w²
    # a − D b with D b expanded, so that D = 0 leaves a untouched (and 0·inf never occurs).
    num = (a - D * C) - times_q2(D * kappa, q2)
    # denom = 0 only for Ẽ = D = 0 and |q| so large that 1/w underflows: there the true
    # s+ is sqrt(a)|q| → +inf for a > 0, and exactly 0 for a = 0 (roots 0 and −C̃).
    limit = jnp.where(num > 0, jnp.inf, 0.0)
    s_plus = jnp.where(denom == 0, limit, 2.0 * f * f * num / jnp.where(denom == 0, 1.0, denom))
    s_plus = jnp.where(complex_roots, half_tr, s_plus)
    s_minus = jnp.where(complex_roots, half_tr, s_minus)
    return s_plus, s_minus


def _rates_spring(qa, params: MaxwellParams):
    """Roots with the substrate spring in series (``params.k0``; ``docs/continuum.md``).

    With ℓ² = Ẽ/(k0ρ0), D(q) = 1 + ℓ²q² and g = q²/D (written 1/(1/q² + ℓ²), finite at
    q = inf), the linear system s(σ̂, ρ̂) = M(σ̂, ρ̂) has

        M11 = −C̃ − g (Ẽ/α̃ − C̃ℓ²),         M12 = C̃σ*'/D,
        M21 = ρ0 g (1/α̃ − C̃/(k0ρ0)),       M22 = g C̃σ*'/k0 − D_ρ q²,

    det M = −C̃σ*'ρ0 g/α̃ (for D_ρ = 0): the quasi-static relation with α̃ → α̃ D(q),
    which is the drag law measured on the particle layer (docs/bridge.md). k0 → ∞
    gives back :func:`_rates`. Roots from the discriminant (M11 − M22)²/4 + M12 M21,
    which does not cancel, and s+ = det/s− (Vieta); complex roots return their real part.
    """
    E, C, alpha, rho0, sp, D = _coefficients(params, qa.dtype)
    k0 = params.k0.astype(qa.dtype)
    ell2 = E / (k0 * rho0)
    q2 = qa * qa
    inv_q2 = jnp.where(q2 > 0, 1.0 / jnp.where(q2 > 0, q2, 1.0), jnp.inf)
    g = jnp.where(q2 > 0, 1.0 / (inv_q2 + ell2), 0.0)  # q²/D
    inv_d = 1.0 / (1.0 + ell2 * q2)
    m11 = -C - g * (E / alpha - C * ell2)
    m12 = C * sp * inv_d
    m21 = rho0 * g * (1.0 / alpha - C / (k0 * rho0))
    m22 = g * C * sp / k0 - jnp.where(D == 0, 0.0, D * q2)
    half_tr = 0.5 * (m11 + m22)
    disc = 0.25 * (m11 - m22) ** 2 + m12 * m21
    real = disc >= 0
    r = jnp.sqrt(jnp.where(real, disc, 0.0))
    s_minus = half_tr - r
    det = m11 * m22 - m12 * m21
    s_plus = jnp.where(s_minus != 0, det / jnp.where(s_minus != 0, s_minus, 1.0), half_tr + r)
    # q = inf with D_ρ > 0: det and s− are both infinite; the finite root tends to M11
    s_plus = jnp.where(jnp.isinf(s_minus) & jnp.isinf(det), m11, s_plus)
    return jnp.where(real, s_plus, half_tr), jnp.where(real, s_minus, half_tr)


def _as_q(q, params):
    q = jnp.asarray(q)
    if not jnp.issubdtype(q.dtype, jnp.floating):
        q = q.astype(params.E.dtype if jnp.issubdtype(params.E.dtype, jnp.floating) else float)
    return q


def dispersion_relation(q, params: MaxwellParams):
    """Continuous growth rates s±(q) of the uniform state.

    Args:
        q: wavenumber(s), 1/length, any shape; the output dtype follows ``q`` (pass float32
            ``q`` and float32 params for float32 evaluation).
        params: model parameters. ``D_rho`` (if set) and the stress law's slope σ*'(ρ0)
            enter the extended relation; with ``k0`` set, the substrate spring in series
            (see :func:`_rates_spring`).

    Returns:
        ``(s_plus, s_minus)``, 1/time, same shape as ``q``: the roots of
        s² + s(C̃ + Ẽq²/α̃ + D q²) + q²(D(C̃ + Ẽq²/α̃) − C̃σ*'(ρ0)ρ0/α̃) = 0.
        For D = 0 and σ*' > 0, s+ > 0 for all q > 0 and s+ → C̃σ*'(ρ0)ρ0/Ẽ as q → ∞.
    """
    q = _as_q(q, params)
    if params.k0 is not None:
        return _rates_spring(jnp.abs(q), params)
    return _rates(jnp.abs(q), params)


def _discrete_wavenumber(q, dx):
    """q_h = 2/dx · sin(q dx/2), whose square is the 3-point Laplacian's symbol."""
    q = jnp.asarray(q)
    dx = jnp.asarray(dx, q.dtype)
    return 2.0 / dx * jnp.sin(0.5 * q * dx)


def discrete_wavenumber_squared(q, dx):
    """Symbol of the 3-point Laplacian: q_h² = (2/dx · sin(q dx/2))² (1/length²)."""
    h = _discrete_wavenumber(q, dx)
    return h * h


def semi_discrete_dispersion_relation(q, params: MaxwellParams, dx):
    """Exact growth rates of the linearised finite-volume system of :mod:`continuum`.

    On a uniform grid with cell-centred ρ, σ, face velocities
    v_{i+1/2} = (σ_{i+1} − σ_i)/(α̃ dx) and 3-point diffusion, every term of the
    linearisation about the uniform state is the 3-point Laplacian (upwind/limiter terms
    are multiplied by the base velocity v = 0), whose eigenvalue on the Fourier mode
    cos(q x_i) is −q_h². Hence s±_h(q) = s±(q² → q_h²). Valid for periodic grids
    (q = 2πk/L) and no-flux grids (q = πk/L, mode cos(q x_i) with x_i = (i+1/2) dx).

    Args:
        q: wavenumber(s), 1/length.
        params: model parameters.
        dx: grid spacing (length), scalar or broadcastable to ``q``.

    Returns:
        ``(s_plus, s_minus)`` as in :func:`dispersion_relation`.
    """
    q = _as_q(q, params)
    qh = jnp.abs(_discrete_wavenumber(q, dx))
    return _rates_spring(qh, params) if params.k0 is not None else _rates(qh, params)


def growth_rate_plateau(params: MaxwellParams):
    """lim_{q→∞} s+(q) = C̃ σ*'(ρ0) ρ0/Ẽ for D = 0 (1/time); −inf with diffusion."""
    sp = params.dsigma_star(params.rho0)
    plateau = params.C * sp * params.rho0 / params.E
    if params.D_rho is None:
        return plateau
    return jnp.where(params.D_rho > 0, -jnp.inf, plateau)
