"""Exact Voronoi pairs from :func:`voronoi_candidates` (certified mask + exact fallback),
and the public :func:`delaunay_pairs`, exact by default, built on it.

Reference: scipy's Delaunay triangulation (tests/_layers.py ``scipy_pairs``), pairs closer
than ``d_max``. The "hard" layers mimic simulation states at high force: dense clusters at
spacing ~0.45 next to big holes, where :func:`delaunay_mask` leaves rows ``incomplete`` and
pairs ``ambiguous``.
"""

import base64
import functools
import zlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _layers import scipy_pairs

from jaxnodule.internal import (
    cell_grid,
    delaunay_mask,
    delaunay_pairs,
    neighbor_list,
    raise_on_overflow,
    voronoi_candidates,
)

D_MAX = 2.0

# Two saved simulation states (float64 positions, zlib + base64) on which `delaunay_mask`
# misses true pairs: R_F4 (N=100, 10x10 box, F*=4) and R_FAIL (N=64, 8x8 box; particle 6
# stays incomplete even with the brute-force list).
_R_F4 = (
    "eNoN0Y8/0/sewPGZKEM229gPZvt+kxvpXlocJ/V5d8Qy5Wcd1VUn6uHQVV11EFIj5yiSkLCmnTqTHacUu8qPBw6hnH"
    "P9ODoY1TmaO9VCZzOM/Lj9Ca/X03Sv1QcPdy4Q7iVfH/MfRe1EXyeW1wh6GHjkaqdTBzqcfjRf68MF4pJoKXAHBsH0"
    "s7LWlwy4cFcTNq7gwRmh2+66Zjp0uhdzCxQYrLpiVuASwgVR58DBPpIEbR2biLj4ix10YUnwylWFboTtPu1KxkCbn8"
    "jxirEGrzzis3i+FlEGt/DHcmhwzTqDqXboR9teECQy1TRKnDKTbmxjwb88Y49uPMqD56ZBsxUNDoC/0zmbT02i957d"
    "Ro+1OOQwn50fLcPBq/aEMJcwjNo2fNY1FMaGdbUEWr+UA73rBhTbflShcwmxmXuqMNCkawTlUgsgpxCyXzmT4PUFS+"
    "bQHAYpgxX0gIG3aGmEOj7QzwTNpaCEyyoNms4O+xKv4ELh/Y5NOb4YnNQdusPpnEenBzxjS7N44HGk9NH/mlQo+d7B"
    "j1E/msADG50UX6NGSQK72EgtHQLPp+5zfsqD2BN1cblniBAdn9BaVD6KvuC9TXrVYQ297lKuz9MRtHusKiiNNIn8J+"
    "VZYg9b8BtLYOTrp5GELc68Gs+C8sQeK6eJFbTZefWFW0MYWHz9uy/FmQllAvNVa3IwEB9T+ieWUWA2lT4issXhvTD5"
    "55wiezjyZ8SNAu4U8qZyvylewMC7YrThZbQ11Mx9S/bT8iBD+STkWboVdBgGolin7UCQ1uzrKPvkdPGnk3fredDrYd"
    "qc/hkGO5dPvcuNYIK7fCAPx96gxyHoFr9HhzaW1P8g8bWBUfXnkX6Tw+h8QXBos8AeHu1tEW8qZMAipVUW6dSP8hlb"
    "Unvb7UBOyxW5nG1HO5Lmx7xDcYiWHSLtSLMBC2GcJvyT663Blq4/cing8ODaAcYyBmUU66jpfAJ0hf6eFf/LW7R+Xh"
    "FUukyC2y1GVGMtEXIJS04dnUxQuzkUXn+IQWWV6GPPbSYExoVEKGgYUIc9BzKkOsTdgrn0p9ajClfGZke+Jbg/XBXj"
    "M4rByoOmmhNCPfJvqPVpOWNAzVEbkjMc6GDDDRTcCZlB/1mX9u90GRc4wzWbXXPMYSjVnLKgxkEXFiaRX8SgJiXxKn"
    "nKHojULxsNH2gQwVRdvZkwgQTGQ3yl8R+o0ZDmPr/JGrIbbJa19AlUkJB8POWmFaydPNhSlqxBfxVWeZeKOHDA8pTf"
    "oIke7b1yrv6ywRoyS3fl6akciM80WcskYVDPkvA/XsLArgF/bdJmDEkrtO2OAjIQyOvrJm/HIOWUqfxGHgbhtA7z6J"
    "dkSM+PVW4xm0PimoOG8A12cFHWUVlhOY/sr8tfrLdmQq/TPx7Vx9uCfvxuT8keDM6Uhz/doebBzWLlrCWFAPhiW2TA"
    "Pjb4++1hSW006AtE6K4s4EBbcZsZ0QKH1q/ik+5V4iAxpfhXNXEBS2E39ZzCYa19pKhIyQLyzuTyZwvNaPkHQaFRKB"
    "V8jRaEnnoetNep74s9cGhf/Hjp0OtZZOj+ii0tav30mXiyxEeJyKrxsR4TEuyxCi7c27eCzNfvdCs6zgRRaGPKVpNB"
    "9GE1fb+kCYfDmfb8nxQTaHzboos3YLBm1z+rZ0oIMHy2dWbZnQ3sA6GPoqtVSF68f9+6P2nA8ukTjg/h0Of69yfFwn"
    "ZUrU4Zx/87h+K2r3p+ef8Ukiekr4wE8+B21tLEiG4aiRTnY2sGu5AoKvq18g0RgpIUwwfEC2im8ppY28KCN2pjPiHc"
    "gCwKZ9zst9oCeZ77onaEAyFf0xdYszicdf/2Sv2xT52a3od1203gL9sN0F1iBobG39gM0+fob8flrPouFkhIYwFZi0"
    "oUU14dqTisQ2+tKitabjHg198K41LgHep7cYffEEAF6VFTfp6EDDH8hO98w9+jVsZQrCxLg84FzKUZutmw/Vhn45oJ"
    "Fhza5fhY5oXBnNeNyw88ltBOYZReHKlCPwcPbpR/I0bfZTSHHVnLgOdGjkSL0GWUaty9klZtC78GpxYMutFARBU9uT"
    "9dh6w+55CeLuHg73Az26V2CYmi2/X6bAy+39TQqTu1Gv4PEgHOAA=="
)
_R_FAIL = (
    "eNoBAAT/++Ko1LTnPABAx/vc8mwJAkD2Pe0jIw4aQGiGc53Nh+c/00mUX5OtEUCVcUijC6IbQPwVf3IkDfg/MK3CwS"
    "083D9n9ViNrFoAQK8vKia1qgpAIXRN93bKEEDMRNvDOgTzP5C08J0luAVAI4ukcTheCEAe6x0+PPUeQMXFG8Kq2xVA"
    "cgsJ2ubXBkCRE9t+SVn0P7kXyDAcSQJAC3Kks5LaBkCgKHaYyYQcQJoQHHlr0RhAuIA+j4NcBECjCR1QL5MdQASa+m"
    "0a2Pk/917uZmlNHEBbZ0N3P1MTQN72JQi+Ax1Ac1Wg1U1aDkAmQsttV+gDQOgOLp2H1glArOGJ+A1cBkCafP9U/twd"
    "QAZbDVmXUQhAv46PITuNHEBrF260kaMTQGCGmFHQEPU/QyMbtxuY/j/A42G8e2PEP9po2z/ppxpAWCZhzAFz6T+AzR"
    "GFYNYMQNgB1PriIBBAjENuDLf+HUAWjhWrz7wSQKiLHvbUXQhAn5BkwtgrDkC79NLWc5sFQBqVMShU3x5AVDxGNRUC"
    "/T/QYjG4kYLVP84E8iAf9AJArlLwnZZrH0AUB5fRIYkMQAg/kAeNYARAUKt6ckgY2T8R0waXhdwEQCiBj6EOlQJAdA"
    "oZyFrAEECAZQTKE8urP3mtfstsfg5AyHDLKRMCAUCAlrWvthsdQGjmroGjxx5A2JOwW+Rj4D+Mb+tGnaf3Pzg+VJi7"
    "oA9A59BQAgqrHEAfcYHCYfceQMATngWOhdY/XRSNSWULF0ABVbFuRrrvP/AMiSW2HO4/wcdj5Bf4HkBAcewLeVAWQP"
    "BloS8iQOY/61I76itwGkCy+g1M8NEYQBcb+i/Unv8/N35QQBeYBUBYPZpr6XbjP0kFxTC22BdAP3ZHFq0jH0AUzMMM"
    "BBkGQAujrVH8L/o/0TBgPuV4BEBwfAs5j9zWPz5lPyPZ7hNAIsygiXsoDECMw+/95oX6P5WoJe59IAtALediCbg3A0"
    "BJSWsshHEQQMjB2lWQVgNA3MpB0eRfHEDewF1FGeQWQBcBDGIvDRpASzhHpstcHUCux7ssabPyP3JmHubSIBpAOgyb"
    "sGW4HUBOccPWQWICQAY8ib7lURFAGNO8uRoDHUDA1faBzk7KP7CiuvHF+eU/ks1+I1qc/T+TxhclrbcHQOUiaucEKB"
    "ZA3wclhDgZH0AAW23HEW2RP4HhP2mVDx5Adfdmrvs56j9KVDTurKYTQGjCIoE3JB9Addmm6DJ9G0CY97BmbOwNQHBK"
    "OxbJIO0/PSIeokxZAUD+hR49gITwPxDbrW8L2gZA5wz4GPW4BUD5KaxDv2AYQAD04/dJY5k/giJGlSl3/T/0OxDmhQ"
    "cbQMhgvEecOug/AD5rH9SFlT+nyLem"
)


