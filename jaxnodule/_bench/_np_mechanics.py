"""NumPy baseline, part 2: energy with its hand-written gradient, equilibrium, the rules."""

from __future__ import annotations

import math
import os
import time

# One BLAS thread: scipy >= 1.15's L-BFGS-B calls BLAS on tiny vectors, and on a shared
# machine OpenBLAS threads contending for the cores made each solve ~15x slower (measured:
# 158 ms instead of 11 ms per solve on 2 busy cores). Set here for script use, and again at
# run time by :func:`limit_blas_threads` in case NumPy/SciPy were imported earlier.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.optimize import minimize  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402

from ._np_state import (
    SKIN,
    STALL_TOL,
    TOL,
    NPState,
)

# --------------------------------------------------------------------------------------
# energy and analytic gradient
# --------------------------------------------------------------------------------------


def energy_and_grad(x, st: NPState, p: dict, pairs=None):
    """Energy (F0 d0) and its gradient (N, 3) at degrees of freedom x = [r | phi].

    Terms (as :func:`jaxnodule.energy_fn` with all mechanisms on):
      Hooke      sum_l k (d_l - ell_l)^2 / 2
      bending    sum_l g [(1 - t_i.u_ij) + (1 - t_j.u_ji)]
      substrate  sum_i k0 |r_i - r0_i|^2 / 2 + g0 (phi_i - phi0_i)^2 / 2
      repulsion  sum_pairs k_rep max(d_core - d, 0)^2 / 2   (pairs: (P, 2) candidates)
    """
    n = x.shape[0]
    r = x[:, :2]
    phi = x[:, 2]
    i, j = st.li, st.lj
    dvec = r[j] - r[i]
    d = np.sqrt(np.einsum("ij,ij->i", dvec, dvec))
    d = np.maximum(d, 1e-15)
    u = dvec / d[:, None]

    # Hooke
    ext = d - st.ell
    e = 0.5 * p["k"] * np.dot(ext, ext)
    fd = p["k"] * ext  # dE/dd along u

    # bending: E = g sum (2 - (t_i - t_j).u)
    ai = phi[i] + st.thi
    aj = phi[j] + st.thj
    ci, si = np.cos(ai), np.sin(ai)
    cj, sj = np.cos(aj), np.sin(aj)
    g = p["g"]
    wx = ci - cj  # (t_i - t_j)
    wy = si - sj
    wu = wx * u[:, 0] + wy * u[:, 1]
    e += g * np.sum(2.0 - wu)
    # dE/du = -g w ; dE/d dvec = (I - u u^T) dE/du / d  (+ Hooke part fd u)
    gx = fd * u[:, 0] - g * (wx - wu * u[:, 0]) / d
    gy = fd * u[:, 1] - g * (wy - wu * u[:, 1]) / d
    # dE/dphi_i = g (sin ai ux - cos ai uy) ; dE/dphi_j = -g (sin aj ux - cos aj uy)
    gphi_i = g * (si * u[:, 0] - ci * u[:, 1])
    gphi_j = -g * (sj * u[:, 0] - cj * u[:, 1])

    grad = np.empty((n, 3))
    grad[:, 0] = np.bincount(j, gx, n) - np.bincount(i, gx, n)
    grad[:, 1] = np.bincount(j, gy, n) - np.bincount(i, gy, n)
    grad[:, 2] = np.bincount(i, gphi_i, n) + np.bincount(j, gphi_j, n)

    # substrate
    dr = r - st.r0
    dp = phi - st.phi0
    e += 0.5 * p["k0"] * np.sum(dr * dr) + 0.5 * p["g0"] * np.dot(dp, dp)
    grad[:, :2] += p["k0"] * dr
    grad[:, 2] += p["g0"] * dp

    # soft-core repulsion
    if pairs is not None and len(pairs) and p["k_rep"] > 0:
        a, b = pairs[:, 0], pairs[:, 1]
        pv = r[b] - r[a]
        pd = np.sqrt(np.einsum("ij,ij->i", pv, pv))
        ov = p["d_core"] - pd
        m = (ov > 0) & (pd > 1e-15)
        if np.any(m):
            a, b, pv, pd, ov = a[m], b[m], pv[m], pd[m], ov[m]
            e += 0.5 * p["k_rep"] * np.dot(ov, ov)
            coef = -p["k_rep"] * ov / pd  # dE/dd / d
            fx, fy = coef * pv[:, 0], coef * pv[:, 1]
            grad[:, 0] += np.bincount(b, fx, n) - np.bincount(a, fx, n)
            grad[:, 1] += np.bincount(b, fy, n) - np.bincount(a, fy, n)
    return e, grad


