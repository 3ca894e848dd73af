"""A Delaunay triangulation kept in the loop state and repaired by edge flips.

Between two events particles move by a small fraction of d0, so the Delaunay
triangulation (whose edges are the Voronoi-neighbour pairs of the insertion rule) changes
by a few edge flips at most. Kinetic Delaunay codes and Voronoi-model simulators (cellGPU,
Sussman 2017) exploit this; so does this module:

1. **Build** (:func:`delaunay_triangulation`): Qhull (``scipy.spatial.Delaunay``) through
   ``jax.pure_callback``, at the start of a run and whenever the repair below cannot
   certify the result. Qhull is exact where it matters here (it handles duplicate and
   co-circular input, which a hand-written incremental build would have to) and costs
   about 1 ms at N = 400 (``benchmarks/profile_exact_step.py``).
2. **Check** (:func:`check_triangulation`, O(N), vectorised): every triangle must keep its
   counter-clockwise orientation and the hull must stay convex. Then the triangulation is
   Delaunay iff every interior edge is *locally* Delaunay (Lawson / Delaunay's lemma): the
   far vertex of the neighbouring triangle lies outside the circumcircle.
3. **Repair** (:func:`repair_triangulation`): Lawson flips, one per iteration of a
   ``lax.while_loop``, until no edge fails the in-circle test. A flip touches two
   triangles and two back-pointers. When a triangle has inverted, the hull has turned
   reflex, or the flips do not finish within ``max_flips``, the triangulation is rebuilt
   by Qhull instead; either way the result is the Delaunay triangulation of the current
   positions.

Where the Qhull build runs (``SimConfig.rebuild``): inside the compiled loop through
``pure_callback`` (:func:`repair_triangulation`; works under ``vmap`` and ``grad``), or on
the host between loop calls (:func:`repair_or_request`): the repair only *requests* a
rebuild (the ``NEEDS_REBUILD`` bit of ``status``), the loop stops before the step, the
driver builds the triangulation at the same positions (:func:`host_triangulation`, which
sets the ``FRESH`` bit) and re-enters, and the step then runs on it as the callback would
have. The trajectories are the same bit for bit; the host variant keeps every host
callback out of the loop, which is what lets JAX's persistent compilation cache hold it
(JAX never writes an executable with a host callback to that cache).

Predicates are floating point with Shewchuk's a-priori error bounds (scaled by a safety
factor): a flip happens only where the in-circle determinant exceeds its bound, so the
flips terminate (each strictly lowers the lifted surface) and never flip back and forth.
Edges inside the bound (four co-circular points: the Voronoi edge has zero length, and
either diagonal is a valid Delaunay triangulation) are counted as ``uncertain`` when they
would matter for insertion, like the certified search's float degeneracy.

Layout (shapes static): ``tri`` (T, 3) int32 counter-clockwise vertex indices, ``nbr``
(T, 3) int32 the triangle opposite vertex k (across edge (k+1, k+2)), −1 on the hull,
``ok`` (T,) bool; T = 2N (a triangulation of N points has at most 2N − 5 triangles).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

# Host status codes of the Qhull build (Triangulation.status)
BUILD_OK = 0
BUILD_FAILED = 1  # Qhull raised (fewer than 3 points, all collinear, non-finite input)
BUILD_MISSING = 2  # some particles are not vertices (exact duplicates): flagged uncertain
_BUILD_CODE = 3  # the bits above; the two below are flags of the host-rebuild protocol
FRESH = 4  # built on the host at exactly the current positions: use as is, no repair
NEEDS_REBUILD = 8  # the repair could not certify the result: the host must rebuild

# Safety factors on Shewchuk's first-stage error bounds, (3 + 16ε)ε for orientation and
# (10 + 96ε)ε for in-circle, both relative to the permanent of the determinant.
_ORIENT_BOUND = 4 * 3.0
_INCIRCLE_BOUND = 4 * 10.0


class Triangulation(NamedTuple):
    """Delaunay triangulation of the particles, padded to T = 2N triangles.

    Attributes:
        tri: (T, 3) int32 vertex indices, counter-clockwise; padding rows 0.
        nbr: (T, 3) int32 triangle across the edge opposite vertex k; −1 on the hull and
            in padding rows.
        ok: (T,) bool, the triangle exists.
        status: () int32, the last Qhull build's code (``BUILD_OK`` …), plus the
            ``FRESH`` and ``NEEDS_REBUILD`` flags of the host rebuild (:func:`build_code`
            strips them).
        flips: () int32, total edge flips applied since the run started (diagnostic).
        rebuilds: () int32, total Qhull builds (diagnostic).
    """

    tri: jax.Array
    nbr: jax.Array
    ok: jax.Array
    status: jax.Array
    flips: jax.Array
    rebuilds: jax.Array


def build_code(status):
    """The Qhull build's code (``BUILD_OK``, ``BUILD_FAILED``, ``BUILD_MISSING``) of a status."""
    return status & _BUILD_CODE


