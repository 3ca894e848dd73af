"""Growth rates measured from simulations of single-mode perturbations."""

from __future__ import annotations

import math

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._discretise import Grid, rhs
from ._dispersion import semi_discrete_dispersion_relation
from ._misc import is_concrete
from ._params import MaxwellParams
from ._solve import make_solver

__all__ = ["measure_growth_rates", "DEFAULT_POINTS_PER_WAVELENGTH"]

#: Default resolution: the semi-discrete q_h² differs from q² by (q dx)²/12 ≈ 8.0e-4, so
#: measured rates agree with the continuous relation to < 1e-3 (relative).
DEFAULT_POINTS_PER_WAVELENGTH = 64
_MAX_LOG_GROWTH = 30.0


def _default_solver():
    return diffrax.Kvaerno5(root_finder=diffrax.VeryChord(rtol=1e-8, atol=1e-10))


def _eig2_large(t11, t12, t21, t22):
    """Larger-magnitude eigenvalue of a real 2×2 matrix with real eigenvalues."""
    half_tr = 0.5 * (t11 + t22)
    # (tr/2)² − det written as ((t11 − t22)/2)² + t12 t21: no cancellation for the
    # (here positive-definite-like) propagators, whose eigenvalues are real.
    disc = (0.5 * (t11 - t22)) ** 2 + t12 * t21
    root = jnp.sqrt(jnp.maximum(disc, 0.0))
    return half_tr + jnp.where(half_tr >= 0, root, -root)


def _fit_slope(t, y):
    """Least-squares slope of y(t) (with intercept) along the last axis."""
    tm = jnp.mean(t, axis=-1, keepdims=True)
    ym = jnp.mean(y, axis=-1, keepdims=True)
    return jnp.sum((t - tm) * (y - ym), axis=-1) / jnp.sum((t - tm) ** 2, axis=-1)