def energy(x, st, p, pairs=None) -> float:
    return energy_and_grad(x, st, p, pairs)[0]


def energy_longdouble(x, st: NPState, p: dict, pairs=None) -> np.longdouble:
    """The same energy evaluated in extended precision (x87 80-bit on x86-64).

    Used only for the line search of :func:`equilibrate` (``precise_energy=True``): in
    float64 the rounding of the O(N) energy, ~1e-14 F0 d0 at N = 400, exceeds the
    O(|g|^2) decrease of an L-BFGS step once max |g| is below ~1e-7, so L-BFGS-B cannot
    reach 1e-8. The gradient stays float64 (it has no such cancellation).
    """
    ld = np.longdouble
    x = x.astype(ld)
    r, phi = x[:, :2], x[:, 2]
    i, j = st.li, st.lj
    dv = r[j] - r[i]
    d = np.sqrt(dv[:, 0] ** 2 + dv[:, 1] ** 2)
    ext = d - st.ell.astype(ld)
    e = 0.5 * p["k"] * np.dot(ext, ext)
    ai = phi[i] + st.thi.astype(ld)
    aj = phi[j] + st.thj.astype(ld)
    wu = ((np.cos(ai) - np.cos(aj)) * dv[:, 0] + (np.sin(ai) - np.sin(aj)) * dv[:, 1]) / d
    e += p["g"] * np.sum(2.0 - wu)
    dr = r - st.r0.astype(ld)
    dp = phi - st.phi0.astype(ld)
    e += 0.5 * p["k0"] * np.sum(dr * dr) + 0.5 * p["g0"] * np.dot(dp, dp)
    if pairs is not None and len(pairs) and p["k_rep"] > 0:
        pv = r[pairs[:, 1]] - r[pairs[:, 0]]
        ov = np.maximum(p["d_core"] - np.sqrt(pv[:, 0] ** 2 + pv[:, 1] ** 2), 0.0)
        e += 0.5 * p["k_rep"] * np.dot(ov, ov)
    return e


def link_tension(st: NPState, p: dict) -> np.ndarray:
    """(M,) Hooke force k (d - ell), positive tensile; F0."""
    dvec = st.r[st.lj] - st.r[st.li]
    return p["k"] * (np.sqrt(np.einsum("ij,ij->i", dvec, dvec)) - st.ell)


def repulsion_pairs(r: np.ndarray, radius: float) -> np.ndarray:
    """(P, 2) all pairs closer than ``radius`` (cKDTree)."""
    return cKDTree(r).query_pairs(radius, output_type="ndarray")


# --------------------------------------------------------------------------------------
# equilibrium
# --------------------------------------------------------------------------------------


class Timer:
    """Accumulates energy+gradient evaluation counts and time."""

    def __init__(self):
        self.n_eval = 0
        self.t_eval = 0.0