def _decode(s):
    return np.frombuffer(zlib.decompress(base64.b64decode("".join(s))), "<f8").reshape(-1, 2)


R_F4, R_FAIL = _decode(_R_F4), _decode(_R_FAIL)


def _grid(box, capacity=48):
    return cell_grid((-0.5, -0.5), (box + 0.5, box + 0.5), 3.0, capacity)


def hard_layer(seed, n=100, box=10.0):
    """Dense jittered-hexagonal clusters (spacing 0.45) on the rims of big holes, plus a
    sparse background (darts, min distance 0.7), truncated to exactly ``n`` particles."""
    rng = np.random.default_rng(seed)
    holes = rng.uniform(1, box - 1, (int(rng.integers(2, 4)), 2))
    hr = rng.uniform(1.5, 3.0, len(holes))
    cr = rng.uniform(1.0, 2.2, len(holes))
    ang = rng.uniform(0, 2 * np.pi, len(holes))
    off = (hr + cr * rng.uniform(0.3, 0.9, len(holes)))[:, None]
    clus = holes + off * np.stack([np.cos(ang), np.sin(ang)], 1)
    s = 0.45
    pts = []
    for c, rad in zip(clus, cr, strict=True):
        m = int(rad / s) + 1
        for a in range(-m, m + 1):
            for b in range(-m, m + 1):
                p = c + s * np.array([a + 0.5 * b, b * np.sqrt(3) / 2]) + rng.normal(0, 0.04, 2)
                if np.linalg.norm(p - c) < rad and np.all((p >= 0) & (p <= box)):
                    pts.append(p)
    pts = pts[:n]
    for _ in range(20000):
        if len(pts) >= n:
            break
        p = rng.uniform(0, box, 2)
        if np.any(np.linalg.norm(holes - p, axis=1) < hr):
            continue
        if np.any(np.linalg.norm(clus - p, axis=1) < cr + 0.3):
            continue
        if pts and np.min(np.linalg.norm(np.array(pts) - p, axis=1)) < 0.7:
            continue
        pts.append(p)
    assert len(pts) == n
    return np.array(pts)