def _one_q(q, params, *, n, bc, theta, amplitude, n_times, e_folds, solver, rtol, atol, max_steps):
    dtype = q.dtype
    if bc == "periodic":
        length = 2 * math.pi / q
    else:
        length = math.pi / q
    grid = Grid(n, length, bc, theta)
    x = grid.x
    mode = jnp.cos(q * x)
    rho0 = params.rho0.astype(dtype)
    sig0 = params.sigma_star(rho0).astype(dtype)
    ybase = (jnp.full((n,), rho0), jnp.full((n,), sig0))
    # Scale of the stress perturbation, so both columns of the propagator are O(1).
    S = jnp.abs(params.dsigma_star(rho0) * rho0).astype(dtype)
    S = jax.lax.stop_gradient(jnp.where(S > 0, S, jnp.abs(sig0) + 1.0))

    # Observation windows: a few e-folds of each branch. The semi-discrete estimate only
    # chooses *when* to look (gradient stopped); the rates themselves come from the data.
    sp_est, sm_est = semi_discrete_dispersion_relation(q, params, grid.dx)
    sp_est, sm_est = jax.lax.stop_gradient((sp_est, sm_est))
    # Rounding excites the other grid modes; those growing faster than this one must not
    # reach overflow within the window, so the window is capped at _MAX_LOG_GROWTH e-folds
    # of the fastest-growing grid mode (the long-wave modes are the slow ones).
    n_modes = n // 2 if bc == "periodic" else n
    k_all = jnp.arange(1, n_modes + 1, dtype=dtype) * q
    sp_all, _ = semi_discrete_dispersion_relation(k_all, params, grid.dx)
    sp_max = jax.lax.stop_gradient(jnp.max(sp_all))
    tiny = jnp.finfo(dtype).eps * jnp.abs(sm_est)
    T_minus = e_folds / jnp.abs(sm_est)
    T_plus = e_folds / jnp.maximum(jnp.abs(sp_est), tiny)
    T_plus = jnp.where(sp_max > 0, jnp.minimum(T_plus, _MAX_LOG_GROWTH / sp_max), T_plus)
    T_plus = jnp.maximum(T_plus, T_minus)
    frac = jnp.arange(1, n_times + 1, dtype=dtype) / n_times
    t_minus = T_minus * frac
    t_plus = T_plus * frac
    t_all = jnp.concatenate([t_minus, t_plus])
    order = jnp.argsort(t_all)
    ts_sorted = t_all[order]
    t1 = ts_sorted[-1]

    args = (params, grid)
    if amplitude is None:
        # Tangent-linear model of the *same* discrete right-hand side (an infinitesimal
        # perturbation), obtained by forward-mode differentiation.
        def f(t, d, args):
            return jax.jvp(lambda y: rhs(t, y, args), (ybase,), (d,))[1]

        eps = jnp.ones((), dtype)
    else:
        # Finite (small) perturbation of the full nonlinear system, integrated as a
        # deviation so that the tolerances act on the perturbation itself.
        def f(t, d, args):
            y = jax.tree_util.tree_map(jnp.add, ybase, d)
            return rhs(t, y, args)

        eps = jnp.asarray(amplitude, dtype)
        # ρ0 + d is rounded at machine precision, i.e. at relative eps_mach/ε of the
        # perturbation; a tighter rtol cannot be met and would collapse the step size.
        rtol = max(rtol, 100 * float(jnp.finfo(dtype).eps) / float(amplitude))

    solver_obj = _default_solver() if solver is None else make_solver(solver, rtol, atol, dtype)
    if isinstance(solver_obj, (diffrax.KenCarp3, diffrax.KenCarp4, diffrax.KenCarp5)):
        raise ValueError("measure_growth_rates: use a non-IMEX solver (tsit5 or kvaerno5).")
    term = diffrax.ODETerm(f)
    controller = diffrax.PIDController(rtol=rtol, atol=atol * eps)

    def run(d0):
        sol = diffrax.diffeqsolve(
            term,
            solver_obj,
            t0=jnp.zeros((), dtype),
            t1=t1,
            dt0=None,
            y0=d0,
            args=args,
            saveat=diffrax.SaveAt(ts=ts_sorted),
            stepsize_controller=controller,
            max_steps=max_steps,
        )
        d_rho, d_sig = sol.ys
        z_rho = (2.0 / n) * (d_rho @ mode) / (eps * rho0)
        z_sig = (2.0 / n) * (d_sig @ mode) / (eps * S)
        return z_rho, z_sig

    zero = jnp.zeros((n,), dtype)
    d0s = (
        jnp.stack([eps * rho0 * mode, zero]),
        jnp.stack([zero, eps * S * mode]),
    )
    z_rho, z_sig = jax.vmap(run)(d0s)  # each (2 runs, times)
    inv = jnp.argsort(order)
    # Propagator Φ(t) = exp(M t) of the mode amplitudes (ρ̂/ρ0, σ̂/S); column j = run j.
    p11, p12 = z_rho[0][inv], z_rho[1][inv]
    p21, p22 = z_sig[0][inv], z_sig[1][inv]
    lam_big = _eig2_large(p11, p12, p21, p22)
    det = p11 * p22 - p12 * p21
    # On the s− window both eigenvalues are O(1); on the s+ window the decaying one may
    # underflow, so each branch is read on its own window.
    m = n_times
    lam_plus = lam_big[m:]
    lam_minus = det[:m] / lam_big[:m]
    t0 = jnp.zeros((1,), dtype)
    s_plus = _fit_slope(
        jnp.concatenate([t0, t_plus]), jnp.concatenate([t0, jnp.log(jnp.abs(lam_plus))])
    )
    s_minus = _fit_slope(
        jnp.concatenate([t0, t_minus]), jnp.concatenate([t0, jnp.log(jnp.abs(lam_minus))])
    )
    return s_plus, s_minus


