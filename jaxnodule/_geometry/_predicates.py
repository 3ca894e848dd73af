"""Filtered Voronoi-edge predicate with forward error bounds (exact where decided).

Circles through ``0`` and ``v`` have centres ``c(t) = v/2 + t * perp(v)``; witness ``p`` is
inside circle(t) iff ``a < t b`` with ``a = p.(p - v)`` and ``b = 2 v x p``. The pair is an
edge iff ``t_lo = max_{b<0} a/b  <  t_hi = min_{b>0} a/b``.

Floating-point robustness (w.r.t. the input coordinates taken as exact):

* Each ratio ``a_k/b_k`` carries a forward error bound (coordinate differences, products
  and the division are all accounted for). The side of ``k`` (``b`` vs. its bound) and the
  comparison ``t_lo < t_hi`` are decided on intervals, so a decided answer is the answer of
  exact arithmetic.
* When the intervals overlap (near co-circular points) the two extreme witnesses
  ``k_L, k_R`` are, if provably unique, handed to the in-circle determinant
  ``incircle(i, j, k_L, k_R)`` evaluated in coordinates relative to ``i`` with Shewchuk's
  stage-A error bound ``(10 + 96u) u * permanent`` (``u`` = unit round-off). Its sign, when
  outside the bound, is exact.
* Anything still undecided is *ambiguous*: reported in ``ambiguous`` and the
  ``degenerate`` flag, never in ``mask``. In float64 this only happens for points
  co-circular to ~1e-13 relative (e.g. exact lattices, where no Voronoi edge exists and
  ``scipy``/Qhull picks an arbitrary diagonal); in float32 the band is ~1e-5 relative.
  Certificates use a relative safety margin of ``64 * eps``.
* FMA contraction by XLA only removes roundings, so the bounds remain valid.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class _EdgeTest(NamedTuple):
    yes: jax.Array  # certainly a Voronoi edge w.r.t. the given witnesses
    no: jax.Array  # certainly not
    t_l: jax.Array  # ratio of the binding left witness (t_hi), if has_l
    t_r: jax.Array  # ratio of the binding right witness (t_lo), if has_r
    has_l: jax.Array
    has_r: jax.Array
    t_star: jax.Array  # parameter of the smallest empty circle (where yes)


def _centre(vx, vy, t):
    """Centre of the circle through 0 and v with parameter t: v/2 + t perp(v)."""
    return vx / 2 - t * vy, vy / 2 + t * vx


def _in_known(cx, cy, lo, hi, glo, ghi, radius=None):
    """Whether the open disc (centre c, through 0 or of ``radius``) avoids unseen space.

    Seen space is the block ``[lo, hi]`` plus everything outside the grid ``[glo, ghi]``
    (no particle lies there, else ``out_of_grid``); so the disc must miss the up to four
    rectangles of grid minus block.
    """
    rad = jnp.sqrt(cx * cx + cy * cy) if radius is None else radius
    rad = rad * (1 + 64 * jnp.finfo(cx.dtype).eps)
    lx, ly, hx, hy = lo[..., 0], lo[..., 1], hi[..., 0], hi[..., 1]
    gx0, gy0, gx1, gy1 = glo[..., 0], glo[..., 1], ghi[..., 0], ghi[..., 1]
    pinf = jnp.inf

    def hits(x0, x1, y0, y1):
        dx = jnp.maximum(jnp.maximum(x0 - cx, cx - x1), 0)
        dy = jnp.maximum(jnp.maximum(y0 - cy, cy - y1), 0)
        # Empty rectangles (open block side) never hit; inf-inf is avoided by the where.
        nonempty = (x0 < x1) & (y0 < y1)
        d2 = jnp.where(nonempty, dx * dx + dy * dy, pinf)
        return d2 < rad * rad

    return ~(
        hits(gx0, lx, gy0, gy1)
        | hits(hx, gx1, gy0, gy1)
        | hits(jnp.maximum(lx, gx0), jnp.minimum(hx, gx1), gy0, ly)
        | hits(jnp.maximum(lx, gx0), jnp.minimum(hx, gx1), hy, gy1)
    )


def _edge_test(vx, vy, px, py, pvalid, refine: bool = True) -> _EdgeTest:
    """Filtered Voronoi-edge test of (0, v) against witnesses p (last axis of px, py).

    ``vx, vy`` have shape (...); ``px, py, pvalid`` broadcast to (..., M). With
    ``refine=False`` only the interval test runs (4 reductions; near-degenerate cases come
    back as neither yes nor no, and ``t_l``/``t_r`` are interval bounds).
    """
    dt = vx.dtype
    eps = jnp.finfo(dt).eps
    u = eps / 2
    inf = jnp.asarray(jnp.inf, dt)
    ex, ey = vx, vy
    vx, vy = vx[..., None], vy[..., None]
    shape = jnp.broadcast_shapes(vx.shape, px.shape, pvalid.shape)
    px, py = jnp.broadcast_to(px, shape), jnp.broadcast_to(py, shape)

    a = px * (px - vx) + py * (py - vy)
    b = 2 * (vx * py - vy * px)
    apx, apy, avx, avy = jnp.abs(px), jnp.abs(py), jnp.abs(vx), jnp.abs(vy)
    # Forward error bounds (~2x the first-order analysis of the input differences,
    # products and sums).
    e_a = 4 * eps * (apx * (apx + avx) + apy * (apy + avy))
    e_b = 8 * eps * (avx * apy + avy * apx)

    # A witness has a known side if |b| > 2 e_b; then 1/(|b| - e_b) <= (1 + 2 e_b/|b|)/|b|
    # and one reciprocal per element suffices (divisions dominate the cost).
    left = pvalid & (b > 2 * e_b)
    right = pvalid & (b < -2 * e_b)
    online = pvalid & ~left & ~right
    rb = 1 / jnp.where(left | right, b, 1)
    t = a * rb
    at = jnp.abs(t)
    arb = jnp.abs(rb)
    err = (e_a + at * e_b) * arb * (1 + 2 * e_b * arb) + 3 * eps * at
    # Witnesses on the line (side unknown, |b| <= 3 e_b): if certainly outside the segment
    # their ratio is at least tt in magnitude on either side (tt uses e_b <= 8 eps sv sp, so
    # the reciprocals are per witness); otherwise they may block anything.
    inv_v = 1 / (jnp.abs(ex) + jnp.abs(ey))
    inv_v = inv_v[..., None]
    tt = (a - e_a) * inv_v * (1 / (apx + apy)) * (1 / (24 * eps))
    on_far = online & (tt > 0)
    on_near = online & ~(tt > 0)

    if not refine:
        # XLA:CPU recomputes a shared producer once per reduction; materialise it.
        t, err, tt, left, right, on_far, on_near = jax.lax.optimization_barrier(
            (t, err, tt, left, right, on_far, on_near)
        )
    # Interval bounds on t_hi = min_left t and t_lo = max_right t.
    lo_l = jnp.min(
        jnp.where(left, t - err, jnp.where(on_far, tt, jnp.where(on_near, -inf, inf))), -1
    )
    hi_l = jnp.min(jnp.where(left, t + err, inf), -1)
    lo_r = jnp.max(jnp.where(right, t - err, -inf), -1)
    hi_r = jnp.max(
        jnp.where(right, t + err, jnp.where(on_far, -tt, jnp.where(on_near, inf, -inf))), -1
    )
    yes_r = lo_l > hi_r
    no_r = hi_l <= lo_r
    zero = (ex == 0) & (ey == 0)
    if not refine:
        yes = ~zero & yes_r
        t_star = jnp.clip(0, hi_r, jnp.maximum(hi_r, lo_l))
        t_star = jnp.where(yes & jnp.isfinite(t_star), t_star, 0)
        return _EdgeTest(
            yes, ~zero & no_r, hi_l, lo_r, jnp.isfinite(hi_l), jnp.isfinite(lo_r), t_star
        )
    far_min = jnp.min(jnp.where(on_far, tt, inf), -1)
    any_near = jnp.any(on_near, -1)

    # Near-degenerate band: decide with the in-circle determinant of the extreme witnesses,
    # provided they are provably the true extremes (their intervals stand apart).
    k_l = jnp.argmin(jnp.where(left, t, inf), -1)
    k_r = jnp.argmax(jnp.where(right, t, -inf), -1)

    def pick(x, k):
        return jnp.take_along_axis(x, k[..., None], -1)[..., 0]

    t_l, e_l = pick(t, k_l), pick(err, k_l)
    t_r, e_r = pick(t, k_r), pick(err, k_r)
    has_l = jnp.any(left, -1)
    has_r = jnp.any(right, -1)
    uniq_l = (jnp.sum(left & (t - err <= (t_l + e_l)[..., None]), -1) == 1) & (far_min > t_l + e_l)
    uniq_r = (jnp.sum(right & (t + err >= (t_r - e_r)[..., None]), -1) == 1) & (
        -far_min < t_r - e_r
    )
    near = ~yes_r & ~no_r & has_l & has_r & uniq_l & uniq_r & ~any_near
    lx, ly = pick(px, k_l), pick(py, k_l)
    rx, ry = pick(px, k_r), pick(py, k_r)
    el = ex * ex + ey * ey
    ll = lx * lx + ly * ly
    rl = rx * rx + ry * ry
    # incircle in coordinates relative to i; det > 0 <=> t_lo < t_hi for (k_L, k_R)
    # (it equals (a_R b_L - a_L b_R) / 2).
    det = el * (lx * ry - rx * ly) + ll * (rx * ey - ex * ry) + rl * (ex * ly - lx * ey)
    perm = (
        (jnp.abs(lx * ry) + jnp.abs(rx * ly)) * el
        + (jnp.abs(rx * ey) + jnp.abs(ex * ry)) * ll
        + (jnp.abs(ex * ly) + jnp.abs(lx * ey)) * rl
    )
    det_err = (10 + 96 * u) * u * perm  # Shewchuk's iccerrboundA
    yes = ~zero & (yes_r | (near & (det > det_err)))
    no = ~zero & (no_r | (near & (det < -det_err)))

    # Smallest circle inside a sub-interval that is certainly empty of witnesses.
    t_lo_s = jnp.where(yes_r, hi_r, t_r)
    t_hi_s = jnp.where(yes_r, lo_l, t_l)
    t_star = jnp.clip(0, t_lo_s, jnp.maximum(t_lo_s, t_hi_s))
    t_star = jnp.where(yes & jnp.isfinite(t_star), t_star, 0)
    return _EdgeTest(yes, no, t_l, t_r, has_l, has_r, t_star)
