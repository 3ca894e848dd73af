"""The particle model's own dispersion relation: growth rates of density Fourier modes.

The continuum's linear theory (docs/continuum.md) predicts that a density perturbation
∝ exp(st + iq·x) of the uniform, tensioned state grows at s+(|q|). This module measures s
in the particle model itself, in the linear regime of a homogeneous remodelled layer.

**The experiment** (:func:`prepare_layer`, then :func:`grow_layer`; one seed):

1. *Preparation.* The layer is made (``init_state``) and remodels with every rule but the
   anchor drift (:data:`STEADY_MECHANISMS`) for ``prep_hours``: links turn over and adapt
   until their statistics are steady, and since the anchors cannot move no pattern grows
   (the same state ``steady_tension`` measures σ* on). Leap mode (``prep_leap_tau``) may be
   used here: only the final state matters, and its tension distribution relaxes within
   ~2/λ (λ = C k d0/F* ≈ 0.83/T) once the exact run starts; the fit skips that time.
2. *Growth.* The clock is reset and the full model runs, drift included, in exact mode
   (``leap_tau = 0``) or in leap mode for comparison. Cell and anchor positions are saved
   every ``save_every``. The anchors carry the cells (eq. alpha), so their density is
   the coarse density the continuum describes. The cells add a fast jitter about their
   anchors, driven by turnover, which decorrelates at the anchor rate αk0.

**Why a tapered window and not a periodic box.** The fixed band breaks translation
invariance. A periodic box would need minimum-image geometry in the energy, in the
certified Voronoi search, in insertion and in S. Here the modes are taken over the interior
window (the box shrunk by the band plus ``margin``) with a separable Hann taper
w = sin²(πu) sin²(πv), which vanishes with its derivative at the window's edge, so the
band and the cells next to it do not enter. What this costs, and how it is checked:

* the longest wavelength is the window side W, not L;
* each mode averages the spectrum over the taper's main lobe (±2 bins of 2π/W), so a
  window mode n samples s(q) over |q − q_n| ≲ 4π/W; :func:`taper_kernel` gives the exact
  weights, and :func:`windowed_rate` the continuum's prediction seen through them;
* a boundary layer at the band would show as a dependence on ``margin``; the benchmark
  reports s(q) at two margins.

**The estimator** (:func:`mode_growth`). For a linear Markov system a mode's conditional
mean obeys E[a(t + Δ) | a(t)] = e^{sΔ} a(t) (for the ρ–σ pair, a sum of e^{s+Δ} and
e^{s−Δ}, and the s− part is gone after Δ ≫ 1/|s−| ≈ 1/C̃). So

    R(Δ) = Σ Re a(t + Δ) a*(t) / Σ |a(t)|²,

summed over the modes of a shell, the base times t of the fit window and the seeds, is
∝ e^{s+Δ}, and s is the slope of log R(Δ) over a range of lags. The slope cancels the
unknown weight of the s+ mode in |a(t)|², so neither the initial spectrum nor the noise
that keeps feeding the modes biases it (unlike the slope of log-power, which is 2s only
once growth dominates the noise). It also works for decaying modes. Errors are
delete-one jackknife over seeds: seeds are independent layers; modes and frames of one
layer are not independent of each other.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .._core import PER_HOUR, Params, SimConfig, State, init_state, simulate
from ._steady import STEADY_MECHANISMS


class GrowthRun(NamedTuple):
    """Frames of one growth run (:func:`grow_layer`).

    Attributes:
        t: (F,) times since the drift was switched on, units of 1/B.
        r: (F, N, 2) cell positions, d0.
        r0: (F, N, 2) anchor positions, d0 (the substrate attachments that carry the cells:
            the coarse density the continuum describes, without the cells' fast jitter
            about their anchors).
        S: (F,) the model's coarse-grained density s.d.
        box: side L of the layer, d0.
        removals: removal events in the growth phase.
        insertions: insertion events in the growth phase.
        final: the :class:`jaxnodule.State` at the end (its clock reset to 0), so that a
            run with ``alpha = beta = 0`` can serve as a preparation that reuses the
            growth phase's compiled loop (anchors that never move: the drift rule with
            zero rates is the drift switched off).
    """

    t: np.ndarray
    r: np.ndarray
    r0: np.ndarray
    S: np.ndarray
    box: float
    removals: int
    insertions: int
    final: State


def prepare_layer(
    params: Params = Params(),
    *,
    n: int = 400,
    density: float = 1.0,
    seed: int = 0,
    prep_hours: float = 6.0,
    prep_leap_tau: float = 0.5,
) -> State:
    """Make a layer and let it remodel with its anchors fixed (step 1 of the module docstring).

    Args:
        params: physical parameters.
        n: cells N; L = (N/ρ)^(1/2).
        density: ρ, cells per d0².
        seed: seed of the layer and of the preparation's events.
        prep_hours: remodelling time without drift (h); 0 returns the fresh layer.
        prep_leap_tau: leap window of the preparation (0: exact mode).

    Returns:
        The remodelled :class:`jaxnodule.State`, its clock reset to 0.
    """
    if not (density > 0 and prep_hours >= 0):
        raise ValueError(
            f"density={density}, prep_hours={prep_hours}: need density > 0 and prep_hours >= 0"
        )
    box = math.sqrt(n / float(density))
    state = init_state(seed=seed, n=n, box=box, params=params)
    if prep_hours > 0:
        prep = simulate(
            params,
            state,
            seed=seed,
            t_end_h=prep_hours,
            config=SimConfig(
                box=box,
                mechanisms=STEADY_MECHANISMS,
                leap_tau=prep_leap_tau,
                save_every=prep_hours * PER_HOUR,
            ),
            chunk_frames=2,
        )
        state = prep.final.state
    return state._replace(t=jnp.zeros((), state.t.dtype))


def grow_layer(
    state: State,
    params: Params = Params(),
    *,
    box: float,
    seed: int = 0,
    hours: float = 2.0,
    leap_tau: float = 0.0,
    save_every: float = 0.5,
) -> GrowthRun:
    """Switch the anchor drift on and save the frames (step 2 of the module docstring).

    Args:
        state: the layer, e.g. from :func:`prepare_layer` (its clock should be 0).
        params: physical parameters.
        box: side L of the layer, d0.
        seed: seed of the layer; the growth phase's events use the independent stream
            ``seed + 2**20``, not the preparation's.
        hours: length of the growth phase (h).
        leap_tau: 0 (default) runs exact mode; > 0 leap mode with that window.
        save_every: frame interval, units of 1/B.

    Returns:
        :class:`GrowthRun`.
    """
    if not (hours > 0 and save_every > 0):
        raise ValueError(f"hours={hours}, save_every={save_every}: both must be > 0")
    anchors = []
    # frames hold cell positions only; the anchors are read from the state after each
    # frame (one chunk per frame: the callback sees the state at its frame's time)
    traj = simulate(
        params,
        state,
        seed=seed + 2**20,
        t_end_h=hours,
        config=SimConfig(box=box, leap_tau=leap_tau, save_every=float(save_every)),
        chunk_frames=1,
        on_chunk=lambda frames, carry: anchors.append(np.asarray(carry.state.particles.r0)),
    )
    fr = traj.frames
    return GrowthRun(
        t=np.asarray(fr.t),
        r=np.asarray(fr.r),
        r0=np.asarray(anchors),
        S=np.asarray(fr.S),
        box=float(box),
        removals=int(traj.final.counters.removals),
        insertions=int(traj.final.counters.insertions),
        final=traj.final.state._replace(t=jnp.zeros((), traj.final.state.t.dtype)),
    )


def _hann_coefficient(n):
    """∫₀¹ sin²(πu) e^{−2πinu} du for integer n: 1/2, −1/4 (|n| = 1), else 0."""
    n = np.asarray(n)
    return np.where(n == 0, 0.5, np.where(np.abs(n) == 1, -0.25, 0.0))


def window_modes(n_max: int) -> np.ndarray:
    """Half-plane of integer wavevectors n with 0 < |n| ≤ n_max + 1/2, (K, 2).

    q = 2π n/W. The other half (−n) holds the complex conjugates of a real field.
    """
    rng = range(-n_max, n_max + 1)
    ns = [
        (a, b)
        for a in range(0, n_max + 1)
        for b in rng
        if (a > 0 or b > 0) and a * a + b * b <= (n_max + 0.5) ** 2
    ]
    return np.asarray(ns, int)


def density_modes(r, window, n_max: int = 8):
    """Hann-tapered density Fourier amplitudes of point positions over a square window.

    δρ̂(q_n) = Σ_i w(r_i) e^{−i q_n·(r_i − x_0)} − ρ̄_w ∫ w e^{−i q_n·(x − x_0)} dx,

    w = sin²(πu) sin²(πv) with (u, v) the position in the window scaled to [0, 1]²;
    ρ̄_w = Σ_i w_i/∫w is the window's mean density, so the uniform part (nonzero only for
    |n_x|, |n_y| ≤ 1) is removed exactly. For independent uniform points
    E|δρ̂|²/Σw_i² → 1 (an ideal gas has P = 1).

    Args:
        r: (..., N, 2) positions, d0.
        window: (x0, x1, y0, y1), d0; must be square.
        n_max: largest |n| kept.

    Returns:
        (ns (K, 2) integer wavevectors, q (K,) |q| in 1/d0, amp (..., K) complex,
        norm (...,) Σ w_i²).
    """
    x0, x1, y0, y1 = (float(v) for v in window)
    side = x1 - x0
    if not (side > 0 and abs((y1 - y0) - side) <= 1e-9 * side):
        raise ValueError(f"window {window} must be a non-empty square")
    r = np.asarray(r, float)
    u = (r[..., 0] - x0) / side
    v = (r[..., 1] - y0) / side
    inside = (u > 0) & (u < 1) & (v > 0) & (v < 1)
    w = np.where(inside, np.sin(np.pi * u) ** 2 * np.sin(np.pi * v) ** 2, 0.0)
    ns = window_modes(n_max)
    phase = np.exp(-2j * np.pi * (u[..., None] * ns[:, 0] + v[..., None] * ns[:, 1]))
    amp = np.einsum("...i,...ik->...k", w, phase)
    # ∫w over the unit square is 1/4; the uniform field's transform is ρ̄_w·H(n_x)H(n_y)
    mean_w = w.sum(axis=-1) / 0.25
    amp = amp - mean_w[..., None] * _hann_coefficient(ns[:, 0]) * _hann_coefficient(ns[:, 1])
    q = 2 * np.pi * np.hypot(ns[:, 0], ns[:, 1]) / side
    return ns, q, amp, (w**2).sum(axis=-1)


def shells(ns) -> np.ndarray:
    """Shell index round(|n|) of each wavevector (K,)."""
    ns = np.asarray(ns)
    return np.rint(np.hypot(ns[:, 0], ns[:, 1])).astype(int)


class ModeGrowth(NamedTuple):
    """Growth rates of density modes by shell (:func:`mode_growth`); rates in 1/T.

    Attributes:
        shell: (S,) shell index k (|n| rounded); q = 2πk/W.
        q: (S,) mean |q| of the shell's modes, 1/d0.
        modes: (S,) modes per shell and seed (half plane).
        rate: (S,) s from the lag regression, 1/T; NaN where R(Δ) ≤ 0 at some lag (the
            shell decorrelated within the lags: use shorter lags).
        se: (S,) its delete-one jackknife error over seeds.
        power_rate: (S,) half the slope of log⟨|a|²⟩ over the fit window (the naive
            estimator, 2s only once growth dominates the noise), 1/T.
        power_se: (S,) its jackknife error.
        power: (S, F) ⟨|a|²⟩/⟨Σw²⟩ per frame (P = 1 for an ideal gas).
        seeds: number of seeds.
        lags: the lags Δ used, units of 1/B.
    """

    shell: np.ndarray
    q: np.ndarray
    modes: np.ndarray
    rate: np.ndarray
    se: np.ndarray
    power_rate: np.ndarray
    power_se: np.ndarray
    power: np.ndarray
    seeds: int
    lags: np.ndarray


def _lag_rate(num, den, lags):
    """OLS slope of log R(Δ) against Δ; num (L,), den scalar. NaN where R ≤ 0."""
    ratio = num / den
    if np.any(ratio <= 0):
        return np.nan
    return float(np.polyfit(lags, np.log(ratio), 1)[0])


def _shell_rates(nk, dk, pk, lag_t, tf, fit_frames, sel):
    """(lag-regression s, half the log-power slope) of one shell over the seeds ``sel``."""
    s = _lag_rate(nk[sel].sum(axis=0), dk[sel].sum(), lag_t)
    p = pk[sel].mean(axis=0)[fit_frames]
    ps = 0.5 * float(np.polyfit(tf, np.log(p), 1)[0]) if np.all(p > 0) else np.nan
    return s, ps


def mode_growth(
    amps,
    t,
    ns,
    *,
    q=None,
    t_from: float = 2.0,
    t_to: float | None = None,
    lags=(2.0, 3.0, 4.0, 5.0, 6.0),
    norm=None,
) -> ModeGrowth:
    """Growth rate s per shell from mode amplitudes of independent seeds.

    Args:
        amps: (seeds, F, K) complex mode amplitudes (:func:`density_modes`).
        t: (F,) frame times, units of 1/B, equally spaced.
        ns: (K, 2) integer wavevectors.
        q: (K,) |q| of the modes (default |n|, i.e. q in units of 2π/W).
        t_from: first base time of the fit window, 1/B (skips the switch-on transient).
        t_to: last frame time used (default: the last frame).
        lags: lags Δ of the regression, 1/B (multiples of the frame interval).
        norm: (seeds, F) Σw² per frame for the normalised power (default 1).

    Returns:
        :class:`ModeGrowth`.
    """
    amps = np.asarray(amps)
    if amps.ndim != 3 or amps.shape[0] < 2:
        raise ValueError(f"amps has shape {amps.shape}: need (seeds >= 2, frames, modes)")
    t = np.asarray(t, float)
    dt = float(t[1] - t[0])
    lag_steps = np.rint(np.asarray(lags, float) / dt).astype(int)
    if np.any(np.abs(lag_steps * dt - np.asarray(lags)) > 1e-9 * dt) or np.any(lag_steps < 1):
        raise ValueError(f"lags {lags} must be positive multiples of the frame interval {dt}")
    last = t.size - 1 if t_to is None else int(np.searchsorted(t, t_to + 1e-9 * dt) - 1)
    first = int(np.searchsorted(t, t_from - 1e-9 * dt))
    n_base = last - int(lag_steps.max()) - first + 1
    if n_base < 1:
        raise ValueError(
            f"fit window [{t_from}, {t[last]}] is too short for lags up to {max(lags)}"
        )
    base = slice(first, first + n_base)
    sh = shells(ns)
    q = np.hypot(ns[:, 0], ns[:, 1]) if q is None else np.asarray(q)
    keys = np.unique(sh)
    norm = np.ones(amps.shape[:2]) if norm is None else np.asarray(norm, float)
    a0 = amps[:, base, :]
    # per seed and shell: numerators (lags), denominator, power per frame
    num = np.stack(
        [
            np.real(amps[:, first + m : first + m + n_base, :] * np.conj(a0)).sum(axis=1)
            for m in lag_steps
        ],
        axis=1,
    )  # (seeds, L, K)
    den = (np.abs(a0) ** 2).sum(axis=1)  # (seeds, K)
    pw = np.abs(amps) ** 2  # (seeds, F, K)
    n_seeds = amps.shape[0]
    lag_t = lag_steps * dt
    fit_frames = slice(first, last + 1)
    rows = {k: [] for k in ("rate", "se", "prate", "pse", "q", "m", "power")}
    for k in keys:
        m = sh == k
        nk = num[:, :, m].sum(axis=2)  # (seeds, L)
        dk = den[:, m].sum(axis=1)  # (seeds,)
        pk = pw[:, :, m].mean(axis=2)  # (seeds, F)
        tf = t[fit_frames]

        s_all, p_all = _shell_rates(nk, dk, pk, lag_t, tf, fit_frames, np.ones(n_seeds, bool))
        jk = np.array(
            [
                _shell_rates(nk, dk, pk, lag_t, tf, fit_frames, np.arange(n_seeds) != i)
                for i in range(n_seeds)
            ]
        )
        fac = (n_seeds - 1) / n_seeds
        rows["rate"].append(s_all)
        rows["se"].append(float(np.sqrt(fac * np.sum((jk[:, 0] - jk[:, 0].mean()) ** 2))))
        rows["prate"].append(p_all)
        rows["pse"].append(float(np.sqrt(fac * np.sum((jk[:, 1] - jk[:, 1].mean()) ** 2))))
        rows["q"].append(float(q[m].mean()))
        rows["m"].append(int(m.sum()))
        rows["power"].append(pk.mean(axis=0) / norm.mean(axis=0))
    return ModeGrowth(
        shell=keys,
        q=np.asarray(rows["q"]),
        modes=np.asarray(rows["m"]),
        rate=np.asarray(rows["rate"]),
        se=np.asarray(rows["se"]),
        power_rate=np.asarray(rows["prate"]),
        power_se=np.asarray(rows["pse"]),
        power=np.asarray(rows["power"]),
        seeds=n_seeds,
        lags=lag_t,
    )


def taper_kernel(nu) -> np.ndarray:
    """|∫₀¹ sin²(πu) e^{−2πiνu} du|² / (1/4) for real ν (bins of 2π/W); 1 at ν = 0.

    The closed form |sin(πν)| / (2π|ν(1 − ν²)|), continued at ν = 0 (1/2) and ν = ±1
    (1/4).
    """
    nu = np.abs(np.asarray(nu, float))
    with np.errstate(divide="ignore", invalid="ignore"):
        h = np.abs(np.sin(np.pi * nu)) / (2 * np.pi * nu * np.abs(1 - nu**2))
    h = np.where(nu < 1e-9, 0.5, h)
    h = np.where(np.abs(nu - 1) < 1e-9, 0.25, h)
    return (h / 0.5) ** 2


def windowed_rate(rate_fn, n, side, *, lags=(2.0, 3.0, 4.0, 5.0, 6.0), t_base=None, grid=8):
    """The lag estimator's value for a continuum field seen through the Hann taper.

    For a field whose Fourier modes grow independently at s(q) from a white spectrum,
    the windowed amplitude at q_n mixes the modes q_n + κ with weight taper_kernel(κ) per
    axis, so R(Δ) = Σ_κ K(κ) e^{s(q)(2t + Δ)} / Σ_κ K(κ) e^{2 s(q) t}, averaged over the
    base times t. This returns the slope of log R(Δ), what :func:`mode_growth` would
    report for that continuum.

    Args:
        rate_fn: s(q) for an array of |q| (1/d0 → 1/T).
        n: (2,) integer wavevector of the window mode.
        side: window side W, d0.
        lags: as in :func:`mode_growth`.
        t_base: (B,) base times, 1/B (default a single t = 0).
        grid: sub-bins per bin of the κ quadrature (over ±6 bins).

    Returns:
        The windowed rate, 1/T.
    """
    k1 = np.arange(-6 * grid, 6 * grid + 1) / grid
    kx, ky = np.meshgrid(k1, k1, indexing="ij")
    wts = taper_kernel(kx) * taper_kernel(ky)
    qx = 2 * np.pi * (n[0] + kx) / side
    qy = 2 * np.pi * (n[1] + ky) / side
    s = np.asarray(rate_fn(np.hypot(qx, qy).ravel()), float).reshape(kx.shape)
    tb = np.zeros(1) if t_base is None else np.asarray(t_base, float)
    lags = np.asarray(lags, float)
    num = np.array([sum((wts * np.exp(s * (2 * tt + d))).sum() for tt in tb) for d in lags])
    den = sum((wts * np.exp(2 * s * tt)).sum() for tt in tb)
    return float(np.polyfit(lags, np.log(num / den), 1)[0])