def _qhull_host(r: np.ndarray):
    """Host side of :func:`delaunay_triangulation` (NumPy in, NumPy out)."""
    from scipy.spatial import Delaunay  # a hard dependency of jax itself

    r = np.asarray(r, np.float64)
    n = r.shape[0]
    t_max = 2 * n
    tri = np.zeros((t_max, 3), np.int32)
    nbr = np.full((t_max, 3), -1, np.int32)
    ok = np.zeros((t_max,), bool)
    if n < 3 or not np.all(np.isfinite(r)):
        return tri, nbr, ok, np.int32(BUILD_FAILED)
    try:
        d = Delaunay(r)
    except Exception:  # QhullError: collinear or otherwise degenerate input
        return tri, nbr, ok, np.int32(BUILD_FAILED)
    s = d.simplices.astype(np.int32)
    nb = d.neighbors.astype(np.int32)
    p = r[s]
    o = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (p[:, 1, 1] - p[:, 0, 1]) * (
        p[:, 2, 0] - p[:, 0, 0]
    )
    cw = o < 0  # Qhull does not fix the orientation; swapping two vertices swaps their
    s[cw] = s[cw][:, [0, 2, 1]]  # opposite neighbours too
    nb[cw] = nb[cw][:, [0, 2, 1]]
    m = s.shape[0]
    if m > t_max:  # cannot happen for a planar triangulation; guard anyway
        return tri, nbr, ok, np.int32(BUILD_FAILED)
    tri[:m], nbr[:m], ok[:m] = s, nb, True
    status = BUILD_OK if np.unique(s).size == n else BUILD_MISSING
    return tri, nbr, ok, np.int32(status)


def delaunay_triangulation(r: jax.Array, flips=None, rebuilds=None) -> Triangulation:
    """Delaunay triangulation of (N, 2) positions by Qhull (jittable via ``pure_callback``).

    Args:
        r: (N, 2) positions (any float dtype; the build runs in float64 on the host).
        flips, rebuilds: running diagnostic counters to carry over (default 0).

    Returns:
        :class:`Triangulation`; ``status`` is ``BUILD_FAILED`` when Qhull could not
        triangulate (then ``ok`` is all False) and ``BUILD_MISSING`` when some particle is
        no vertex (an exact duplicate of another).
    """
    n = r.shape[0]
    shapes = (
        jax.ShapeDtypeStruct((2 * n, 3), jnp.int32),
        jax.ShapeDtypeStruct((2 * n, 3), jnp.int32),
        jax.ShapeDtypeStruct((2 * n,), jnp.bool_),
        jax.ShapeDtypeStruct((), jnp.int32),
    )
    # Integer outputs: nothing to differentiate; stop_gradient keeps the callback out of
    # any JVP trace (the particle-route gradient differentiates through the loop).
    tri, nbr, ok, status = jax.pure_callback(
        _qhull_host, shapes, jax.lax.stop_gradient(r), vmap_method="sequential"
    )
    zero = jnp.zeros((), jnp.int32)
    flips = zero if flips is None else flips
    rebuilds = zero if rebuilds is None else rebuilds
    return Triangulation(tri, nbr, ok, status, flips, rebuilds + 1)