def reported(vc, idx):
    """All pairs of a (concrete, unbatched) result as a list of sorted tuples."""
    idx = np.asarray(idx)
    out = [(int(i), int(idx[i, k])) for i, k in np.argwhere(np.asarray(vc.mask))]
    ok = np.asarray(vc.extra_mask)
    out += [
        (int(i), int(j))
        for i, j in zip(np.asarray(vc.extra_i)[ok], np.asarray(vc.extra_j)[ok], strict=True)
    ]
    assert all(i < j for i, j in out)
    return out


def truth(r):
    return {tuple(int(x) for x in e) for e in scipy_pairs(np.asarray(r), D_MAX)}


@functools.partial(jax.jit, static_argnames=("rows", "pairs", "global_rows"))
def run(r, reference, grid, rows=16, pairs=16, global_rows=8):
    """List built from ``reference`` (``grid`` passed as a jit argument), then the exact
    pairs at ``r``; also the flag counts of the certified mask alone."""
    nbrs = neighbor_list(reference, grid)
    res = delaunay_mask(r, nbrs, D_MAX)
    vc = voronoi_candidates(
        r, nbrs, D_MAX, fallback_rows=rows, fallback_pairs=pairs, global_rows=global_rows
    )
    return vc, nbrs.idx, jnp.sum(res.incomplete), jnp.sum(res.ambiguous)


