"""Plain NumPy/SciPy reference implementation of the jaxnodule model: the speed baseline.

This is the code a competent scientist would write in NumPy/SciPy in a day for the same
model and rules as :mod:`jaxnodule._simulate`, and it is what the JAX benchmarks compare
against (run in the same session, on the same machine):

* energy (Hooke, bending, substrate, soft-core repulsion; fixed boundary band) and its
  hand-written analytic gradient, vectorised over links and repulsion pairs, scattered
  with ``np.bincount``;
* mechanical equilibrium after every step with ``scipy.optimize.minimize(method=
  "L-BFGS-B", jac=True)`` on the free degrees of freedom, warm-started from the previous
  state, asked for max |force|, |torque| <= 1e-8 (the JAX default ``NewtonCG.tol``),
  float64, ``ftol=0``. In float64 L-BFGS-B's energy line search stalls on round-off
  first: measured median residual 1.5e-7 over the first hour, 4e-7 over 16 h (max ~2e-6),
  i.e. the default baseline does *less* work than the JAX tolerance demands. With
  ``precise_energy=True`` (``--precise-energy``) the line search uses an
  extended-precision energy and reaches median ~8e-9 (max ~4e-8) at ~2.5x the cost per
  solve. Repulsion pairs come from ``scipy.spatial.cKDTree.query_pairs`` at the start of
  each solve, within d_core + a skin; if a particle moved more than half the skin during
  the solve the pairs are refreshed and the solve continues, so no overlap is missed;
* Voronoi neighbours from ``scipy.spatial.Delaunay`` on all positions after every
  equilibrium; insertion candidates are Delaunay edges shorter than d_max not yet linked;
* the same Gillespie rules (removal at A exp(F_t/F0), insertion at B (1 - d/d_max),
  waiting time Exp(1)/R cut at frame times), the same exact frozen-geometry rest-length
  adaptation plus noise sqrt(D dt) xi and floor ell_min, the same anchor drift, and the
  same frames (S = density_std, link count, cumulative event counts) every time unit.

The random numbers come from NumPy's PCG64, so a run is statistically, not bitwise, equal
to a JAX run. The initial state is taken from :func:`jaxnodule.init_state` (the only use
of JAX, once, before the clock starts) so both codes start from the identical layer.

Run:  python -m jaxnodule._bench._baseline_numpy --t-end 6        (1 h simulated)
      python -m jaxnodule._bench._baseline_numpy                  (default scene, 16 h = 96 units)
"""

from __future__ import annotations

import argparse
import ctypes
import math
import os
import time
from dataclasses import dataclass

# One BLAS thread: scipy >= 1.15's L-BFGS-B calls BLAS on tiny vectors, and on a shared
# machine OpenBLAS threads contending for the cores made each solve ~15x slower (measured:
# 158 ms instead of 11 ms per solve on 2 busy cores). Set here for script use, and again at
# run time by :func:`limit_blas_threads` in case NumPy/SciPy were imported earlier.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.optimize import minimize  # noqa: E402
from scipy.spatial import Delaunay, cKDTree  # noqa: E402

#: JAX default equilibrium tolerance (``NewtonCG.tol``): max |force|, |torque|.
TOL = 1e-8
#: A solve that stops above this residual is restarted (see :func:`equilibrate`).
STALL_TOL = 1e-6
#: Extra radius of the repulsion pair list (d0), as ``SimConfig.skin``.
SKIN = 0.2

PARAM_NAMES = (
    "A B C D k g k0 g0 F0 F_star alpha beta d_min d_max fixed_band k_rep d_core ell_min"
).split()


def limit_blas_threads(n_threads: int = 1) -> list[str]:
    """Set the thread count of every OpenBLAS loaded in this process (Linux); best effort.

    Returns:
        the paths of the libraries that were set.
    """
    try:
        with open("/proc/self/maps") as fh:
            maps = fh.read()
    except OSError:
        return []
    paths = sorted(
        {
            line.split()[-1]
            for line in maps.splitlines()
            if "openblas" in line.lower() and line.split()[-1].startswith("/")
        }
    )
    done = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in (
            "scipy_openblas_set_num_threads64_",
            "scipy_openblas_set_num_threads",
            "openblas_set_num_threads64_",
            "openblas_set_num_threads",
        ):
            fn = getattr(lib, name, None)
            if fn is not None:
                fn(ctypes.c_int(n_threads))
                done.append(path)
                break
    return done


