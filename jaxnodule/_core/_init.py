"""Initial condition of the paper ("Simulation Parameters").

N particles are placed at random in an L × L square with no two closer than d_min, by
random sequential adsorption (RSA): uniform proposals, each accepted only if it keeps d_min
to every particle accepted before it. Voronoi neighbours closer than d_max are linked with
rest lengths and preferred directions that make the initial state free of force and torque.
Particles closer than ``fixed_band`` to the perimeter are fixed in position and angle.

Placement runs once, on the host, with NumPy's PCG64 generator seeded by ``seed``: it is
reproducible across platforms, and it is not part of any hot loop.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import PackingError
from ._params import Params, validate_params
from ._state import Particles, State, default_capacity, make_links

#: Jamming coverage of 2D random sequential adsorption of discs (Feder 1980; Hinrichsen,
#: Feder & Jøssang 1986: 0.5472). Above it RSA cannot place the requested particles.
RSA_JAMMING_COVERAGE = 0.5472


def random_packing(
    n: int, box: float, d_min: float, seed: int, max_attempts_per_particle: int = 20000
) -> np.ndarray:
    """RSA placement of ``n`` points in [0, box]² with pairwise distances ≥ ``d_min``.

    Proposals are drawn in batches and checked against a grid of cell size d_min/√2 (at
    most one accepted point per cell); conflicts inside a batch are resolved in proposal
    order, so the result is exactly sequential RSA.

    Args:
        n: number of points.
        box: side length L, d0.
        d_min: minimum distance, d0.
        seed: NumPy seed.
        max_attempts_per_particle: give up after this many proposals per point.

    Returns:
        (n, 2) float64 positions.

    Raises:
        PackingError: if the coverage n π d_min²/4 / L² exceeds the RSA jamming limit, or
            if placement does not finish within the attempt budget.
    """
    if n < 1:
        raise PackingError(f"N={n} must be a positive number of particles")
    if box <= 0:
        raise PackingError(f"L={box} must be positive")
    coverage = n * math.pi * d_min**2 / 4 / box**2
    if coverage > RSA_JAMMING_COVERAGE:
        n_max = int(RSA_JAMMING_COVERAGE * box**2 / (math.pi * d_min**2 / 4))
        raise PackingError(
            f"cannot place N={n} particles with d_min={d_min} in an L={box} square: "
            f"disc coverage {coverage:.3f} exceeds the random-packing (RSA jamming) limit "
            f"{RSA_JAMMING_COVERAGE}; use N <= {n_max}, a larger L, or a smaller d_min"
        )
    rng = np.random.default_rng(seed)
    pts = np.zeros((n, 2))
    if d_min <= 0:
        pts[:] = rng.uniform(0.0, box, size=(n, 2))
        return pts
    h = d_min / math.sqrt(2.0)
    ng = int(math.ceil(box / h))
    grid = -np.ones((ng + 4, ng + 4), dtype=np.int64)  # 2-cell padding, no bounds checks
    offs = np.array([(a, b) for a in range(-2, 3) for b in range(-2, 3)])
    placed = 0
    attempts = 0
    budget = max_attempts_per_particle * n
    d2min = d_min * d_min
    while placed < n:
        if attempts > budget:
            raise PackingError(
                f"random packing of N={n} particles with d_min={d_min} in an L={box} "
                f"square did not finish after {attempts} proposals (placed {placed}); the "
                f"coverage {coverage:.3f} is too close to the jamming limit "
                f"{RSA_JAMMING_COVERAGE}: lower N or d_min, or enlarge L"
            )
        batch = int(min(2048, max(64, 8 * (n - placed))))
        cand = rng.uniform(0.0, box, size=(batch, 2))
        attempts += batch
        cell = np.minimum((cand / h).astype(np.int64), ng - 1) + 2
        nb = grid[cell[:, None, 0] + offs[None, :, 0], cell[:, None, 1] + offs[None, :, 1]]
        has = nb >= 0
        nbp = pts[np.where(has, nb, 0)]
        d2 = np.sum((nbp - cand[:, None, :]) ** 2, axis=-1)
        ok = ~np.any(has & (d2 < d2min), axis=1)
        idx = np.flatnonzero(ok)
        if idx.size == 0:
            continue
        c = cand[idx]
        dd = np.sum((c[:, None, :] - c[None, :, :]) ** 2, axis=-1)
        clash = np.triu(dd < d2min, k=1)
        accepted = np.zeros(idx.size, bool)
        for a in range(idx.size):
            if placed >= n:
                break
            # exact sequential order: a clashes only with earlier *accepted* candidates
            if np.any(accepted[:a] & clash[:a, a]):
                continue
            accepted[a] = True
            pts[placed] = c[a]
            gi, gj = cell[idx[a]]
            grid[gi, gj] = placed
            placed += 1
    return pts


def boundary_mask(r: np.ndarray, box: float, band: float) -> np.ndarray:
    """(N,) bool: particles closer than ``band`` to the perimeter of [0, box]²."""
    dist = np.minimum(np.minimum(r[:, 0], box - r[:, 0]), np.minimum(r[:, 1], box - r[:, 1]))
    return dist < band


def init_state(
    seed: int = 0,
    n: int = 400,
    box: float = 20.0,
    params: Params = Params(),
    capacity: int | None = None,
    dtype=None,
) -> State:
    """The paper's stress-free initial state.

    Args:
        seed: seeds both the placement and the PRNG key of the stochastic rules.
        n: number of particles N (default 400).
        box: side length L of the square, d0 (default 20).
        params: physical parameters (uses d_min, d_max, fixed_band).
        capacity: link-slot capacity M; default :func:`default_capacity` (N).
        dtype: float dtype of the state (default: jax's default float).

    Returns:
        A :class:`State` at t = 0 with every initial link stress-free.

    Raises:
        PackingError: if the density cannot be packed.
        ValueError: if a parameter is invalid or the capacity is too small for the
            initial links.
    """
    validate_params(params)
    r_np = random_packing(n, box, float(params.d_min), seed)
    fixed = boundary_mask(r_np, box, float(params.fixed_band))
    return state_from_positions(r_np, fixed, seed, params, capacity, dtype)


def annulus_state(
    seed: int,
    r_in: float,
    r_out: float,
    box: float,
    params: Params = Params(),
    capacity: int | None = None,
    dtype=None,
) -> State:
    """A free ring of cells: the paper's stress-free packing cut to an annulus.

    An RSA packing at the paper's density in a square of side 2 r_out, kept where
    r_in < |r − c| < r_out, centred in a ``box`` × ``box`` domain; no cell is fixed. Under
    its hoop tension the ring's hole closes while its width contracts, so a kymograph
    along a diameter shows two bands (the ring's two sides) that fuse: the fusion movie of
    ``benchmarks/rendered_movies.py``.

    Args:
        seed: placement and PRNG seed.
        r_in, r_out: inner and outer radius, d0 (0 ≤ r_in < r_out).
        box: side of the domain, d0 (≥ 2 r_out + 2, room for the neighbour grid).
        params, capacity, dtype: as :func:`init_state`.
    """
    validate_params(params)
    if not (0 <= r_in < r_out):
        raise ValueError(f"annulus radii r_in={r_in}, r_out={r_out}: need 0 <= r_in < r_out")
    if box < 2 * r_out + 2:
        raise ValueError(f"box={box} must be >= 2 r_out + 2 = {2 * r_out + 2} d0")
    side = 2.0 * r_out
    sq = random_packing(int(round(side * side)), side, float(params.d_min), seed)
    rad = np.hypot(*(sq - 0.5 * side).T)
    r_np = sq[(rad > r_in) & (rad < r_out)] + 0.5 * (box - side)
    fixed = np.zeros(len(r_np), bool)
    return state_from_positions(r_np, fixed, seed, params, capacity, dtype)


def state_from_positions(
    r_np: np.ndarray,
    fixed: np.ndarray,
    seed: int,
    params: Params = Params(),
    capacity: int | None = None,
    dtype=None,
) -> State:
    """A stress-free state on given positions: Voronoi neighbours closer than d_max are
    linked with rest lengths and preferred directions that make it free of force and
    torque; anchors at the positions.

    Args:
        r_np: (N, 2) positions, d0.
        fixed: (N,) bool, fixed particles.
        seed: seed of the state's PRNG key.
        params: uses d_max.
        capacity: link-slot capacity M; default :func:`default_capacity` (N).
        dtype: float dtype of the state (default: jax's default float).
    """
    from .._geometry import certified_delaunay_pairs, delaunay_pairs, raise_on_overflow

    dtype = dtype or jnp.zeros(()).dtype
    d_max = float(params.d_max)
    n = len(r_np)
    # exact O(N^2) candidate search for moderate N (one-off); cell grid beyond. The
    # certified kernel first, so the initial links of every seeded run stay as they were;
    # where its witnesses cannot certify a row (dense or uneven packings) the exact
    # completion settles the layer instead of the run stopping.
    grid = None if n <= 2000 else "auto"
    pairs = certified_delaunay_pairs(jnp.asarray(r_np), d_max, grid=grid)
    if bool(pairs.insufficient_witnesses):
        pairs = delaunay_pairs(jnp.asarray(r_np), d_max, grid=grid)
    raise_on_overflow(pairs)
    m = np.asarray(pairs.mask)
    i = np.asarray(pairs.i)[m]
    j = np.asarray(pairs.j)[m]
    cap = default_capacity(n) if capacity is None else int(capacity)
    if cap < i.size:
        raise ValueError(
            f"capacity={cap} link slots is too small for the {i.size} initial links; "
            f"use capacity >= {i.size} (default for N={n} is {default_capacity(n)})"
        )
    r = jnp.asarray(r_np, dtype)
    phi = jnp.zeros((n,), dtype)
    links, _ = make_links(r, phi, i, j, cap)
    links = links._replace(
        ell=links.ell.astype(dtype),
        theta_i=links.theta_i.astype(dtype),
        theta_j=links.theta_j.astype(dtype),
    )
    particles = Particles(r=r, phi=phi, r0=r, phi0=phi, fixed=jnp.asarray(fixed))
    return State(
        particles=particles,
        links=links,
        t=jnp.zeros((), dtype),
        key=jax.random.PRNGKey(seed),
        overflow=jnp.array(False),
    )