def check_exact(vc, idx, r):
    assert not bool(vc.cell_overflow) and not bool(vc.out_of_grid)
    assert not bool(vc.unresolved)
    got = reported(vc, idx)
    assert len(got) == len(set(got)), "a pair was reported twice"
    assert set(got) == truth(r)


GRID = _grid(10.0)
#: Hard layers that fit the grid capacity (seed 10 overflows a cell).
HARD_SEEDS = [s for s in range(13) if s != 10]


def test_saved_configuration_f4():
    r = jnp.asarray(R_F4)
    vc, idx, n_inc, _ = run(r, r, GRID)
    assert int(n_inc) > 0, "configuration no longer exercises the fallback"
    check_exact(vc, idx, R_F4)


def test_saved_configuration_fail_brute_force():
    r = jnp.asarray(R_FAIL)
    vc, idx, n_inc, _ = run(r, r, None)  # O(N^2) candidates: particle 6 stays incomplete
    assert int(n_inc) > 0
    check_exact(vc, idx, R_FAIL)


def test_hard_configurations():
    flagged = 0
    for seed in HARD_SEEDS:
        r = hard_layer(seed)
        rj = jnp.asarray(r)
        vc, idx, n_inc, n_amb = run(rj, rj, GRID)
        flagged += int(n_inc) + int(n_amb) > 0
        check_exact(vc, idx, r)
    assert flagged >= 8  # the layers really are hard for the certified mask alone


def test_stale_list():
    rng = np.random.default_rng(1)
    for seed in (1, 3):
        r0 = hard_layer(seed)
        r = r0 + rng.normal(0, 1e-3, r0.shape)
        vc, idx, _, _ = run(jnp.asarray(r), jnp.asarray(r0), GRID)
        check_exact(vc, idx, r)


def test_capacity_exceeded_is_flagged_never_wrong():
    """A list stale by ~0.05 leaves > 16 rows incomplete: more than the capacity. (At
    0.01 the edge-band coverage keeps all but 5 rows complete; see the stale-list test.)"""
    rng = np.random.default_rng(2)
    r0 = hard_layer(2)
    r = r0 + rng.normal(0, 5e-2, r0.shape)
    vc, idx, n_inc, _ = run(jnp.asarray(r), jnp.asarray(r0), GRID)
    assert int(n_inc) > 16
    assert bool(vc.unresolved)
    got = reported(vc, idx)
    assert len(got) == len(set(got))
    assert set(got) <= truth(r)  # never a wrong pair