# --------------------------------------------------------------------------------------
# parameters and state
# --------------------------------------------------------------------------------------


def as_param_dict(params=None) -> dict[str, float]:
    """Parameters as plain floats; ``None`` gives the defaults of :class:`jaxnodule.Params`.

    Accepts a ``jaxnodule.Params``, any object with those attributes, or a dict (missing
    keys take the defaults).
    """
    from jaxnodule._params import Params  # plain NumPy module; no JAX arrays involved

    base = Params()._asdict()
    if params is None:
        pass
    elif isinstance(params, dict):
        unknown = set(params) - set(base)
        if unknown:
            raise ValueError(f"unknown parameter(s) {sorted(unknown)}")
        base.update(params)
    else:
        base.update({k: getattr(params, k) for k in base})
    return {k: float(np.asarray(v)) for k, v in base.items()}


@dataclass
class NPState:
    """Model state in plain NumPy arrays; links are compact arrays (no free slots).

    Links are stored with i < j; t_{i,l} = (cos(phi_i + th_i), sin(phi_i + th_i)).
    """

    r: np.ndarray  # (N, 2)
    phi: np.ndarray  # (N,)
    r0: np.ndarray  # (N, 2)
    phi0: np.ndarray  # (N,)
    fixed: np.ndarray  # (N,) bool
    li: np.ndarray  # (M,) int
    lj: np.ndarray  # (M,) int
    ell: np.ndarray  # (M,)
    thi: np.ndarray  # (M,)
    thj: np.ndarray  # (M,)
    t: float = 0.0

    @property
    def n(self) -> int:
        return self.r.shape[0]

    @property
    def n_links(self) -> int:
        return self.li.shape[0]

    def copy(self) -> NPState:
        return NPState(
            *(np.array(getattr(self, f)) for f in "r phi r0 phi0 fixed li lj ell thi thj".split()),
            t=self.t,
        )


def initial_state(seed: int = 0, n: int = 400, box: float = 20.0, params=None) -> NPState:
    """The identical initial layer as :func:`jaxnodule.init_state`, as NumPy arrays.

    This is the only place JAX is used (once, before any timing).
    """
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    from jaxnodule._init import init_state
    from jaxnodule._params import Params

    p = Params(**as_param_dict(params))
    st = init_state(seed, n, box, p, dtype=jnp.float64)
    pa, lk = st.particles, st.links
    act = np.asarray(lk.active)
    i = np.asarray(lk.i)[act].astype(np.int64)
    j = np.asarray(lk.j)[act].astype(np.int64)
    thi = np.asarray(lk.theta_i, np.float64)[act]
    thj = np.asarray(lk.theta_j, np.float64)[act]
    swap = i > j  # keep i < j (swapping the ends swaps their directions)
    i[swap], j[swap] = j[swap], i[swap].copy()
    thi[swap], thj[swap] = thj[swap], thi[swap].copy()
    return NPState(
        r=np.array(pa.r, np.float64),
        phi=np.array(pa.phi, np.float64),
        r0=np.array(pa.r0, np.float64),
        phi0=np.array(pa.phi0, np.float64),
        fixed=np.array(pa.fixed, bool),
        li=i,
        lj=j,
        ell=np.array(lk.ell, np.float64)[act],
        thi=thi,
        thj=thj,
        t=0.0,
    )


