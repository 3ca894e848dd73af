"""Cell list: the uniform grid that gathers each particle's candidates.

Particles are sorted by cell id into a ``(n_cells, capacity)`` table; each particle gathers
the particles of its 3x3 cell block as *candidates* (``C = 9 * capacity``). Cell overflow and
particles outside the grid are flagged. Also the bounds of the block where every particle is
known, which the certificates of :mod:`._mask` rely on.

Units: positions and cell sizes in the simulation length unit ``d0``.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["DEFAULT_CELL_FACTOR", "CellGrid", "cell_grid", "cell_grid_for"]

#: Default cell size relative to ``max_distance``. It must exceed 1 so that the 3x3 block
#: always covers the disc of radius ``max_distance`` (completeness); the extra room lets
#: the empty circles of edges along holes be certified.
DEFAULT_CELL_FACTOR = 1.5


@dataclasses.dataclass(frozen=True)
class CellGrid:
    """Uniform cell grid used to gather candidates (a pytree).

    ``shape`` and ``capacity`` are static (they fix array shapes); ``origin`` and
    ``cell_size`` are array leaves, so a grid can be passed straight into a jitted function
    and moved/rescaled without recompiling.

    Attributes:
        origin: (2,) lower-left corner of cell (0, 0), length units.
        lo: (2,) lower corner of the box all particles must lie in (checked:
            ``out_of_grid``). Space outside the box counts as known to be empty, which lets
            edges on the layer boundary be certified.
        hi: (2,) upper corner of that box.
        cell_size: () cell edge length, length units. Should exceed ``max_distance``
            (see :data:`DEFAULT_CELL_FACTOR`); smaller cells are legal but raise the
            ``insufficient_witnesses`` flag whenever the block is too small.
        shape: (nx, ny) number of cells, static.
        capacity: maximum number of particles per cell, static. Exceeding it sets
            ``cell_overflow``.
    """

    origin: jax.Array
    cell_size: jax.Array
    lo: jax.Array
    hi: jax.Array
    shape: tuple[int, int]
    capacity: int


jax.tree_util.register_dataclass(
    CellGrid, data_fields=["origin", "cell_size", "lo", "hi"], meta_fields=["shape", "capacity"]
)


def cell_grid(lo, hi, cell_size: float, capacity: int) -> CellGrid:
    """Grid covering the box ``[lo, hi]`` (host helper, e.g. for the simulation box).

    Args:
        lo: (2,) lower corner of the region particles may occupy.
        hi: (2,) upper corner.
        cell_size: cell edge length (>= ``max_distance``; ``1.5 * max_distance`` is a good
            default).
        capacity: particles per cell. For a layer that may compress to local spacing
            ``s``, ``~1.3 * cell_size**2 / s**2`` (hexagonal packing plus headroom).

    Returns:
        A :class:`CellGrid`. The grid is padded by one cell-size fraction on each side so
        that particles exactly on ``hi`` are inside.
    """
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    cell_size = float(cell_size)
    pad = 1e-6 * cell_size + 1e-9 * float(np.max(np.abs(np.concatenate([lo, hi]))))
    origin = lo - pad
    shape = tuple(int(n) for n in np.floor((hi + pad - origin) / cell_size).astype(int) + 1)
    return CellGrid(
        origin=jnp.asarray(origin),
        cell_size=jnp.asarray(cell_size),
        lo=jnp.asarray(lo),
        hi=jnp.asarray(hi),
        shape=(max(shape[0], 1), max(shape[1], 1)),
        capacity=int(capacity),
    )


def cell_grid_for(positions, cell_size: float, capacity: int | None = None) -> CellGrid:
    """Grid fitted to concrete ``positions`` (host helper; not for traced values).

    Args:
        positions: (N, 2) concrete array.
        cell_size: cell edge length.
        capacity: particles per cell; default ``max(8, ceil(1.5 * max occupancy) + 2)``.

    Returns:
        A :class:`CellGrid` covering the bounding box of ``positions``.
    """
    p = np.asarray(positions, dtype=np.float64)
    grid = cell_grid(p.min(axis=0), p.max(axis=0), cell_size, capacity or 1)
    if capacity is None:
        c = np.floor((p - np.asarray(grid.origin)) / cell_size).astype(np.int64)
        c = np.clip(c, 0, np.asarray(grid.shape) - 1)
        occ = np.bincount(c[:, 0] * grid.shape[1] + c[:, 1]).max() if len(p) else 0
        grid = dataclasses.replace(grid, capacity=max(8, math.ceil(1.5 * occ) + 2))
    return grid


def _as_float(positions) -> jax.Array:
    """``positions`` as a jax array of a float dtype (integers become the default float)."""
    positions = jnp.asarray(positions)
    if not jnp.issubdtype(positions.dtype, jnp.floating):
        positions = positions.astype(jnp.result_type(float))
    return positions


def _cell_candidates(positions, grid: CellGrid):
    """Candidates from the 3x3 cell block: (N, 9*cap) idx, block bounds, flags."""
    n = positions.shape[0]
    dt = positions.dtype
    nx, ny = grid.shape
    cap = grid.capacity
    ncell = nx * ny
    nvec = jnp.array([nx, ny], jnp.int32)
    origin = jnp.asarray(grid.origin, dt)
    cs = jnp.asarray(grid.cell_size, dt)

    f = (positions - origin) / cs
    finite = jnp.all(jnp.isfinite(f), axis=1)
    # Clip before the int cast: casting huge/NaN floats is undefined.
    fc = jnp.clip(jnp.floor(jnp.where(finite[:, None], f, 0)), -1, nvec.astype(dt))
    ci = fc.astype(jnp.int32)
    inside = finite & jnp.all((ci >= 0) & (ci < nvec), axis=1)
    inside = inside & jnp.all((positions >= grid.lo) & (positions <= grid.hi), axis=1)
    ci = jnp.clip(ci, 0, nvec - 1)
    cid = ci[:, 0] * ny + ci[:, 1]

    order = jnp.argsort(cid, stable=True).astype(jnp.int32)
    counts = jnp.bincount(cid, length=ncell)
    starts = jnp.cumsum(counts) - counts
    r = jnp.arange(cap)
    slot = jnp.clip(starts[:, None] + r[None, :], 0, max(n - 1, 0))
    table = jnp.where(r[None, :] < counts[:, None], order[slot], n).astype(jnp.int32)
    table = jnp.concatenate([table, jnp.full((1, cap), n, jnp.int32)], axis=0)

    off = jnp.array([(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)], jnp.int32)
    nb = ci[:, None, :] + off[None, :, :]
    ok = jnp.all((nb >= 0) & (nb < nvec), axis=-1)
    ncid = jnp.where(ok, nb[..., 0] * ny + nb[..., 1], ncell)
    cand = table[ncid].reshape(n, 9 * cap)

    # Bounds of the block where every particle is known. Cells beyond the grid are empty
    # (all particles are inside, else flagged), so the block is open there.
    cif = ci.astype(dt)
    # A block that reaches the outermost cell row is open on that side too: nothing lies
    # beyond the grid (else ``out_of_grid`` is flagged).
    lo = jnp.where(ci >= 2, origin + (cif - 1) * cs, -jnp.inf)
    hi = jnp.where(ci <= nvec - 3, origin + (cif + 2) * cs, jnp.inf)
    eps = jnp.finfo(dt).eps
    tol = 16 * eps * (jnp.abs(origin) + (jnp.max(nvec) + 2) * cs + jnp.abs(positions))
    block_lo = lo + tol
    block_hi = hi - tol
    overflow = jnp.any(counts > cap)
    return cand, block_lo, block_hi, overflow, ~jnp.all(inside)