def test_local_rows_settle_hard_layers_without_all_n_rows():
    """The block-local row recomputation plus the all-N pair test settle every hard layer
    exactly with ``global_rows=0`` (no row is recomputed against all N); without the pair
    test the edges whose empty circle leaves the block stay open and are flagged."""
    flagged_without_pairs = 0
    for seed in HARD_SEEDS:
        r = hard_layer(seed)
        rj = jnp.asarray(r)
        vc, idx, n_inc, _ = run(rj, rj, GRID, rows=16, pairs=16, global_rows=0)
        check_exact(vc, idx, r)
        vc0, idx0, _, _ = run(rj, rj, GRID, rows=16, pairs=0, global_rows=0)
        got = reported(vc0, idx0)
        assert set(got) <= truth(r)  # never a wrong pair
        if set(got) != truth(r):
            assert bool(vc0.unresolved)  # a missing pair is always flagged
        flagged_without_pairs += bool(vc0.unresolved)
    assert flagged_without_pairs >= 1  # the pair test has work to do on these layers


def test_rows_the_block_cannot_settle_go_to_all_n():
    """A list stale by 2.5 d0 (one particle moved that far): every block shrinks by the
    displacement and no longer holds its row's d_max disc, so no row is settled locally;
    the all-N row recomputation settles them all."""
    r0 = hard_layer(3)
    rng = np.random.default_rng(5)
    r = r0 + rng.normal(0, 1e-4, r0.shape)
    # Move one particle by 2.5 d0: its build-time block no longer holds its d_max disc.
    far = int(np.argmin(np.linalg.norm(r0 - 5.0, axis=1)))
    r[far] += np.array([2.5, 0.0])
    rj = jnp.asarray(r)
    for g, exact in ((0, False), (104, True)):
        vc, idx, _, _ = run(rj, jnp.asarray(r0), GRID, rows=104, pairs=64, global_rows=g)
        got = reported(vc, idx)
        assert set(got) <= truth(r)
        if exact:
            check_exact(vc, idx, r)
        else:
            assert bool(vc.unresolved)


# ----------------------------------------------------------------------------------------
# Public delaunay_pairs: exact by default, the certified kernel flagged when incomplete
# ----------------------------------------------------------------------------------------

#: 13 uniform (Poisson) layers, N = 128 to 384 at 0.5 to 8 particles per d0^2: plain random
#: points, on which the certified kernel alone misses pairs in most layers (a sector holds
#: more neighbours than its 3 witnesses) and flags them.
UNIFORM_BRUTE = {128: (0.5, 1.0, 2.0, 4.0, 8.0), 384: (0.5, 1.0, 2.0, 3.0, 4.0)}
UNIFORM_GRID = (300, 14.0, 3)  # N, box, layers: the cell-grid path, density ~1.5
UNIFORM_GRID_CELLS = cell_grid((0.0, 0.0), (UNIFORM_GRID[1],) * 2, 1.5 * D_MAX, 40)


def _uniform(n, box, seed):
    r = np.random.default_rng(seed).uniform(0.0, box, (n, 2))
    assert jnp.asarray(r).dtype == jnp.float64
    return r


def _pair_set(res, b):
    i, j, m = (np.asarray(x)[b] for x in (res.i, res.j, res.mask))
    return set(zip(i[m].tolist(), j[m].tolist(), strict=True))


def _batched(**kw):
    """``delaunay_pairs`` under jit + vmap: traced positions, so ``grid="auto"`` uses the
    O(N^2) candidates; ``kw`` as for :func:`delaunay_pairs`."""
    return jax.jit(jax.vmap(lambda x: delaunay_pairs(x, D_MAX, **kw)))


