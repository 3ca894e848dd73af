"""Structure factor and characteristic spacing of the density pattern (NumPy, host side).

Smaller substrate-adhesion drift α gives smaller and closer clusters (Fig. adhAdj); the
dominant wavelength of the density field measures it without any threshold.

Definition (the paper gives none; the choice and its reasons):

* **Characteristic spacing** (:func:`characteristic_spacing`): the dominant wavelength
  2π/k* of the radially averaged structure factor of the binned density field, k* the
  highest peak between wavelengths 2 d0 (single-cell packing excluded) and L/2, refined
  below the shell width 2π/L on the zero-padded transform (the box is not periodic). It
  complements the centroid spacing of :func:`._clusters.clusters` without any threshold.

Units: positions and lengths in d0 (10 µm), wavenumbers in rad/d0.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ._spatial import _check_box, _grid, _points

__all__ = ["characteristic_spacing", "structure_factor"]


def _spectrum(p: np.ndarray, box: float, bin: float, pad: int = 1):
    """|FFT|²/N of the binned, mean-subtracted density field, zero-padded ``pad`` times.

    Returns:
        (|k| flat, power flat, Δk = 2π/L, bins per side n).
    """
    n, h = _grid(box, bin)
    n = max(n, 2)
    h = box / n
    idx = np.clip(np.floor(np.clip(p, 0.0, box) / h).astype(np.int64), 0, n - 1)
    counts = np.bincount(idx[:, 0] * n + idx[:, 1], minlength=n * n).reshape(n, n)
    f = counts - counts.mean()
    power = np.abs(np.fft.fft2(f, s=(pad * n, pad * n))) ** 2 / max(len(p), 1)
    k1 = 2.0 * np.pi * np.fft.fftfreq(pad * n, d=h)
    kk = np.hypot(k1[:, None], k1[None, :])
    return kk.ravel(), power.ravel(), 2.0 * np.pi / box, n


def _shells(kk: np.ndarray, power: np.ndarray, width: float, m: int):
    """Shell averages over |k| ∈ [(j − ½) width, (j + ½) width), j = 0 … m.

    Returns:
        (count, mean |k|, mean power), each (m + 1,).
    """
    shell = np.rint(kk / width).astype(np.int64)
    sel = shell <= m
    cnt = np.bincount(shell[sel], minlength=m + 1)
    k = np.bincount(shell[sel], kk[sel], m + 1) / np.maximum(cnt, 1)
    s = np.bincount(shell[sel], power[sel], m + 1) / np.maximum(cnt, 1)
    return cnt, k, s


def structure_factor(r: Any, box: float, *, bin: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Radially averaged structure factor of the binned density field.

    Particles are counted in square bins of size ≈ ``bin`` tiling [0, L]² (the box is
    not periodic; the mean count is subtracted), S(k) = |FFT(counts − mean)|²/N is
    averaged over shells |k| ∈ [(m − ½)Δk, (m + ½)Δk), Δk = 2π/L, m = 1 … n/2.

    Args:
        r: (N, 2) positions, d0.
        box: side length L, d0.
        bin: bin size, d0.

    Returns:
        (k, S): (M,) mean |k| of each shell, rad/d0, and (M,) S(k) (≈ 1 for uncorrelated
        points at small k, lowered at large k by the binning).
    """
    p = _points(r)
    box = _check_box(box)
    kk, power, dk, n = _spectrum(p, box, bin)
    cnt, k, s = _shells(kk, power, dk, n // 2)
    ok = cnt[1:] > 0
    return k[1:][ok], s[1:][ok]


def characteristic_spacing(
    r: Any,
    box: float,
    *,
    bin: float = 0.5,
    min_wavelength: float = 2.0,
    max_wavelength: float | None = None,
    pad: int = 4,
) -> float:
    """Dominant wavelength of the density pattern, 2π/k*, d0.

    1. Peak: the shell m* of :func:`structure_factor` (width Δk = 2π/L) with the highest
       S(k) among wavelengths 2π/(m Δk) in [``min_wavelength``, ``max_wavelength``]
       (2 d0 excludes the packing of single cells; the default L/2 the box scale). It must
       be a local maximum of S(k), else there is no peak.
    2. Refinement: the box is not periodic, so a pattern whose period does not divide L
       has its peak between shells. The field is zero-padded ``pad`` times (the Fourier
       transform of the field in the box sampled at Δk/pad), radially averaged in shells
       Δk/pad wide, and k* is the vertex of the parabola through the highest fine shell
       within (m* ± 1) Δk and its two neighbours.

    For a square lattice of clusters of period P this is P; for a hexagonal one with
    neighbour distance a it is (√3/2) a (the row spacing).

    Args:
        r: (N, 2) positions, d0.
        box: side length L, d0.
        bin: density bin size, d0.
        min_wavelength, max_wavelength: wavelength window, d0 (default max L/2).
        pad: zero-padding factor of the refinement (≥ 1; lowered so the padded grid
            stays ≤ 2048 per side).

    Returns:
        The wavelength, d0; NaN if no shell lies in the window, the field is uniform, or
        the highest shell in the window is not a local maximum of S(k) (no peak: e.g. a
        featureless layer, whose S(k) rises towards the cell-packing peak at ≈ 1 d0).
    """
    p = _points(r)
    box = _check_box(box)
    if len(p) == 0:
        return math.nan
    lmax = box / 2.0 if max_wavelength is None else float(max_wavelength)
    kk, power, dk, n = _spectrum(p, box, bin)
    m = n // 2
    cnt, _, s = _shells(kk, power, dk, m)
    shells = np.arange(m + 1)
    lam = 2.0 * np.pi / (np.maximum(shells, 1) * dk)
    ok = (shells >= 1) & (cnt > 0) & (lam >= min_wavelength) & (lam <= lmax)
    if not ok.any() or not s[ok].max() > 1e-12 * s.max():
        return math.nan  # no shell in the window, or no power there (uniform field)
    best = int(shells[ok][np.argmax(s[ok])])
    # a peak must be a local maximum of S(k); a featureless layer's S rises towards the
    # packing peak, so its maximum in the window sits on the window edge and is no peak
    if (best < m and cnt[best + 1] and s[best + 1] > s[best]) or (
        best > 1 and s[best - 1] > s[best]
    ):
        return math.nan
    pad = max(1, min(int(pad), 2048 // n))
    if pad > 1:
        kk, power, _, _ = _spectrum(p, box, bin, pad)
    fine = dk / pad
    cntf, _, sf = _shells(kk, power, fine, (best + 1) * pad + 1)
    j = np.arange(sf.size)
    win = (cntf > 0) & (j >= (best - 1) * pad) & (j <= (best + 1) * pad) & (j >= 1)
    jb = int(j[win][np.argmax(sf[win])])
    x = float(jb)
    if 1 <= jb - 1 and jb + 1 < sf.size and cntf[jb - 1] and cntf[jb + 1]:
        a, b, c = sf[jb - 1], sf[jb], sf[jb + 1]
        den = a - 2.0 * b + c
        if den < 0:
            x += float(np.clip(0.5 * (a - c) / den, -0.5, 0.5))
    return 2.0 * np.pi / (x * fine)