def initial_state_numpy(seed: int = 0, n: int = 400, box: float = 20.0, params=None) -> NPState:
    """The same initial layer without JAX compilation: jaxnodule's NumPy RSA packing
    (:func:`jaxnodule._init.random_packing`, identical positions) and links between
    scipy Delaunay neighbours closer than d_max, stress-free (as ``make_links``).

    Equal to :func:`initial_state` except for degenerate (co-circular) Delaunay edges,
    which jaxnodule leaves out; a few seconds faster, for tests.
    """
    from jaxnodule._init import boundary_mask, random_packing

    p = as_param_dict(params)
    r = random_packing(n, box, p["d_min"], seed)
    e = delaunay_edges(r)
    dv = r[e[:, 1]] - r[e[:, 0]]
    d = np.sqrt(np.einsum("ij,ij->i", dv, dv))
    keep = d < p["d_max"]
    e, dv, d = e[keep], dv[keep], d[keep]
    ang = np.arctan2(dv[:, 1], dv[:, 0])
    return NPState(
        r=r,
        phi=np.zeros(n),
        r0=r.copy(),
        phi0=np.zeros(n),
        fixed=boundary_mask(r, box, p["fixed_band"]),
        li=e[:, 0].astype(np.int64),
        lj=e[:, 1].astype(np.int64),
        ell=d,
        thi=ang,
        thj=ang + np.pi,
        t=0.0,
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


def delaunay_edges(r) -> np.ndarray:
    """(E, 2) unique Delaunay edges (i < j) of all positions."""
    s = Delaunay(r).simplices
    e = np.concatenate([s[:, [0, 1]], s[:, [1, 2]], s[:, [0, 2]]])
    e.sort(axis=1)
    return np.unique(e, axis=0)


def _logsumexp(a):
    if a.size == 0:
        return -np.inf
    m = np.max(a)
    return m + math.log(np.sum(np.exp(a - m)))


# --------------------------------------------------------------------------------------
# the run
# --------------------------------------------------------------------------------------


def run_baseline(
    seed=0,
    n=400,
    box=20.0,
    t_end=96.0,
    params=None,
    progress=False,
    state: NPState | None = None,
    save_every: float = 1.0,
    tol: float = TOL,
    precise_energy: bool = False,
    blas_threads: int | None = 1,
    init: str = "jax",
):
    """Run the event-driven model in plain NumPy/SciPy and time it.

    Args:
        seed: seed of the initial state (``jaxnodule.init_state``) and of NumPy's RNG.
        n, box: N particles in an L x L square.
        t_end: end time, units of 1/B (96 = 16 h).
        params: ``jaxnodule.Params``, a dict of overrides, or None (defaults).
        progress: print one line per frame.
        state: optional initial :class:`NPState` (default: see ``init``).
        init: "jax" (:func:`initial_state`, from ``jaxnodule.init_state``, identical to
            the JAX run's start) or "numpy" (:func:`initial_state_numpy`, no compilation).
        save_every: frame interval, time units.
        tol: equilibrium tolerance on max |force|, |torque|.
        precise_energy: line search on the extended-precision energy (see
            :func:`equilibrate`).
        blas_threads: OpenBLAS threads during the run (None: leave as is).

    Returns:
        dict with ``frames`` (dict of arrays t, S, n_links, removals, insertions,
        refreshes, residual), ``final`` (NPState), ``links_initial`` and timing stats:
        wall_s, n_events, n_steps, events_per_s, solve_ms_mean, solve_ms_median,
        lbfgs_iter_mean, nfev_mean, eval_ms_mean, frac_energy_grad, delaunay_ms_per_step,
        delaunay_ms_per_event, frac_delaunay, max_residual, n_unconverged, ...
    """
    p = as_param_dict(params)
    if blas_threads is not None:
        limit_blas_threads(blas_threads)
    if state is not None:
        st = state.copy()
    elif init == "jax":
        st = initial_state(seed, n, box, params)
    elif init == "numpy":
        st = initial_state_numpy(seed, n, box, params)
    else:
        raise ValueError(f"init must be 'jax' or 'numpy', got {init!r}")
    rng = np.random.default_rng(seed)
    timer = Timer()
    solve_ms, solve_iters, solve_nfev, solve_res = [], [], [], []
    n_unconverged = n_restart = n_pair_refresh = 0
    max_res = 0.0
    t_delaunay = 0.0
    log_a, log_b = math.log(p["A"]), math.log(p["B"])
    links_initial = st.n_links

    def solve():
        nonlocal n_unconverged, n_restart, n_pair_refresh, max_res
        t0 = time.perf_counter()
        info = equilibrate(st, p, tol, timer, precise_energy=precise_energy)
        solve_ms.append(1e3 * (time.perf_counter() - t0))
        solve_iters.append(info["nit"])
        solve_nfev.append(info["nfev"])
        solve_res.append(info["residual"])
        n_unconverged += info["residual"] > STALL_TOL
        n_restart += info["restarts"]
        n_pair_refresh += info["refreshes"]
        max_res = max(max_res, info["residual"])
        return info["residual"]

    frames = {k: [] for k in "t S n_links removals insertions refreshes residual".split()}
    removals = insertions = refreshes = 0

    def save(residual):
        frames["t"].append(st.t)
        frames["S"].append(density_std(st.r, box))
        frames["n_links"].append(st.n_links)
        frames["removals"].append(removals)
        frames["insertions"].append(insertions)
        frames["refreshes"].append(refreshes)
        frames["residual"].append(residual)
        if progress:
            print(
                f"t={st.t:7.2f}  S={frames['S'][-1]:.3f}  links={st.n_links:5d}  "
                f"rem={removals:6d}  ins={insertions:6d}  "
                f"wall={time.perf_counter() - wall0:8.1f}s",
                flush=True,
            )

    n_frames = int(math.floor(t_end / save_every + 1e-9)) + 1
    wall0 = time.perf_counter()
    residual = solve()  # initial equilibrium (as initial_carry)
    tension = link_tension(st, p)
    save(residual)
    k = 1
    while k < n_frames:
        t_frame = k * save_every
        # --- geometry: Delaunay neighbours at the current equilibrium ---
        t0 = time.perf_counter()
        edges = delaunay_edges(st.r)
        t_delaunay += time.perf_counter() - t0
        ev = st.r[edges[:, 1]] - st.r[edges[:, 0]]
        de = np.sqrt(np.einsum("ij,ij->i", ev, ev))
        keys_links = np.minimum(st.li, st.lj) * n + np.maximum(st.li, st.lj)
        keys_edges = edges[:, 0] * n + edges[:, 1]
        ok = (de < p["d_max"]) & ~np.isin(keys_edges, keys_links)
        cand, dc = edges[ok], de[ok]

        # --- rates (log space) ---
        log_rem = log_a + np.maximum(tension, 0.0) / p["F0"]
        log_ins = log_b + np.log1p(-dc / p["d_max"])
        all_log = np.concatenate([log_rem, log_ins])
        log_total = _logsumexp(all_log)
        tau = rng.exponential() * math.exp(-log_total) if np.isfinite(log_total) else np.inf
        dt_limit = t_frame - st.t
        event = tau < dt_limit
        dt = tau if event else dt_limit

        # --- deterministic parts over dt, geometry frozen ---
        dl = st.r[st.lj] - st.r[st.li]
        d_links = np.sqrt(np.einsum("ij,ij->i", dl, dl))
        ell = adapt_rest_lengths(st.ell, d_links, p, dt)
        ell = ell + math.sqrt(p["D"] * dt) * rng.standard_normal(ell.shape)
        st.ell = np.maximum(ell, p["ell_min"])
        drift_anchors(st, p, dt)

        # --- the event ---
        if event:
            prob = np.exp(all_log - log_total)
            choice = int(np.searchsorted(np.cumsum(prob), rng.uniform() * prob.sum()))
            choice = min(choice, all_log.size - 1)
            m = st.n_links
            if choice < m:
                keep = np.ones(m, bool)
                keep[choice] = False
                for f in ("li", "lj", "ell", "thi", "thj"):
                    setattr(st, f, getattr(st, f)[keep])
                removals += 1
            else:
                a, b = cand[choice - m]
                dv = st.r[b] - st.r[a]
                ang = math.atan2(dv[1], dv[0])
                st.li = np.append(st.li, a)
                st.lj = np.append(st.lj, b)
                st.ell = np.append(st.ell, math.hypot(dv[0], dv[1]))
                st.thi = np.append(st.thi, ang - st.phi[a])
                st.thj = np.append(st.thj, ang + math.pi - st.phi[b])
                insertions += 1
            st.t = st.t + dt
        else:
            refreshes += 1
            st.t = t_frame

        residual = solve()
        tension = link_tension(st, p)
        if not (np.all(np.isfinite(st.r)) and np.all(np.isfinite(tension))):
            raise FloatingPointError(f"non-finite state at t = {st.t}")
        if not event:
            save(residual)
            k += 1
    wall = time.perf_counter() - wall0

    n_events = removals + insertions
    n_steps = len(solve_ms) - 1
    solve_total = sum(solve_ms) / 1e3
    return dict(
        frames={k_: np.asarray(v) for k_, v in frames.items()},
        final=st,
        links_initial=links_initial,
        links_final=st.n_links,
        removals=removals,
        insertions=insertions,
        refreshes=refreshes,
        wall_s=wall,
        n_events=n_events,
        n_steps=n_steps,
        n_solves=len(solve_ms),
        events_per_s=n_events / wall,
        solve_ms_mean=float(np.mean(solve_ms)),
        solve_ms_median=float(np.median(solve_ms)),
        solve_s_total=solve_total,
        frac_solve=solve_total / wall,
        lbfgs_iter_mean=float(np.mean(solve_iters)),
        lbfgs_iter_median=float(np.median(solve_iters)),
        nfev_mean=float(np.mean(solve_nfev)),
        eval_ms_mean=1e3 * timer.t_eval / max(timer.n_eval, 1),
        n_eval=timer.n_eval,
        frac_energy_grad=timer.t_eval / wall,
        frac_energy_grad_of_solve=timer.t_eval / solve_total,
        delaunay_s_total=t_delaunay,
        delaunay_ms_per_step=1e3 * t_delaunay / max(n_steps, 1),
        delaunay_ms_per_event=1e3 * t_delaunay / max(n_events, 1),
        frac_delaunay=t_delaunay / wall,
        max_residual=max_res,
        median_residual=float(np.median(solve_res)),
        frac_residual_below_tol=float(np.mean(np.asarray(solve_res) <= tol)),
        final_residual=float(frames["residual"][-1]),
        n_unconverged=n_unconverged,
        n_lbfgs_restarts=n_restart,
        n_pair_refreshes=n_pair_refresh,
    )


def format_table(out: dict, args=None) -> str:
    rows = [
        (
            "scene",
            f"N={args.n} L={args.box} t_end={args.t_end} seed={args.seed} "
            f"precise_energy={args.precise_energy}"
            if args
            else "",
        ),
        ("wall time", f"{out['wall_s']:.2f} s"),
        (
            "events (removals + insertions)",
            f"{out['n_events']} ({out['removals']} + {out['insertions']})",
        ),
        ("steps (events + frame refreshes)", f"{out['n_steps']}"),
        ("events / s", f"{out['events_per_s']:.2f}"),
        ("equilibrium solve, mean", f"{out['solve_ms_mean']:.2f} ms"),
        ("equilibrium solve, median", f"{out['solve_ms_median']:.2f} ms"),
        (
            "L-BFGS iterations / solve, mean (median)",
            f"{out['lbfgs_iter_mean']:.1f} ({out['lbfgs_iter_median']:.0f})",
        ),
        ("energy+grad evaluations / solve, mean", f"{out['nfev_mean']:.1f}"),
        ("energy+grad evaluation, mean", f"{out['eval_ms_mean']:.3f} ms"),
        ("fraction of wall in energy+grad", f"{out['frac_energy_grad']:.3f}"),
        ("fraction of solve time in energy+grad", f"{out['frac_energy_grad_of_solve']:.3f}"),
        ("fraction of wall in solves", f"{out['frac_solve']:.3f}"),
        (
            "Delaunay per step (per event)",
            f"{out['delaunay_ms_per_step']:.3f} ms ({out['delaunay_ms_per_event']:.3f} ms)",
        ),
        ("fraction of wall in Delaunay", f"{out['frac_delaunay']:.3f}"),
        (
            "equilibrium residual max / median / last",
            f"{out['max_residual']:.2e} / {out['median_residual']:.2e} / "
            f"{out['final_residual']:.2e}",
        ),
        ("solves with residual <= 1e-8", f"{100 * out['frac_residual_below_tol']:.1f} %"),
        (
            f"solves > {STALL_TOL:g} / L-BFGS restarts / pair refreshes",
            f"{out['n_unconverged']} / {out['n_lbfgs_restarts']} / {out['n_pair_refreshes']}",
        ),
        ("links initial -> final", f"{out['links_initial']} -> {out['links_final']}"),
        ("S initial -> final", f"{out['frames']['S'][0]:.3f} -> {out['frames']['S'][-1]:.3f}"),
    ]
    w = max(len(a) for a, _ in rows)
    return "\n".join(f"{a:<{w}}  {b}" for a, b in rows)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--t-end", type=float, default=96.0, help="end time, units of 1/B")
    ap.add_argument("--n", type=int, default=400)
    ap.add_argument("--box", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--progress", action="store_true", help="print one line per frame")
    ap.add_argument(
        "--precise-energy",
        action="store_true",
        help="line search on the extended-precision energy (reaches max |g| <= 1e-8)",
    )
    ap.add_argument(
        "--init",
        choices=("jax", "numpy"),
        default="jax",
        help="initial state from jaxnodule.init_state (default) or the NumPy rebuild",
    )
    args = ap.parse_args(argv)
    out = run_baseline(
        args.seed,
        args.n,
        args.box,
        args.t_end,
        progress=args.progress,
        precise_energy=args.precise_energy,
        init=args.init,
    )
    print(format_table(out, args))
    return out


if __name__ == "__main__":
    main()
