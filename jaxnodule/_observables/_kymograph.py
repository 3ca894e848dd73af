"""Kymographs: density along a line through time, from particles, the continuum or images.

A kymograph (kymogram) stacks, frame by frame, the intensity or density along one line of
a time-lapse: rows are times, columns are positions along the line. As in the paper's
kymograms, row 0 is the earliest frame (top of the image) and time runs down the rows.

Units: positions in µm (``x_um``), times in hours (``t_h``). Particle kymographs count
cells per d0² (d0 = 10 µm, so 1 cell/d0² = 1 cell per 100 µm², the default layer
density); continuum kymographs carry ρ in the continuum's own units.

Kymograph images are read and written by :mod:`jaxnodule._io._image` (raw grayscale
PNG / TIFF with the pixel size and frame interval embedded), and figures are drawn by
:mod:`jaxnodule._plot._kymograph`; this module is array code only (JAX and NumPy).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import erf

from .._core import D0_UM, PER_HOUR
from .._misc import is_concrete


class Kymograph(NamedTuple):
    """A kymograph: ``data[i, j]`` is the value at time ``t_h[i]`` and position ``x_um[j]``.

    Row 0 is the earliest frame (top of an image of it). NumPy arrays for images, JAX
    arrays for simulated kymographs (so they can be differentiated); the string fields
    are metadata, so return ``kymo.data`` (not the Kymograph) from a jitted function.

    Attributes:
        data: (T, X) values: cells per d0² (particles), ρ (continuum), normalised
            intensity in [0, 1] with the aggregate bright (images).
        t_h: (T,) frame times, hours, increasing.
        x_um: (X,) positions along the line (bin or pixel centres), µm, increasing.
        kind: ``"particles"``, ``"continuum"`` or ``"image"`` (free text).
        line: description of the line / source.
        units: units of ``data``.
    """

    data: Any
    t_h: Any
    x_um: Any
    kind: str = ""
    line: str = ""
    units: str = ""

    @property
    def dx_um(self) -> float:
        """Bin (pixel) width, µm (spacing of ``x_um``; needs X >= 2)."""
        x = np.asarray(self.x_um, dtype=float)
        return float((x[-1] - x[0]) / (x.size - 1))

    @property
    def dt_h(self) -> float:
        """Frame interval, hours (spacing of ``t_h``; needs T >= 2)."""
        t = np.asarray(self.t_h, dtype=float)
        return float((t[-1] - t[0]) / (t.size - 1))


def _positive_static(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r} must be a number > 0 (d0).") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name}={value!r} must be a finite number > 0 (d0).")
    return v


def line_density(
    r,
    *,
    origin,
    direction,
    length: float,
    band_width,
    bin_width: float = 1.0,
    smoothing=None,
):
    """Particle density in bins along a line segment (the jittable core of
    :func:`particle_kymograph`).

    The segment starts at ``origin`` and runs ``length`` along the unit vector
    ``direction``. A particle at distance s along the line (from ``origin``) and signed
    perpendicular distance p (positive to the left of ``direction``) is counted in bin
    ``floor(s / bin_width)`` if 0 <= s < length and -band_width/2 <= p < band_width/2
    (half-open, so adjacent bands and bins tile the plane without double counting).
    The density is count / (bin_width · band_width), in cells per d0².

    With ``smoothing=sigma`` each particle is an isotropic Gaussian blob of standard
    deviation sigma (d0) and contributes the blob mass inside each bin's rectangle,
    Φ-differences along and across the line. The result is then smooth (C∞) in the
    positions, the origin, the direction and the band width; as sigma → 0 it tends to
    the hard counts, and a particle far (>> sigma) inside the band and away from the
    segment's ends still contributes exactly 1 in total.

    Args:
        r: (N, 2) or (F, N, 2) positions, d0.
        origin: (2,) start of the segment, d0.
        direction: (2,) direction (normalised here; must be non-zero).
        length: segment length, d0 (static).
        band_width: full width of the band across the line, d0.
        bin_width: requested bin width along the line, d0 (static). The number of bins
            is X = max(1, round(length / bin_width)) and the bins are length / X wide.
        smoothing: ``None`` for hard binning, or the Gaussian sigma, d0.

    Returns:
        (X,) or (F, X) density, cells per d0² (dtype of ``r``, at least float32).
    """
    length = _positive_static("length", length)
    bin_width = _positive_static("bin_width", bin_width)
    n_bins = max(1, round(length / bin_width))
    bw = length / n_bins
    r = jnp.asarray(r)
    if not jnp.issubdtype(r.dtype, jnp.floating):
        r = r.astype(float)
    if r.ndim not in (2, 3) or r.shape[-1] != 2:
        raise ValueError(f"r must have shape (N, 2) or (F, N, 2), got {r.shape}.")
    dtype = r.dtype
    single = r.ndim == 2
    rr = r[None] if single else r
    origin = jnp.asarray(origin, dtype)
    direction = jnp.asarray(direction, dtype)
    if origin.shape != (2,) or direction.shape != (2,):
        raise ValueError(
            f"origin and direction must have shape (2,), got {origin.shape} and {direction.shape}."
        )
    if is_concrete(direction) and not float(jnp.linalg.norm(direction)) > 0:
        raise ValueError("direction must be a non-zero vector (d0), e.g. (1, 0).")
    band_width = jnp.asarray(band_width, dtype)
    if is_concrete(band_width) and not (bool(jnp.isfinite(band_width)) and float(band_width) > 0):
        raise ValueError(f"band_width={float(band_width)!r} must be a finite number > 0 (d0).")
    u = direction / jnp.linalg.norm(direction)
    nrm = jnp.stack([-u[1], u[0]])
    d = rr - origin
    s = d @ u  # (F, N) along the line
    p = d @ nrm  # (F, N) across
    half = band_width / 2
    area = bw * band_width
    if smoothing is None:
        inside = (s >= 0) & (s < length) & (p >= -half) & (p < half)
        k = jnp.clip(jnp.floor(s / bw).astype(jnp.int32), 0, n_bins - 1)
        k = jnp.where(inside, k, n_bins)  # out-of-range index: dropped
        f = jnp.broadcast_to(jnp.arange(rr.shape[0])[:, None], k.shape)
        counts = jnp.zeros((rr.shape[0], n_bins), dtype).at[f, k].add(1.0, mode="drop")
    else:
        sigma = jnp.asarray(smoothing, dtype)
        if is_concrete(sigma) and not (bool(jnp.isfinite(sigma)) and float(sigma) > 0):
            raise ValueError(
                f"smoothing={float(sigma)!r} must be None (hard bins) or a Gaussian sigma > 0 (d0)."
            )
        c = 1.0 / (jnp.sqrt(2.0).astype(dtype) * sigma)
        edges = jnp.arange(n_bins + 1, dtype=dtype) * bw

        def one_frame(sp):
            s1, p1 = sp
            across = 0.5 * (erf((half - p1) * c) - erf((-half - p1) * c))  # (N,)
            cdf = 0.5 * erf((edges[None, :] - s1[:, None]) * c)  # (N, X + 1)
            along = cdf[:, 1:] - cdf[:, :-1]  # (N, X)
            return across @ along

        counts = jax.lax.map(one_frame, (s, p))
    dens = counts / area
    return dens[0] if single else dens


def particle_kymograph(
    frames_or_positions,
    t=None,
    *,
    origin,
    direction,
    length: float,
    band_width,
    bin_width: float = 1.0,
    smoothing=None,
) -> Kymograph:
    """Kymograph of the particle density along a line segment (see :func:`line_density`).

    Args:
        frames_or_positions: a :class:`jaxnodule.Frames` (its ``t`` and ``r`` are used)
            or positions of shape (F, N, 2) (or (N, 2) for one frame), d0.
        t: (F,) frame times in time units 1/B (10 min), increasing; default
            ``frames.t``; required for a bare position array.
        origin: (2,) start of the segment, d0.
        direction: (2,) direction of the segment (any non-zero length).
        length: segment length, d0.
        band_width: full width of the counted band across the line, d0.
        bin_width: bin width along the line, d0 (rounded so that bins tile ``length``).
        smoothing: ``None`` (hard bins) or a Gaussian sigma in d0; then ``data`` is
            differentiable with respect to positions, origin, direction and band width.

    Returns:
        :class:`Kymograph` with ``data`` (F, X) in cells per d0² (JAX array), ``t_h``
        (F,) hours and ``x_um`` (X,) bin centres in µm along the line from ``origin``.

    Raises:
        ValueError: bad shapes, non-positive length / band width / bin width / sigma,
            zero direction, missing or decreasing ``t``.
    """
    if hasattr(frames_or_positions, "r") and hasattr(frames_or_positions, "t"):
        r = frames_or_positions.r
        if t is None:
            t = frames_or_positions.t
    else:
        r = frames_or_positions
        if t is None:
            raise ValueError(
                "t is required with a position array: pass the (F,) frame times in units "
                "of 1/B (10 min), or pass a Frames object."
            )
    r = jnp.asarray(r)
    if r.ndim == 2:
        r = r[None]
    t = jnp.atleast_1d(jnp.asarray(t))
    if t.shape != (r.shape[0],):
        raise ValueError(f"t has shape {t.shape} but positions hold {r.shape[0]} frames.")
    if is_concrete(t):
        tn = np.asarray(t, dtype=float)
        if not np.all(np.isfinite(tn)) or np.any(np.diff(tn) < 0):
            raise ValueError(
                "t must be finite and non-decreasing (row 0 = earliest frame); sort the "
                "frames by time first."
            )
    data = line_density(
        r,
        origin=origin,
        direction=direction,
        length=length,
        band_width=band_width,
        bin_width=bin_width,
        smoothing=smoothing,
    )
    n_bins = data.shape[1]
    bw = float(length) / n_bins
    x_um = (jnp.arange(n_bins, dtype=data.dtype) + 0.5) * bw * D0_UM
    o = np.asarray(origin, dtype=float) if is_concrete(jnp.asarray(origin)) else None
    dv = np.asarray(direction, dtype=float) if is_concrete(jnp.asarray(direction)) else None
    bwd = float(band_width) if is_concrete(jnp.asarray(band_width)) else None
    if o is not None and dv is not None and bwd is not None:
        dv = dv / np.linalg.norm(dv)
        desc = (
            f"particles within ±{bwd / 2:g} d0 of the segment from ({o[0]:g}, {o[1]:g}) d0 "
            f"along ({dv[0]:.4g}, {dv[1]:.4g}), length {float(length):g} d0, bins {bw:g} d0"
        )
    else:
        desc = f"particles along a traced segment, length {float(length):g} d0, bins {bw:g} d0"
    if smoothing is not None:
        desc += ", Gaussian smoothing"
    return Kymograph(
        data=data,
        t_h=t.astype(data.dtype) / PER_HOUR,
        x_um=x_um,
        kind="particles",
        line=desc,
        units="cells/d0² (d0 = 10 µm)",
    )


def continuum_kymograph(
    solution, *, length_unit_um: float = 10.0, time_unit_h: float = 1.0 / 6.0, valid_only=True
) -> Kymograph:
    """Kymograph ρ(x, t) of a :func:`continuum.solve` solution.

    Args:
        solution: a :class:`continuum.Solution` (``ts`` (T,), ``x`` (N,) cell centres at
            (i + 1/2) L/N, ``rho`` (T, N)).
        length_unit_um: µm per continuum length unit (default d0 = 10 µm).
        time_unit_h: hours per continuum time unit (default 1/B = 10 min = 1/6 h).
        valid_only: drop save times after an early stop (``solution.valid`` False), which
            only repeat the last valid state.

    Returns:
        :class:`Kymograph` with ``data`` (T, N) = ρ in continuum units (cells per length
        unit), ``t_h`` (T,) and ``x_um`` (N,). Σ_j data[i, j] · dx_um / length_unit_um
        is the conserved mass.
    """
    lu = float(length_unit_um)
    tu = float(time_unit_h)
    if not (math.isfinite(lu) and lu > 0):
        raise ValueError(f"length_unit_um={length_unit_um!r} must be a finite number > 0.")
    if not (math.isfinite(tu) and tu > 0):
        raise ValueError(f"time_unit_h={time_unit_h!r} must be a finite number > 0.")
    rho = jnp.asarray(solution.rho)
    ts = jnp.asarray(solution.ts)
    if valid_only:
        keep = np.asarray(solution.valid, bool)
        rho, ts = rho[keep], ts[keep]
    x = jnp.asarray(solution.x)
    return Kymograph(
        data=rho,
        t_h=ts * tu,
        x_um=x * lu,
        kind="continuum",
        line=f"continuum domain, {x.shape[0]} cells, {lu:g} µm per unit length",
        units="rho (cells per continuum length unit)",
    )