def _orient(a, b, c):
    """Twice the signed area of (a, b, c) and its error bound (..., 2) -> (...)."""
    acx, acy = a[..., 0] - c[..., 0], a[..., 1] - c[..., 1]
    bcx, bcy = b[..., 0] - c[..., 0], b[..., 1] - c[..., 1]
    left, right = acx * bcy, acy * bcx
    eps = jnp.finfo(a.dtype).eps
    return left - right, _ORIENT_BOUND * eps * (jnp.abs(left) + jnp.abs(right))


def _incircle(a, b, c, d):
    """In-circle determinant (> 0: d inside the circle of counter-clockwise a, b, c)."""
    adx, ady = a[..., 0] - d[..., 0], a[..., 1] - d[..., 1]
    bdx, bdy = b[..., 0] - d[..., 0], b[..., 1] - d[..., 1]
    cdx, cdy = c[..., 0] - d[..., 0], c[..., 1] - d[..., 1]
    alift, blift, clift = adx * adx + ady * ady, bdx * bdx + bdy * bdy, cdx * cdx + cdy * cdy
    bc, cb = bdx * cdy, cdx * bdy
    ca, ac = cdx * ady, adx * cdy
    ab, ba = adx * bdy, bdx * ady
    det = alift * (bc - cb) + blift * (ca - ac) + clift * (ab - ba)
    perm = (
        alift * (jnp.abs(bc) + jnp.abs(cb))
        + blift * (jnp.abs(ca) + jnp.abs(ac))
        + clift * (jnp.abs(ab) + jnp.abs(ba))
    )
    return det, _INCIRCLE_BOUND * jnp.finfo(a.dtype).eps * perm


def _far_vertex(t: Triangulation):
    """(T, 3): the vertex of triangle nbr[t, k] that is not on the shared edge."""
    u = jnp.maximum(t.nbr, 0)
    rolled1, rolled2 = jnp.roll(t.tri, -1, axis=1), jnp.roll(t.tri, -2, axis=1)
    return jnp.sum(t.tri[u], axis=-1) - rolled1 - rolled2


class Check(NamedTuple):
    """Per-edge in-circle results and global validity of a :class:`Triangulation`.

    Attributes:
        flip: (T, 3) bool, edge opposite vertex k of triangle t is clearly not Delaunay.
        near: (T, 3) bool, interior edge within the in-circle error bound (co-circular).
        valid: () bool, all triangles counter-clockwise and the hull convex, beyond
            the orientation error bound (else the triangulation must be rebuilt).
    """

    flip: jax.Array
    near: jax.Array
    valid: jax.Array


def check_triangulation(r: jax.Array, t: Triangulation) -> Check:
    """Orientation, hull convexity and the in-circle test of every edge; O(N)."""
    p = r[t.tri]  # (T, 3, 2)
    a, b, c = p[:, 0], p[:, 1], p[:, 2]
    o, o_err = _orient(a, b, c)
    ccw = ~t.ok | (o > o_err)
    # hull: edge (b_k -> c_k) of a triangle with no neighbour opposite vertex k; its next
    # hull vertex is the end of the hull edge that starts at c_k
    n = r.shape[0]
    v1, v2 = jnp.roll(t.tri, -1, axis=1), jnp.roll(t.tri, -2, axis=1)
    hull = (t.nbr < 0) & t.ok[:, None]
    nxt = jnp.full((n,), -1, jnp.int32).at[jnp.where(hull, v1, n)].set(v2, mode="drop")
    e = nxt[v2]
    ho, ho_err = _orient(r[v1], r[v2], r[jnp.maximum(e, 0)])
    # a straight hull vertex (collinear neighbours, as on a lattice's rows) is convex enough
    convex = ~hull | ((e >= 0) & (ho >= -ho_err))
    d = r[_far_vertex(t)]  # (T, 3, 2)
    det, err = _incircle(p[:, [0, 1, 2]], p[:, [1, 2, 0]], p[:, [2, 0, 1]], d)
    interior = (t.nbr >= 0) & t.ok[:, None]
    flip = interior & (det > err)
    near = interior & (jnp.abs(det) <= err)
    built = build_code(t.status) != BUILD_FAILED
    return Check(flip, near, jnp.all(ccw) & jnp.all(convex) & built)


