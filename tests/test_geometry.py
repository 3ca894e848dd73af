"""Voronoi (Delaunay) neighbour pairs inside jit, checked against scipy.spatial.Delaunay."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial import Delaunay

from jaxnodule.internal import (
    cell_grid,
    delaunay_mask,
    delaunay_pairs,
    neighbor_list,
    raise_on_overflow,
)

DMAX = 2.0
BOX = 20.0
N = 300

# Shared jitted entry points (one compile per shape/grid across the module).
nl_fn = jax.jit(neighbor_list, static_argnames=("per_sector", "sectors"))
mask_fn = jax.jit(lambda x, nb: delaunay_mask(x, nb, DMAX))
#: The default (exact) pair list with the O(N^2) candidates (traced positions).
exact_fn = jax.jit(lambda x: delaunay_pairs(x, DMAX))


def nl_mask(x, grid):
    nb = nl_fn(x, grid)
    return nb, mask_fn(x, nb)


def rsa(n, box, dmin, rng, exclude=(), lo=0.0):
    """Random sequential adsorption of n points (min spacing dmin), avoiding discs."""
    pts = np.empty((0, 2))
    while len(pts) < n:
        c = rng.uniform(lo, lo + box, (64, 2))
        for cen, r in exclude:
            c = c[np.sum((c - cen) ** 2, axis=1) >= r * r]
        for p in c:
            if len(pts) == 0 or np.min(np.sum((pts - p) ** 2, axis=1)) >= dmin * dmin:
                pts = np.vstack([pts, p])
                if len(pts) == n:
                    break
    return pts


def compress(p, centre, radius):
    """Halve the spacing inside a disc: a cluster at 0.4 surrounded by a gap (hole ring)."""
    d = np.linalg.norm(p - centre, axis=1)
    q = p.copy()
    q[d < radius] = centre + (p[d < radius] - centre) / 2
    return q


def scipy_pairs(p, dmax=DMAX):
    out = set()
    for s in Delaunay(p).simplices:
        for a, b in ((0, 1), (1, 2), (0, 2)):
            i, j = sorted((int(s[a]), int(s[b])))
            if np.sum((p[i] - p[j]) ** 2) < dmax * dmax:
                out.add((i, j))
    return out


def as_set(res, b=None):
    i, j, m = (np.asarray(x) for x in (res.i, res.j, res.mask))
    if b is not None:
        i, j, m = i[b], j[b], m[b]
    return set(zip(i[m].tolist(), j[m].tolist(), strict=True))


def mask_sets(nbrs, res):
    idx = np.asarray(nbrs.idx)
    out = []
    for m in (np.asarray(res.mask), np.asarray(res.ambiguous)):
        r, k = np.nonzero(m)
        out.append(set(zip(r.tolist(), idx[r, k].tolist(), strict=True)))
    return out


def configurations(seed=0):
    """20 configurations of N particles in the box: uniform, clusters, holes, mixed."""
    rng = np.random.default_rng(seed)
    confs = []
    for kind in ["uniform"] * 5 + ["cluster"] * 6 + ["holes"] * 6 + ["mixed"] * 3:
        holes = []
        if kind in ("holes", "mixed"):
            holes = [(rng.uniform(3, BOX - 3, 2), rng.uniform(1.5, 3.5)) for _ in range(3)]
        p = rsa(N, BOX, 0.8, rng, exclude=holes)
        if kind in ("cluster", "mixed"):
            p = compress(p, rng.uniform(6, BOX - 6, 2), rng.uniform(2.5, 4.5))
        confs.append(p)
    return np.stack(confs)


@pytest.fixture(scope="module")
def batch():
    return configurations()


@pytest.fixture(scope="module")
def grid():
    # Clusters at half spacing reach ~4.5 particles per unit area: 9 * 4.5 = 40 per cell.
    return cell_grid((0, 0), (BOX, BOX), 1.5 * DMAX, capacity=56)


def test_matches_scipy_20_configurations_jit_vmap(batch, grid):
    fn = jax.jit(jax.vmap(lambda x: delaunay_pairs(x, DMAX, grid=grid)))
    res = fn(jnp.asarray(batch))
    assert not np.any(np.asarray(res.overflow))
    assert not np.any(np.asarray(res.degenerate))
    for b, p in enumerate(batch):
        ref = scipy_pairs(p)
        assert as_set(res, b) == ref, f"configuration {b}"
        assert int(res.count[b]) == len(ref)
    raise_on_overflow(res)  # no flag set: must not raise


def test_brute_force_and_auto_grid(batch):
    p = batch[7][:144]
    ref = scipy_pairs(p)
    nbrs, res = nl_mask(jnp.asarray(p), None)  # O(N^2) candidates
    assert mask_sets(nbrs, res)[0] == ref and not bool(res.insufficient_witnesses)
    eager = delaunay_pairs(jnp.asarray(p), DMAX)  # concrete: grid fitted to the data
    assert as_set(eager) == ref and not bool(eager.overflow)
    traced = jax.jit(lambda x: delaunay_pairs(x, DMAX, capacity=10))(jnp.asarray(p))
    # traced positions: brute-force path; capacity 10 overflows
    assert bool(traced.pair_overflow) and int(traced.count) == len(ref)
    assert as_set(traced) <= ref and int(traced.mask.sum()) == 10
    with pytest.raises(RuntimeError, match="raise `capacity`"):
        raise_on_overflow(traced)


@pytest.mark.parametrize("noise", [1e-3, 1e-9, 0.0])
def test_lattice_near_degenerate(noise):
    rng = np.random.default_rng(3)
    g = np.stack(np.meshgrid(np.arange(12.0), np.arange(12.0)), -1).reshape(-1, 2)
    p = g + noise * rng.standard_normal(g.shape)
    nbrs, res = nl_mask(jnp.asarray(p), None)
    certain, ambiguous = mask_sets(nbrs, res)
    ref = scipy_pairs(p)
    if noise >= 1e-3:
        assert certain == ref and not bool(res.degenerate)
    else:
        # Every certified pair is a true edge; what scipy adds was flagged as ambiguous.
        assert certain <= ref
        assert ref - certain <= ambiguous
        assert bool(res.degenerate) == bool(ambiguous)
    if noise == 0.0:
        # Exact squares: the diagonals are not Voronoi neighbours (4 cells meet in a point).
        assert bool(res.degenerate) and len(certain) == 2 * 12 * 11
    # The exact default settles what the certified test left ambiguous; only exactly
    # co-circular points stay undecided: both diagonals of each of the 11 x 11 squares,
    # counted and flagged ``degenerate`` without overflowing the pair fallback (2N).
    pairs = exact_fn(jnp.asarray(p))
    got = as_set(pairs)
    assert got <= ref and not bool(pairs.overflow)
    if noise > 0.0:
        assert got == ref and not bool(pairs.degenerate)
    else:
        assert bool(pairs.degenerate) and int(pairs.ambiguous_count) == 2 * 11 * 11
        assert got == certain and len(ref - got) == 11 * 11  # scipy picks one diagonal


def test_cell_overflow_flag(batch):
    small = cell_grid((0, 0), (BOX, BOX), 1.5 * DMAX, capacity=8)
    nbrs = nl_fn(jnp.asarray(batch[6]), small)  # cluster at half spacing
    assert bool(nbrs.cell_overflow)
    with pytest.raises(RuntimeError, match="CellGrid.capacity"):
        raise_on_overflow(_flags(nbrs))


def _flags(nbrs):
    from jaxnodule.internal import DelaunayMask

    f = jnp.array(False)
    return DelaunayMask(None, None, None, f, f, nbrs.cell_overflow, nbrs.out_of_grid)


def test_out_of_grid_flag(batch, grid):
    p = jnp.asarray(batch[0]).at[0].set(jnp.array([BOX + 1.0, 3.0]))
    _, res = nl_mask(p, grid)
    assert bool(res.out_of_grid)
    with pytest.raises(RuntimeError, match="outside the cell grid"):
        raise_on_overflow(res)


def test_large_hole_needs_bigger_radius():
    """An edge on the rim of a big hole whose empty circle reaches beyond the cell block."""
    g = np.stack(np.meshgrid(np.arange(0.0, 16.0), np.arange(0.0, 16.0)), -1).reshape(-1, 2)
    g = g + 0.05 * np.random.default_rng(5).standard_normal(g.shape)
    centre = np.array([7.5, 8.5])
    g = g[np.linalg.norm(g - centre, axis=1) > 4.0]
    # Nearly flat triangle at the hole rim: the empty circle through i, j has radius ~4.5.
    tri = np.array([[6.55, 4.6], [8.45, 4.6], [7.5, 4.5]])
    g = g[np.min(np.linalg.norm(g[:, None] - tri[None], axis=-1), axis=1) > 0.6]
    p = np.concatenate([g, tri])
    x = jnp.asarray(p)
    tight = cell_grid((-1, -1), (16, 16), 1.05 * DMAX, capacity=12)
    nbrs, res = nl_mask(x, tight)
    assert bool(res.insufficient_witnesses)
    with pytest.raises(RuntimeError, match="per_sector"):
        raise_on_overflow(res)
    ref = scipy_pairs(p)
    certain, ambiguous = mask_sets(nbrs, res)
    assert certain <= ref  # nothing wrong was reported, something was left undecided
    assert (len(p) - 3, len(p) - 2) in ambiguous  # the rim edge i-j
    nbrs, res = nl_mask(x, None)  # exact candidates: no unseen space
    assert mask_sets(nbrs, res)[0] == ref and not bool(res.insufficient_witnesses)


def test_float32_inputs(batch, grid):
    p32 = batch[12].astype(np.float32)
    nbrs, res = nl_mask(jnp.asarray(p32), grid)
    assert nbrs.idx.dtype == jnp.int32 and nbrs.coverage.dtype == jnp.float32
    ref = scipy_pairs(p32.astype(np.float64))
    certain, ambiguous = mask_sets(nbrs, res)
    # float32 predicates are exact w.r.t. the float32 inputs, or flagged.
    assert not bool(res.insufficient_witnesses) and not bool(res.cell_overflow)
    assert certain <= ref and ref - certain <= ambiguous
    assert certain == ref or bool(res.degenerate)


def test_stale_list_after_small_moves(batch, grid):
    p = batch[14]
    nbrs = nl_fn(jnp.asarray(p), grid)
    moved = p + 0.02 * np.random.default_rng(7).standard_normal(p.shape)
    res = mask_fn(jnp.asarray(moved), nbrs)
    certain, ambiguous = mask_sets(nbrs, res)
    ref = scipy_pairs(moved)
    assert certain <= ref and ref - certain <= ambiguous
    assert not bool(res.insufficient_witnesses) and certain == ref
    # A large move is never wrong either (flags rise instead).
    far = p + 0.6 * np.random.default_rng(8).standard_normal(p.shape)
    far = np.clip(far, 0, BOX)
    res = mask_fn(jnp.asarray(far), nbrs)
    certain, _ = mask_sets(nbrs, res)
    assert certain <= scipy_pairs(far)


def test_each_pair_once(batch, grid):
    nbrs, res = nl_mask(jnp.asarray(batch[2]), grid)
    r, k = np.nonzero(np.asarray(res.mask))
    j = np.asarray(nbrs.idx)[r, k]
    assert np.all(r < j)
    assert len(set(zip(r.tolist(), j.tolist(), strict=True))) == len(r)


def _coverage_violations(p0, p, nbrs, coverage, sectors=8):
    """Rows/sectors where a non-witness now lies nearer than the claimed coverage."""
    idx = np.asarray(nbrs.idx)
    lo, hi = np.asarray(nbrs.block_lo), np.asarray(nbrs.block_hi)
    delta = np.max(np.linalg.norm(p - p0, axis=1))
    bad = 0
    for i in range(len(p)):
        rel = p - p[i]
        d2 = np.sum(rel**2, axis=1)
        sec = np.mod(np.floor(np.arctan2(rel[:, 1], rel[:, 0]) * sectors / (2 * np.pi)), sectors)
        # inside the build-time block shrunk by delta (what _known_region vouches for)
        inside = np.all((p >= lo[i] + delta) & (p <= hi[i] - delta), axis=1)
        other = inside & (np.arange(len(p)) != i) & ~np.isin(np.arange(len(p)), idx[i])
        for s in range(sectors):
            q = other & (sec == s)
            bad += int(np.any(d2[q] < coverage[i, s]))
    return bad


def test_stale_coverage_bound_holds_and_stays_sharp(batch, grid):
    """The stale-list coverage is a true bound after random moves of 1e-6 to 0.05 d0, and
    it does not collapse for tiny moves: at 1e-6 d0 it keeps > 97 % of the fresh coverage
    (summed over finite sectors). The three-sector minimum alone, the bound before the
    edge bands, keeps 0.886 on this layer; the edge bands keep 0.994."""
    from jaxnodule.internal import _known_region, _stale_coverage

    p0 = batch[14]
    nbrs = nl_fn(jnp.asarray(p0), grid)
    rng = np.random.default_rng(3)
    cov_fresh = np.asarray(nbrs.coverage)
    for size in [1e-6, 1e-4, 1e-3, 1e-2, 5e-2]:
        p = p0 + size * rng.uniform(-1, 1, p0.shape)
        delta = _known_region(jnp.asarray(p), nbrs)[0]
        cov = np.asarray(_stale_coverage(nbrs, delta))
        assert _coverage_violations(p0, p, nbrs, cov) == 0, size
        if size == 1e-6:
            fin = np.isfinite(cov_fresh)
            kept = np.sum(np.sqrt(cov[fin])) / np.sum(np.sqrt(cov_fresh[fin]))
            assert kept > 0.97, kept


def test_stale_coverage_sees_a_non_witness_cross_a_sector_edge():
    """Constructed crossing: row 0 has three witnesses at 0.9 d0 in sector 7 ([-45°, 0°))
    and a fourth particle q there at 1.0 d0, 0.01° below the edge; sector 0 holds three
    witnesses at 1.5 d0 and its nearest non-witness at 2.0 d0. Turning q by 0.02° about
    particle 0 carries it into sector 0. The bound must drop to ≤ |q| = 1 there, where
    "fresh coverage minus 2 delta" would still claim 2 - 2 delta; sector 3, far from q,
    keeps its fresh coverage minus 2 delta."""
    from jaxnodule.internal import _known_region, _stale_coverage

    def at(rho, deg):
        a = np.deg2rad(deg)
        return [rho * np.cos(a), rho * np.sin(a)]

    pts = [[0.0, 0.0]]
    pts += [at(0.9, a) for a in (-20, -30, -40)] + [at(1.0, -0.01)]  # sector 7; q = 4
    pts += [at(1.5, a) for a in (10, 20, 30)] + [at(2.0, 25)]  # sector 0
    pts += [at(1.2, a) for a in (140, 150, 160)] + [at(1.8, 155)]  # sector 3
    p0 = np.array(pts) + 10.0
    nbrs = neighbor_list(jnp.asarray(p0), None, per_sector=3, sectors=8)
    assert 4 not in np.asarray(nbrs.idx)[0]  # q is a non-witness of row 0
    p = p0.copy()
    p[4] = np.array(at(1.0, 0.01)) + 10.0
    delta = float(_known_region(jnp.asarray(p), nbrs)[0])
    cov = np.asarray(_stale_coverage(nbrs, delta))
    assert 0 < delta < 1e-3
    assert cov[0, 0] <= 1.0  # q, now in sector 0, is not claimed covered
    assert (2.0 - 2 * delta) ** 2 > 1.0  # what ignoring the crossing would claim
    np.testing.assert_allclose(np.sqrt(cov[0, 3]), 1.8 - 2 * delta, rtol=1e-12)