def measure_growth_rates(
    q,
    params: MaxwellParams,
    *,
    points_per_wavelength: int = DEFAULT_POINTS_PER_WAVELENGTH,
    bc: str = "periodic",
    amplitude: float | None = None,
    n_times: int = 6,
    e_folds: float = 1.0,
    solver=None,
    rtol: float = 1e-11,
    atol: float = 1e-13,
    theta: float = 1.5,
    max_steps: int = 20_000,
):
    """Measures s±(q) by simulating single-mode perturbations of the uniform state.

    For each q a grid of one wavelength (periodic, L = 2π/q, N = ``points_per_wavelength``
    cells) or half a wavelength (no-flux, L = π/q, N = points_per_wavelength/2) is built;
    the lowest mode cos(q x_i) is then exactly the wavenumber q. Two simulations start
    from a pure density and a pure stress perturbation of that mode. Projecting each
    solution onto cos(q x_i) gives the 2×2 propagator Φ(t) of the mode amplitudes
    (ρ̂, σ̂); its eigenvalues λ±(t) = exp(s± t) separate the branches without assuming the
    analytic eigenvectors, and s± is the least-squares slope of log λ±(t) over
    ``n_times`` instants covering ``e_folds`` e-foldings of each branch.

    Args:
        q: wavenumber(s) > 0 (1/length), any shape.
        params: model parameters.
        points_per_wavelength: grid resolution (even, >= 16 for no-flux, >= 8 periodic).
        bc: ``"periodic"`` or ``"noflux"``.
        amplitude: ``None`` (default) simulates the tangent-linear model of the discrete
            system (exactly linear: an infinitesimal perturbation, computed by forward-mode
            differentiation of the very same right-hand side used by :func:`solve`); a
            number ε simulates the nonlinear system from ρ0(1 + ε cos qx) etc., whose
            rates carry an O(ε) nonlinear bias; rtol is then raised to at least
            100·eps_mach/ε, the rounding level of ρ0 + perturbation.
        n_times, e_folds: sampling of the fit window.
        solver: a diffrax solver or name (``"kvaerno5"``, ``"tsit5"``). Default:
            ``Kvaerno5`` whose chord iteration stops at rtol 1e-8: the Nyquist modes of
            the stress equation make I − hγJ ill-conditioned (cond ~ h·4Ẽ/(α̃dx²)), so a
            Newton tolerance as tight as the step tolerance cannot be met and would
            collapse the step size; the chord error only affects the slaved stiff
            components.
        rtol, atol: PID tolerances (atol is relative to the perturbation amplitude).
        theta: minmod parameter of the advection scheme.
        max_steps: diffrax step budget per simulation.

    Returns:
        ``(s_plus, s_minus)``, 1/time, shape of ``q``. They converge to
        :func:`semi_discrete_dispersion_relation` with dx = 2π/(q · points_per_wavelength)
        as the tolerances shrink, and to :func:`dispersion_relation` as O((q dx)²).
    """
    q = jnp.asarray(q)
    if not jnp.issubdtype(q.dtype, jnp.floating):
        q = q.astype(float)
    if is_concrete(q):
        qn = np.asarray(q)
        if not (np.all(np.isfinite(qn)) and np.all(qn > 0)):
            raise ValueError(f"measure_growth_rates: q={qn!r} must be finite and > 0.")
    ppw = int(points_per_wavelength)
    if bc == "periodic":
        n = ppw
    elif bc == "noflux":
        if ppw % 2:
            raise ValueError(
                f"measure_growth_rates: points_per_wavelength={ppw} must be even for bc='noflux'."
            )
        n = ppw // 2
    else:
        raise ValueError(f"measure_growth_rates: bc={bc!r}; use 'periodic' or 'noflux'.")
    if n < 8:
        raise ValueError(
            f"measure_growth_rates: points_per_wavelength={ppw} gives {n} cells; need >= 8 "
            "(>= 16 for no-flux)."
        )
    if int(n_times) < 2:
        raise ValueError(f"measure_growth_rates: n_times={n_times!r} must be >= 2.")
    if amplitude is not None and not (0 < float(amplitude) < 0.5):
        raise ValueError(
            f"measure_growth_rates: amplitude={amplitude!r} must be None or in (0, 0.5)."
        )
    flat = q.reshape(-1)
    sp, sm = _measure(
        flat,
        params,
        n=n,
        bc=bc,
        theta=float(theta),
        amplitude=None if amplitude is None else float(amplitude),
        n_times=int(n_times),
        e_folds=float(e_folds),
        solver=solver,
        rtol=float(rtol),
        atol=float(atol),
        max_steps=int(max_steps),
    )
    return sp.reshape(q.shape), sm.reshape(q.shape)


@eqx.filter_jit
def _measure(q_flat, params, **config):
    return jax.vmap(lambda qq: _one_q(qq, params, **config))(q_flat)