def _flip(t: Triangulation, r, s, k):
    """Flip the edge opposite vertex k of triangle s; returns (triangulation, done).

    s = (a, b, c) and u = (d, c, b) share edge bc; they become (a, b, d) and (a, d, c).
    ``done`` is False (nothing changed) if the quadrilateral a b d c is not strictly
    convex, which the in-circle test rules out for valid input; the caller rebuilds.
    """
    u = t.nbr[s, k]
    a, b, c = t.tri[s, k], t.tri[s, (k + 1) % 3], t.tri[s, (k + 2) % 3]
    m = jnp.argmax(t.nbr[u] == s)
    d = t.tri[u, m]
    n_ab, n_ca = t.nbr[s, (k + 2) % 3], t.nbr[s, (k + 1) % 3]
    n_bd, n_dc = t.nbr[u, (m + 1) % 3], t.nbr[u, (m + 2) % 3]
    o1, e1 = _orient(r[a], r[b], r[d])
    o2, e2 = _orient(r[a], r[d], r[c])
    done = (o1 > e1) & (o2 > e2)
    size = t.tri.shape[0]
    tri = t.tri.at[jnp.where(done, s, size)].set(jnp.stack([a, b, d]), mode="drop")
    tri = tri.at[jnp.where(done, u, size)].set(jnp.stack([a, d, c]), mode="drop")
    nbr = t.nbr.at[jnp.where(done, s, size)].set(jnp.stack([n_bd, u, n_ab]), mode="drop")
    nbr = nbr.at[jnp.where(done, u, size)].set(jnp.stack([n_dc, n_ca, s]), mode="drop")
    # the outer neighbours across bd and ca now face s and u respectively
    for outer, old, new in ((n_bd, u, s), (n_ca, s, u)):
        row = jnp.maximum(outer, 0)
        fixed = jnp.where(nbr[row] == old, new, nbr[row])
        nbr = nbr.at[jnp.where(done & (outer >= 0), row, size)].set(fixed, mode="drop")
    return t._replace(tri=tri, nbr=nbr, flips=t.flips + done.astype(jnp.int32)), done


