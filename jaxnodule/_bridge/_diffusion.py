"""The effective density diffusion D_ρ: the cells' random walk relative to their neighbours.

The continuum's ∂ρ/∂t + ∂(vρ)/∂x = D_ρ ∂²ρ/∂x² has a diffusive flux that the paper sets to
0. In the particle model each removal and insertion, and the rest-length noise D, changes
the forces on a few cells; they move, and since the anchor drift follows them (eq. alpha)
the move is not undone. Superposed on the collective flow v (the σ-gradient the continuum
describes) each cell therefore walks at random. For walkers that are independent of each
other the density diffuses with their diffusivity, D_ρ = D_self, which sets the
short-wavelength cut-off of s(q): s+ → C̃σ*'ρ0/Ẽ − D_ρ q² at large q
(``continuum.dispersion_relation`` with ``D_rho``).

**The estimator** (:func:`relative_diffusivity`). Over a lag Δ each cell's displacement
u_i has its neighbourhood mean ū_i (cells within ``radius`` of it at the base time, itself
excluded) subtracted: the collective flow is smooth on that scale, so u_i − ū_i is the
cell's own walk. For independent walkers with n_i neighbours
E|u_i − ū_i|² = 4 D Δ (1 + 1/n_i), so each cell's squared relative displacement is divided
by 1 + 1/n_i. A linear flow u = G r leaves G(r_i − r̄_i), the offset of the cell from its
neighbours' centroid, a fraction of d0 per unit strain; over the lags used the strain is
small. D is the slope of the corrected mean square against Δ (the intercept takes the
short-time elastic jitter), over cells inside the interior window.

This is an estimate, not a derivation: neighbouring cells are coupled by their links, so
their walks are not independent, and D_self need not equal the collective D_ρ. The
bridge benchmark compares the s(q) that it predicts with the measured one.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class DiffusivityResult(NamedTuple):
    """Outcome of :func:`relative_diffusivity`.

    Attributes:
        diffusivity: D from the slope of msd against lag, d0²/(unit of t).
        lags: (L,) the lags, units of t.
        msd: (L,) corrected mean square relative displacement, d0².
        intercept: the fit's intercept (short-time jitter), d0².
        neighbours: mean n_i.
    """

    diffusivity: float
    lags: np.ndarray
    msd: np.ndarray
    intercept: float
    neighbours: float


def relative_diffusivity(
    r,
    t,
    window,
    *,
    radius: float = 2.0,
    lags=(1.0, 2.0, 3.0, 4.0),
    t_from: float = 0.0,
    t_to: float | None = None,
) -> DiffusivityResult:
    """Diffusivity of cells relative to their neighbourhood (module docstring).

    Args:
        r: (F, N, 2) positions, d0 (e.g. :class:`GrowthRun` ``.r``).
        t: (F,) frame times, equally spaced.
        window: (x0, x1, y0, y1): only cells inside at the base time are averaged.
        radius: neighbourhood radius, d0.
        lags: lags Δ, multiples of the frame interval, units of t.
        t_from: first base time.
        t_to: last frame time used (default the last).

    Returns:
        :class:`DiffusivityResult`.
    """
    r = np.asarray(r, float)
    t = np.asarray(t, float)
    if r.ndim != 3 or r.shape[0] != t.size or t.size < 2:
        raise ValueError(f"r has shape {r.shape} and t {t.shape}: need (F, N, 2) and (F,)")
    if not radius > 0:
        raise ValueError(f"radius={radius} must be > 0")
    dt = float(t[1] - t[0])
    steps = np.rint(np.asarray(lags, float) / dt).astype(int)
    if np.any(steps < 1) or np.any(np.abs(steps * dt - np.asarray(lags, float)) > 1e-9 * dt):
        raise ValueError(f"lags {lags} must be positive multiples of the frame interval {dt}")
    last = t.size - 1 if t_to is None else int(np.searchsorted(t, t_to + 1e-9 * dt) - 1)
    first = int(np.searchsorted(t, t_from - 1e-9 * dt))
    if last - int(steps.max()) < first:
        raise ValueError(f"the frames from t = {t_from} are too few for lags up to {max(lags)}")
    x0, x1, y0, y1 = window
    acc = np.zeros(steps.size)
    cnt = np.zeros(steps.size)
    nbs = []
    # the neighbourhood depends only on the base frame: built once, used for every lag
    for f in range(first, last - int(steps.min()) + 1):
        p = r[f]
        d2 = np.sum((p[:, None, :] - p[None, :, :]) ** 2, axis=-1)
        nb = d2 < radius**2
        np.fill_diagonal(nb, False)
        n_i = nb.sum(axis=1)
        inside = (p[:, 0] > x0) & (p[:, 0] < x1) & (p[:, 1] > y0) & (p[:, 1] < y1)
        ok = inside & (n_i > 0)
        if f + int(steps[0]) <= last:
            nbs.append(n_i[ok].mean())
        for li, m in enumerate(steps):
            if f + m > last:
                continue
            u = r[f + m] - p
            ubar = (nb @ u) / np.maximum(n_i, 1)[:, None]
            rel2 = np.sum((u - ubar) ** 2, axis=1) / (1.0 + 1.0 / np.maximum(n_i, 1))
            acc[li] += float(rel2[ok].sum())
            cnt[li] += int(ok.sum())
    msd = acc / np.maximum(cnt, 1)
    lag_t = steps * dt
    slope, icpt = np.polyfit(lag_t, msd, 1)
    return DiffusivityResult(
        diffusivity=float(slope / 4.0),
        lags=lag_t,
        msd=msd,
        intercept=float(icpt),
        neighbours=float(np.mean(nbs)),
    )