def equilibrate(
    st: NPState,
    p: dict,
    tol: float = TOL,
    timer: Timer | None = None,
    max_restarts: int = 3,
    stall_tol: float = STALL_TOL,
    precise_energy: bool = False,
):
    """Minimise the energy over the free particles (in place); L-BFGS-B, warm start.

    L-BFGS-B stops at max |gradient| <= tol, or when its line search can no longer reduce
    the energy (``ftol=0``: no decrease at all). The latter happens at max |gradient| of
    order 1e-8 to 1e-7 for N = 400, where the energy decrease of a step, O(|g|^2), falls
    below the float64 rounding of an O(N) energy; that state is accepted as converged to
    round-off. Only a stop above ``stall_tol`` (a genuine stall) is retried with a fresh
    L-BFGS memory, at most ``max_restarts`` times. With ``precise_energy`` the energy
    value handed to L-BFGS-B is :func:`energy_longdouble` minus its value at the start of
    the solve (the gradient is the float64 one), which removes that floor.

    Returns:
        dict(residual, nit, nfev, success, restarts, refreshes): residual is the final
        max |dE/dx| over free degrees of freedom (F0 or F0 d0).
    """
    timer = timer or Timer()
    free = ~st.fixed
    x_hold = np.column_stack([st.r, st.phi])
    use_rep = p["k_rep"] > 0 and p["d_core"] > 0
    nit = nfev = restarts = refreshes = 0
    success = False
    residual = np.inf
    y = x_hold[free].ravel()
    while True:
        r_start = x_hold[:, :2].copy()
        r_start[free] = y.reshape(-1, 3)[:, :2]
        pairs = repulsion_pairs(r_start, p["d_core"] + SKIN) if use_rep else None

        e_ref = np.longdouble(0.0)
        if precise_energy:
            x = x_hold.copy()
            x[free] = y.reshape(-1, 3)
            e_ref = energy_longdouble(x, st, p, pairs)

        def fun(yv, pairs=pairs, e_ref=e_ref):
            t0 = time.perf_counter()
            x = x_hold.copy()
            x[free] = yv.reshape(-1, 3)
            e, gr = energy_and_grad(x, st, p, pairs)
            if precise_energy:
                e = float(energy_longdouble(x, st, p, pairs) - e_ref)
            out = gr[free].ravel()
            timer.t_eval += time.perf_counter() - t0
            timer.n_eval += 1
            return e, out

        res = minimize(
            fun,
            y,
            jac=True,
            method="L-BFGS-B",
            options=dict(gtol=tol, ftol=0.0, maxiter=20000, maxfun=40000),
        )
        nit += res.nit
        nfev += res.nfev
        y = res.x
        residual = float(np.max(np.abs(res.jac))) if res.jac.size else 0.0
        moved = 0.0
        if use_rep:
            moved = float(np.max(np.abs(y.reshape(-1, 3)[:, :2] - r_start[free]), initial=0.0))
        if use_rep and moved > 0.5 * SKIN:
            refreshes += 1  # pair list may be stale: refresh and continue
            continue
        if residual <= tol:
            success = True
            break
        if residual <= stall_tol or restarts >= max_restarts:
            break
        restarts += 1
    x = x_hold.copy()
    x[free] = y.reshape(-1, 3)
    st.r = np.ascontiguousarray(x[:, :2])
    st.phi = np.ascontiguousarray(x[:, 2])
    return dict(
        residual=residual,
        nit=nit,
        nfev=nfev,
        success=success,
        restarts=restarts,
        refreshes=refreshes,
    )


# --------------------------------------------------------------------------------------
# rules
# --------------------------------------------------------------------------------------


def adapt_rest_lengths(ell, d, p: dict, dt):
    """Exact frozen-geometry solution of eq. (link_adjust), as the JAX function."""
    rate = p["C"]
    lam = rate * p["k"] / p["F_star"]
    ell_star = d - p["F_star"] / p["k"]
    if rate > 0:
        t_lin = np.maximum((ell - d) / rate, 0.0)
    else:
        t_lin = np.full_like(ell, np.inf)
    lin = np.minimum(dt, t_lin)
    ell_a = ell - rate * lin
    rest = dt - lin
    return ell_star + (ell_a - ell_star) * np.exp(-lam * rest)


def drift_anchors(st: NPState, p: dict, dt):
    """Anchors relax toward the cell (eq. alpha and its angular twin), exact in dt."""
    fr = -math.expm1(-p["alpha"] * p["k0"] / p["F0"] * dt)
    fphi = -math.expm1(-p["beta"] * p["g0"] / p["F0"] * dt)
    st.r0 = st.r0 + fr * (st.r - st.r0)
    st.phi0 = st.phi0 + fphi * (st.phi - st.phi0)


def density_std(r, box: float, bin_size: float = 2.0, margin: float = 1.0) -> float:
    """S: std of particle counts in bin_size squares over [margin, L - margin]^2."""
    nb = max(int((box - 2 * margin) // bin_size), 1)
    f = (r - margin) / bin_size
    ij = np.floor(f).astype(np.int64)
    inside = np.all((f >= 0) & (ij < nb), axis=1)
    counts = np.bincount(ij[inside, 0] * nb + ij[inside, 1], minlength=nb * nb)
    return float(np.std(counts[: nb * nb].astype(float)))


def _logsumexp(a):
    if a.size == 0:
        return -np.inf
    m = np.max(a)
    return m + math.log(np.sum(np.exp(a - m)))