def _lawson(r: jax.Array, t: Triangulation, max_flips: int):
    """Lawson flips of ``t`` at ``r`` until no edge fails; (triangulation, check, need).

    ``need`` is True when the result is not certified Delaunay: an invalid triangulation
    (an inverted triangle, a reflex hull vertex), a flip that was not possible, or
    ``max_flips`` reached.
    """
    ch = check_triangulation(r, t)

    def cond(c):
        _, ch, n, stuck = c
        return ch.valid & jnp.any(ch.flip) & (n < max_flips) & ~stuck

    def body(c):
        t, ch, n, _ = c
        flat = jnp.argmax(ch.flip.reshape(-1)).astype(jnp.int32)
        t2, done = _flip(t, r, flat // 3, flat % 3)
        return t2, check_triangulation(r, t2), n + 1, ~done

    t, ch, _, _ = jax.lax.while_loop(cond, body, (t, ch, jnp.zeros((), jnp.int32), False))
    return t, ch, ~ch.valid | jnp.any(ch.flip)


def repair_triangulation(r: jax.Array, t: Triangulation, max_flips: int):
    """Make ``t`` the Delaunay triangulation of positions ``r`` (jittable).

    Lawson flips while some edge fails the in-circle test (one flip per iteration); a
    Qhull rebuild when the triangulation is invalid for ``r`` (an inverted triangle, a
    reflex hull vertex), when a flip is not possible, or after ``max_flips`` flips.

    Args:
        r: (N, 2) current positions.
        t: a triangulation of earlier positions (same N).
        max_flips: static cap on flips before falling back to a rebuild.

    Returns:
        (triangulation, check): the repaired triangulation and its final :class:`Check`
        (``check.flip`` is all False unless even the rebuild left a flippable edge, which
        float degeneracy beyond the error bounds would be; ``check.valid`` False means
        Qhull failed).
    """
    t, ch, need = _lawson(r, t, max_flips)

    def rebuild():
        t2 = delaunay_triangulation(r, t.flips, t.rebuilds)
        return t2, check_triangulation(r, t2)

    return jax.lax.cond(need, rebuild, lambda: (t, ch))


def repair_or_request(r: jax.Array, t: Triangulation, max_flips: int):
    """:func:`repair_triangulation` with the rebuild left to the host (jittable, no callback).

    A triangulation with the ``FRESH`` bit (just built by :func:`host_triangulation` at
    exactly ``r``) is used as it is, as :func:`repair_triangulation` uses its own rebuild;
    the bit is cleared. Otherwise the flips run, and where they cannot certify the
    result the returned status has the ``NEEDS_REBUILD`` bit: the caller must not use
    the step, and the host rebuilds at ``r`` and retries it.

    Returns:
        (triangulation, check), as :func:`repair_triangulation`.
    """
    fresh = (t.status & FRESH) != 0
    code = build_code(t.status)

    def use_fresh():
        return t._replace(status=code), check_triangulation(r, t)

    def repair():
        t2, ch, need = _lawson(r, t, max_flips)
        return t2._replace(status=code | jnp.where(need, NEEDS_REBUILD, 0)), ch

    return jax.lax.cond(fresh, use_fresh, repair)


def pending_triangulation(n: int) -> Triangulation:
    """A placeholder for N points that asks the host for its first build (jittable)."""
    zero = jnp.zeros((), jnp.int32)
    return Triangulation(
        jnp.zeros((2 * n, 3), jnp.int32),
        jnp.full((2 * n, 3), -1, jnp.int32),
        jnp.zeros((2 * n,), bool),
        jnp.asarray(BUILD_FAILED | NEEDS_REBUILD, jnp.int32),
        zero,
        zero,
    )


def host_triangulation(r, t: Triangulation) -> Triangulation:
    """Host: the Qhull build at positions ``r`` (NumPy), flagged ``FRESH``, ``t``'s counters.

    The build of :func:`delaunay_triangulation` without the callback, for the driver of a
    loop that requested it (:func:`repair_or_request`). A failed build keeps
    ``BUILD_FAILED`` and gets no ``FRESH`` bit, so the caller can stop with a geometry
    error instead of asking again.
    """
    tri, nbr, ok, status = _qhull_host(np.asarray(r))
    fresh = 0 if int(status) == BUILD_FAILED else FRESH
    return Triangulation(
        tri,
        nbr,
        ok,
        np.int32(int(status) | fresh),
        np.asarray(t.flips, np.int32),
        np.int32(int(t.rebuilds) + 1),
    )


def triangulation_edges(t: Triangulation):
    """Each edge of the triangulation once.

    Returns:
        (ij, valid): (3T, 2) int32 pairs (i < j) and their (3T,) mask; row 3t + k is
        the edge opposite vertex k of triangle t, the layout of :class:`Check`'s fields.
    """
    v1, v2 = jnp.roll(t.tri, -1, axis=1), jnp.roll(t.tri, -2, axis=1)
    own = t.ok[:, None] & ((t.nbr < 0) | (jnp.arange(t.tri.shape[0])[:, None] < t.nbr))
    ij = jnp.stack([jnp.minimum(v1, v2), jnp.maximum(v1, v2)], axis=-1).reshape(-1, 2)
    return ij, own.reshape(-1)