def _uniform_results(**kw):
    """(layers, result) per group of :data:`UNIFORM_BRUTE` and :data:`UNIFORM_GRID`."""
    out = []
    for n, densities in UNIFORM_BRUTE.items():
        layers = [_uniform(n, np.sqrt(n / d), 1000 * n + k) for k, d in enumerate(densities)]
        out.append((layers, _batched(**kw)(jnp.asarray(np.stack(layers)))))
    n, box, count = UNIFORM_GRID
    layers = [_uniform(n, box, 7 + k) for k in range(count)]
    out.append((layers, _batched(grid=UNIFORM_GRID_CELLS, **kw)(jnp.asarray(np.stack(layers)))))
    return out


def test_default_delaunay_pairs_equal_scipy_on_uniform_points():
    """The default (exact) ``delaunay_pairs`` is scipy's Delaunay edges below d_max on 13
    plain uniform layers, each pair once, sorted, no flag set. Catches the default falling
    back to the certified kernel (pairs missing in most of these layers, see the next
    test), the exact path dropping its extra pairs, or reporting one twice."""
    seen = 0
    for layers, res in _uniform_results():
        assert not np.any(np.asarray(res.overflow))
        assert not np.any(np.asarray(res.degenerate))
        for b, r in enumerate(layers):
            ref = truth(r)
            assert _pair_set(res, b) == ref, f"N={len(r)}, layer {b}"
            assert int(res.count[b]) == len(ref)
            m, i, j = (np.asarray(x)[b] for x in (res.mask, res.i, res.j))
            assert np.array_equal(m, np.arange(m.size) < len(ref))  # first `count` entries
            key = i[m] * (len(r) + 1) + j[m]
            assert np.all(np.diff(key) > 0)  # sorted by (i, j), no repeats
            seen += 1
    assert seen == 13


def test_certified_kernel_flags_whenever_its_list_is_incomplete():
    """``exact=False`` (the certified kernel) never reports a wrong pair, misses pairs on
    most uniform layers, and sets ``insufficient_witnesses`` or ``degenerate`` on every
    layer where it misses one. Catches the flag losing a cause (e.g. the rows left
    ``incomplete``) and ``exact=False`` quietly running the exact path."""
    incomplete = 0
    for layers, res in _uniform_results(exact=False):
        assert not np.any(np.asarray(res.fallback_overflow))
        for b, r in enumerate(layers):
            got, ref = _pair_set(res, b), truth(r)
            assert got <= ref, "the certified kernel reported a wrong pair"
            if got != ref:
                incomplete += 1
                assert bool(res.insufficient_witnesses[b]) or bool(res.degenerate[b])
                assert bool(res.overflow[b]) or bool(res.degenerate[b])
    assert incomplete >= 8, incomplete  # measured: 10 of 13


def test_exact_capacity_exceeded_is_flagged_never_silent():
    """With no room for the exact completion (all three capacities 0) the exact path
    reports only true pairs, and wherever it misses one ``fallback_overflow`` (part of
    ``overflow``) is set and :func:`raise_on_overflow` names the capacities. Catches the
    capacity flag not reaching :class:`DelaunayPairs`."""
    layers = [_uniform(128, np.sqrt(128 / d), 5 + k) for k, d in enumerate((1.0, 2.0, 4.0))]
    res = _batched(fallback_rows=0, global_rows=0, fallback_pairs=0)(jnp.asarray(np.stack(layers)))
    missed = 0
    for b, r in enumerate(layers):
        got, ref = _pair_set(res, b), truth(r)
        assert got <= ref
        if got != ref:
            missed += 1
            assert bool(res.fallback_overflow[b]) and bool(res.overflow[b])
    assert missed >= 2
    with pytest.raises(RuntimeError, match="fallback_rows"):
        raise_on_overflow(res)
