"""Finite-volume semi-discretisation (method of lines) of the Maxwell-fluid model.

Grid: N uniform cells of width dx on [0, L]; ρ_i and σ_i are cell averages at
x_i = (i + 1/2) dx; velocities live on the N + 1 faces x_{i+1/2} = i dx (index f = 0..N,
face f sits between cells f−1 and f).

    v_f        = (σ_f − σ_{f−1}) / (α̃ dx)                      (∂σ/∂x = α̃ v)
    dσ_i/dt    = Ẽ (v_{i+1} − v_i)/dx − C̃ (σ_i − σ*(ρ_i))      (Maxwell stress law)
    dρ_i/dt    = −(F_{i+1} − F_i)/dx                            (conservation)
    F_f        = v_f⁺ ρ^E_{f−1} + v_f⁻ ρ^W_f − D_ρ (ρ_f − ρ_{f−1})/dx

with v⁺ = max(v, 0), v⁻ = min(v, 0) and ρ^E, ρ^W the east/west point values of a
minmod-limited piecewise-linear reconstruction (generalised minmod with parameter
θ ∈ [1, 2]), as in the positivity-preserving upwind schemes of Chertock & Kurganov for
Keller–Segel systems (here v = ∂xσ/α̃ plays the role of the chemotactic velocity).

Why this scheme:
* Conservative: ρ changes only by face-flux differences, so Σ ρ_i dx is conserved to
  rounding (wall fluxes are exactly zero for no-flux, wrap-around fluxes are bitwise
  equal for periodic).
* Positive: for θ ≤ 2 the reconstructed point values are ≥ 0; if ρ_i = 0 its slope is 0,
  its outgoing fluxes vanish and dρ_i/dt ≥ 0, so the semi-discrete flow keeps ρ ≥ 0.
* Exact linear analysis: about the uniform state v = 0 and all slopes vanish, so the
  linearisation is the 3-point Laplacian in every term; see
  :func:`continuum.semi_discrete_dispersion_relation`.

Substrate spring (``params.k0`` set): the face velocities solve

    v_f − ℓ² (v_{f+1} − 2 v_f + v_{f−1})/dx² = (σ_f − σ_{f−1})/(α̃ dx)
                                              − (R_f − R_{f−1})/(k0 ρ0 dx),

R = C̃ (σ − σ*(ρ)), ℓ² = Ẽ/(k0 ρ0): the continuous (1 − ℓ²∂²)v on the same 3-point
stencil, so the semi-discrete dispersion relation is the continuous one at the discrete
wavenumber again. Periodic: diagonal in the discrete Fourier basis (an FFT); no-flux:
tridiagonal on the interior faces with v = 0 at the walls.

Density-scaled coefficients (``params.coefficients == "density"``): every cell brings its
own links and its own anchor, so Ẽ(ρ) = Ẽ ρ/ρ0 at the cells and α̃(ρ) = α̃ ρ/ρ0 at the
faces (face density the mean of its two cells), both at ρ ≥ ``params.density_floor`` ρ0.
An aggregate on empty substrate then moves against the drag of its own cells only. With
the uniform coefficients of the paper's linear analysis, the near-empty background keeps
the aggregate's modulus and drag: a phantom medium that the aggregate drags along and
stretches (docs/fitting.md, "Cross-validation of the routes"). The spring solve becomes

    v_f − (1/(k0 ρ_f dx²)) [Ẽ_f (v_{f+1} − v_f) − Ẽ_{f−1} (v_f − v_{f−1})]
        = (σ_f − σ_{f−1})/(α̃(ρ_f) dx) − (R_f − R_{f−1})/(k0 ρ_f dx),

tridiagonal (no-flux) or cyclic tridiagonal (periodic, Sherman–Morrison). About the
uniform state every term that the scaling changes multiplies v = 0, ∂σ = 0 or R = 0, so
the linearisation, and with it both dispersion relations, are those of the uniform
coefficients.

Boundary conditions: ``"periodic"`` (wrap-around ghost cells) or ``"noflux"`` (mirror
ghost cells: v = 0, ∂ρ/∂x = 0 and zero flux at both walls).
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp

from ._misc import is_concrete
from ._params import MaxwellParams

__all__ = ["Grid", "rhs", "rhs_explicit", "rhs_implicit", "face_velocity", "velocity", "BCS"]

BCS = ("periodic", "noflux")
MIN_CELLS = 8


class Grid(eqx.Module):
    """Uniform 1D grid.

    Attributes:
        n: number of cells N (>= 8), static.
        length: domain length L, an array leaf (so grids of different sizes share one
            compiled program, e.g. under ``vmap`` over wavenumbers).
        bc: ``"periodic"`` or ``"noflux"``, static.
        theta: generalised-minmod parameter θ ∈ [1, 2] (1 = most dissipative, 2 =
            least; positivity needs θ ≤ 2), static.
    """

    n: int = eqx.field(static=True)
    length: jax.Array
    bc: str = eqx.field(static=True)
    theta: float = eqx.field(static=True)

    def __init__(self, n: int, length, bc: str = "periodic", theta: float = 1.5):
        if int(n) != n or n < MIN_CELLS:
            raise ValueError(f"Grid: n={n!r} cells is too small; use an integer n >= {MIN_CELLS}.")
        if is_concrete(length):
            L = float(length)
            if not (L > 0 and math.isfinite(L)):
                raise ValueError(f"Grid: length={length!r} must be a finite number > 0.")
        if bc not in BCS:
            raise ValueError(f"Grid: bc={bc!r} is not supported; use one of {BCS}.")
        if not (1.0 <= float(theta) <= 2.0):
            raise ValueError(f"Grid: theta={theta!r} must lie in [1, 2] (positivity needs <= 2).")
        self.n = int(n)
        self.length = jnp.asarray(length)
        self.bc = bc
        self.theta = float(theta)

    @property
    def dx(self):
        return self.length / self.n

    @property
    def x(self):
        """Cell centres, shape (N,)."""
        return (jnp.arange(self.n, dtype=self.length.dtype) + 0.5) * self.dx

    @property
    def x_faces(self):
        """Faces 0, dx, ..., L, shape (N + 1,)."""
        return jnp.arange(self.n + 1, dtype=self.length.dtype) * self.dx


def _pad(u, width: int, bc: str):
    # Mirror ghosts give zero gradients at the wall, i.e. v = 0 and zero diffusive flux.
    return jnp.pad(u, width, mode="wrap" if bc == "periodic" else "edge")


def _minmod3(a, b, c):
    # Where the three slopes disagree in sign (extrema, including the uniform state) the
    # slope is 0: that is what keeps the linearisation exact and ρ ≥ 0.
    pos = (a > 0) & (b > 0) & (c > 0)
    neg = (a < 0) & (b < 0) & (c < 0)
    return jnp.where(
        pos,
        jnp.minimum(jnp.minimum(a, b), c),
        jnp.where(neg, jnp.maximum(jnp.maximum(a, b), c), 0.0),
    )


def face_velocity(sigma, params: MaxwellParams, grid: Grid):
    """Face velocities v_f = (σ_f − σ_{f−1})/(α̃ dx), shape (..., N + 1); 0 at no-flux walls.

    The quasi-static velocity of uniform coefficients only; :func:`velocity` is the one
    the right-hand side uses (spring, density-scaled coefficients)."""
    width = [(0, 0)] * (sigma.ndim - 1) + [(1, 1)]
    sp = jnp.pad(sigma, width, mode="wrap" if grid.bc == "periodic" else "edge")
    return (sp[..., 1:] - sp[..., :-1]) / (params.alpha * grid.dx)


def _screened(b, params, grid):
    """Solves (1 − ℓ² δ²/dx²) v = b on the N + 1 faces, ℓ² = Ẽ/(k0 ρ0)."""
    n = grid.n
    c = params.E / (params.k0 * params.rho0) / grid.dx**2  # ℓ²/dx²
    if grid.bc == "periodic":
        # faces 0..N−1 are the unknowns (face N is face 0); the stencil's eigenvalues in
        # the discrete Fourier basis are 1 + 4c sin²(πk/N)
        k = jnp.arange(n // 2 + 1, dtype=b.dtype)
        lam = 1.0 + 4.0 * c * jnp.sin(jnp.pi * k / n) ** 2
        v = jnp.fft.irfft(jnp.fft.rfft(b[:-1]) / lam, n=n)
        return jnp.concatenate([v, v[:1]])
    # no-flux: v = 0 at both walls, tridiagonal on the interior faces 1..N−1
    m = n - 1
    off = -c * jnp.ones(m, b.dtype)
    dl = off.at[0].set(0.0)
    du = off.at[-1].set(0.0)
    d = (1.0 + 2.0 * c) * jnp.ones(m, b.dtype)
    v = jax.lax.linalg.tridiagonal_solve(dl, d, du, b[1:-1, None])[:, 0]
    zero = jnp.zeros(1, b.dtype)
    return jnp.concatenate([zero, v, zero])


def cyclic_tridiagonal_solve(lower, diag, upper, rhs_):
    """Solves the cyclic tridiagonal system A x = rhs_ (Sherman–Morrison on one tridiagonal).

    Row i reads lower[i] x[i−1] + diag[i] x[i] + upper[i] x[i+1] = rhs_[i], indices mod n
    (lower[0] couples x[n−1], upper[n−1] couples x[0]). Shapes (n,), n >= 3; the matrix
    must be nonsingular with its tridiagonal part diagonally dominant (as here).
    """
    n = diag.shape[0]
    gamma = -diag[0]
    d = diag.at[0].add(-gamma).at[-1].add(-lower[0] * upper[-1] / gamma)
    dl = lower.at[0].set(0.0)
    du = upper.at[-1].set(0.0)
    u = jnp.zeros(n, diag.dtype).at[0].set(gamma).at[-1].set(upper[-1])
    sol = jax.lax.linalg.tridiagonal_solve(dl, d, du, jnp.stack([rhs_, u], axis=1))
    y, z = sol[:, 0], sol[:, 1]
    # v = (1, 0, …, 0, lower[0]/γ): A = T + u vᵀ
    vy = y[0] + lower[0] / gamma * y[-1]
    vz = z[0] + lower[0] / gamma * z[-1]
    return y - z * (vy / (1.0 + vz))


def _screened_density(b, e_cells, rho_faces, params, grid):
    """Solves v − (1/(k0 ρ_f)) δ(Ẽ(ρ) δv)/dx² = b on the faces (density-scaled spring)."""
    kf = 1.0 / (params.k0 * rho_faces * grid.dx**2)  # (N + 1,)
    if grid.bc == "periodic":
        # faces 0..N−1; face f lies between cells f−1 (mod N) and f
        k = kf[:-1]
        e_left = jnp.roll(e_cells, 1)
        lower, upper = -k * e_left, -k * e_cells
        v = cyclic_tridiagonal_solve(lower, 1.0 + k * (e_left + e_cells), upper, b[:-1])
        return jnp.concatenate([v, v[:1]])
    k = kf[1:-1]  # interior faces 1..N−1, between cells f−1 and f
    lower, upper = -k * e_cells[:-1], -k * e_cells[1:]
    d = 1.0 + k * (e_cells[:-1] + e_cells[1:])
    v = jax.lax.linalg.tridiagonal_solve(
        lower.at[0].set(0.0), d, upper.at[-1].set(0.0), b[1:-1, None]
    )[:, 0]
    zero = jnp.zeros(1, b.dtype)
    return jnp.concatenate([zero, v, zero])


def _stress_laplacian_and_v(sigma, params, grid, relax=None, rho=None):
    """Face velocities (N + 1,) and their divergence (N,).

    ``relax`` = C̃(σ − σ*(ρ)) (N,) is needed only with the substrate spring, ``rho`` only
    with density-scaled coefficients."""
    sp = _pad(sigma, 1, grid.bc)  # length N + 2
    if params.coefficients == "density":
        floor = params.density_floor * params.rho0
        rp = _pad(rho, 1, grid.bc)
        rho_f = jnp.maximum(0.5 * (rp[1:] + rp[:-1]), floor)
        v = (sp[1:] - sp[:-1]) * params.rho0 / (params.alpha * rho_f * grid.dx)
        if params.k0 is not None:
            qp = _pad(relax, 1, grid.bc)
            e_cells = _modulus(rho, params)
            b = v - (qp[1:] - qp[:-1]) / (params.k0 * rho_f * grid.dx)
            v = _screened_density(b, e_cells, rho_f, params, grid)
        elif grid.bc == "noflux":
            v = v.at[0].set(0.0).at[-1].set(0.0)
    else:
        v = (sp[1:] - sp[:-1]) / (params.alpha * grid.dx)  # N + 1 faces
        if params.k0 is not None:
            rp = _pad(relax, 1, grid.bc)
            v = _screened(
                v - (rp[1:] - rp[:-1]) / (params.k0 * params.rho0 * grid.dx), params, grid
            )
    div_v = (v[1:] - v[:-1]) / grid.dx
    return v, div_v


def _modulus(rho, params):
    """Ẽ at the cells: the constant Ẽ, or Ẽ ρ/ρ0 with density-scaled coefficients."""
    if params.coefficients == "density":
        return params.E * jnp.maximum(rho, params.density_floor * params.rho0) / params.rho0
    return params.E


def velocity(rho, sigma, params: MaxwellParams, grid: Grid):
    """The face velocities the right-hand side uses, shape (..., N + 1) for (..., N) inputs."""

    def one(r, s):
        relax = params.C * (s - params.sigma_star(r))
        return _stress_laplacian_and_v(s, params, grid, relax, r)[0]

    rho, sigma = jnp.broadcast_arrays(jnp.asarray(rho), jnp.asarray(sigma))
    if rho.ndim == 0 or rho.shape[-1] != grid.n:
        raise ValueError(
            f"velocity: rho and sigma must end in the grid's {grid.n} cells, got shape {rho.shape}."
        )
    flat_r = rho.reshape((-1, rho.shape[-1]))
    flat_s = sigma.reshape((-1, sigma.shape[-1]))
    out = jax.vmap(one)(flat_r, flat_s)
    return out.reshape(rho.shape[:-1] + (grid.n + 1,))


def _advective_flux(rho, v, grid):
    theta = grid.theta
    rp = _pad(rho, 2, grid.bc)  # cells −2 .. N+1
    d = rp[1:] - rp[:-1]  # differences between consecutive padded cells, length N + 3
    # Slopes (times dx) of cells −1 .. N, length N + 2.
    slope = _minmod3(theta * d[:-1], 0.5 * (d[:-1] + d[1:]), theta * d[1:])
    centre = rp[1:-1]
    rho_e = centre + 0.5 * slope  # east value of cells −1 .. N
    rho_w = centre - 0.5 * slope  # west value of cells −1 .. N
    # Face f (0..N) sits between cell f−1 (index f in these arrays) and cell f (index f+1).
    return jnp.maximum(v, 0.0) * rho_e[:-1] + jnp.minimum(v, 0.0) * rho_w[1:]


def _diffusive_flux(rho, params, grid):
    rp = _pad(rho, 1, grid.bc)
    return -params.D_rho * (rp[1:] - rp[:-1]) / grid.dx


def rhs_explicit(t, y, args):
    """Non-stiff part for IMEX solvers: the advective flux minus its linear part ρ̄ v.

    ρ̄ is the mean density (conserved). Returns (dρ/dt, 0).
    """
    params, grid = args
    rho, sigma = y
    if params.k0 is not None or params.coefficients != "uniform":
        raise ValueError(
            "the IMEX split needs an explicit velocity and uniform coefficients; with k0 or "
            "coefficients='density' use tsit5 or kvaerno5"
        )
    v, _ = _stress_laplacian_and_v(sigma, params, grid)
    flux = _advective_flux(rho, v, grid) - jnp.mean(rho) * v
    drho = -(flux[1:] - flux[:-1]) / grid.dx
    return drho, jnp.zeros_like(sigma)


def rhs_implicit(t, y, args):
    """Stiff part for IMEX solvers: stress diffusion Ẽ∂x(∂xσ/α̃), relaxation
    −C̃(σ − σ*(ρ)), D_ρ ∂²ρ and the linear advective flux ρ̄ v.

    The linear flux ρ̄ v = ρ̄ ∂xσ/α̃ couples ρ to the stiff stress Laplacian with a
    coefficient ρ̄ q²/α̃; left in the explicit part it makes the IMEX scheme unstable at
    the implicit step sizes.
    """
    params, grid = args
    rho, sigma = y
    if params.k0 is not None or params.coefficients != "uniform":
        raise ValueError(
            "the IMEX split needs an explicit velocity and uniform coefficients; with k0 or "
            "coefficients='density' use tsit5 or kvaerno5"
        )
    v, div_v = _stress_laplacian_and_v(sigma, params, grid)
    dsigma = params.E * div_v - params.C * (sigma - params.sigma_star(rho))
    flux = jnp.mean(rho) * v
    if params.D_rho is not None:
        flux = flux + _diffusive_flux(rho, params, grid)
    drho = -(flux[1:] - flux[:-1]) / grid.dx
    return drho, dsigma


def rhs(t, y, args):
    """Full method-of-lines right-hand side.

    Args:
        t: time (unused; autonomous system).
        y: ``(rho, sigma)``, each shape (N,): density (cells/length) and stress (force).
        args: ``(params, grid)``.

    Returns:
        ``(drho_dt, dsigma_dt)``, each shape (N,).
    """
    params, grid = args
    rho, sigma = y
    relax = params.C * (sigma - params.sigma_star(rho))
    v, div_v = _stress_laplacian_and_v(sigma, params, grid, relax, rho)
    flux = _advective_flux(rho, v, grid)
    if params.D_rho is not None:
        flux = flux + _diffusive_flux(rho, params, grid)
    drho = -(flux[1:] - flux[:-1]) / grid.dx
    dsigma = _modulus(rho, params) * div_v - relax
    return drho, dsigma
