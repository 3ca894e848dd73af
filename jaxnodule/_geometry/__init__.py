"""Voronoi (Delaunay) neighbour pairs computed inside ``jit``.

Link insertion events need the set of Voronoi-neighbour pairs closer than ``d_max``
(paper, section "Computational model"), recomputed as particles move. This package finds
them with fixed-size arrays only, so it runs under ``jax.jit``/``jax.vmap``, costs O(N), and
never drops an answer silently: every result that could not be certified is flagged.

Pipeline (all shapes static):

1. **Cell list** (:class:`CellGrid`): particles are sorted by cell id into a
   ``(n_cells, capacity)`` table; each particle gathers the particles of its 3x3 cell block
   as *candidates* (``C = 9 * capacity``). Cell overflow and particles outside the grid are
   flagged. An O(N^2) brute-force candidate path exists for small N and tests.
2. **Sector witness list** (:func:`neighbor_list`): the plane around particle ``i`` is cut
   into ``sectors`` equal angular sectors and the ``per_sector`` nearest candidates of each
   sector are kept as *witnesses* (``K = sectors * per_sector`` per particle). For each
   sector the distance of the nearest candidate that was *not* kept is recorded (the
   *coverage*). Unlike a fixed-radius list, K does not grow when particles cluster, and a
   particle at the rim of a dense cluster still sees the few particles across a hole.
3. **Edge test** (:func:`delaunay_mask`): every witness ``j`` of ``i`` is tested as an edge
   against all other witnesses ``k``. Circles through ``i`` and ``j`` have centres
   ``c(t) = m + t * perp(j - i)``; witness ``k`` is inside circle(t) iff ``a_k < t b_k`` with
   (``i`` at the origin, ``v = j - i``, ``p = k - i``) ``a_k = p.(p - v)`` and
   ``b_k = 2 v x p``. The edge is a Voronoi edge iff
   ``t_lo = max_{b<0} a/b  <  t_hi = min_{b>0} a/b`` (strictly: four co-circular points share a
   Voronoi *vertex*, not an edge), with collinear points on the open segment blocking it.
4. **Certificates.** Witnesses are real particles, so "not an edge" is always final. "Edge"
   is reported only if (a) the smallest empty circle through ``i`` and ``j`` lies inside the
   region where *all* particles are known (witnesses, plus coverage per sector, plus the
   cell block), and (b) row ``i`` is *complete*: the "flower" of ``i`` (union of the
   circumcircles of its witness-Voronoi cell, which contains every point that could still be
   a Voronoi neighbour) holds no unseen particle closer than ``max_distance``.
5. **Second chance.** Up to ``fallback_capacity`` pairs (near-degenerate or uncertified)
   are re-tested against all candidates of both ends' cell blocks, and up to as many
   incomplete rows have their actual unseen candidates checked against the flower (the
   nearest few tested as edges). What still fails sets ``insufficient_witnesses`` (raise
   ``per_sector`` or the cell size); nothing is dropped silently.
6. **Reuse.** A :class:`NeighborList` stays usable after particles move: bounds are widened
   by the largest displacement (a skin), so the per-event call is :func:`delaunay_mask`
   alone, and the list is rebuilt only when flags rise.
7. **Exact completion** (:func:`voronoi_candidates`): what the certified test leaves open
   (``incomplete`` rows, ``ambiguous`` pairs) is settled exactly, rows among their cell
   block's candidates or, where the block cannot settle them, against all N particles, and
   open pairs against all N particles. Only an exceeded fallback capacity or float
   degeneracy can remain, and both are flagged. The simulation calls it per event;
   :func:`delaunay_pairs` uses it by default (:func:`certified_delaunay_pairs` is the
   certified test alone, with its flags).
8. **Kinetic triangulation** (``_kinetic``): the simulation's default. A Delaunay
   triangulation (Qhull through ``pure_callback``) is kept in the loop state and repaired
   by Lawson flips after each step, in O(N) per step, because between events particles
   move by a small fraction of d0. The certified search above stays as the
   ``SimConfig(geometry="certified")`` path and as the independent check in the tests.

Modules (imports run one way, top to bottom): ``_cells`` (cell grid and candidates),
``_witness`` (sector witness list, stale-list bounds), ``_predicates`` (the filtered edge
predicate and its floating-point guarantees), ``_mask`` (certified edge test),
``_complete`` (exact completion), ``_kinetic`` (the maintained triangulation; independent
of the others), ``_pairs`` (public compacted pair list, flag check).

Units: positions and distances in the simulation length unit ``d0`` (cell size).
"""

from ._cells import CellGrid as CellGrid
from ._cells import cell_grid as cell_grid
from ._complete import VoronoiCandidates as VoronoiCandidates
from ._complete import voronoi_candidates as voronoi_candidates
from ._kinetic import BUILD_FAILED as BUILD_FAILED
from ._kinetic import FRESH as FRESH
from ._kinetic import NEEDS_REBUILD as NEEDS_REBUILD
from ._kinetic import Triangulation as Triangulation
from ._kinetic import build_code as build_code
from ._kinetic import check_triangulation as check_triangulation
from ._kinetic import delaunay_triangulation as delaunay_triangulation
from ._kinetic import host_triangulation as host_triangulation
from ._kinetic import pending_triangulation as pending_triangulation
from ._kinetic import repair_or_request as repair_or_request
from ._kinetic import repair_triangulation as repair_triangulation
from ._kinetic import triangulation_edges as triangulation_edges
from ._mask import DelaunayMask as DelaunayMask
from ._mask import delaunay_mask as delaunay_mask
from ._pairs import DelaunayPairs as DelaunayPairs
from ._pairs import certified_delaunay_pairs as certified_delaunay_pairs
from ._pairs import delaunay_pairs as delaunay_pairs
from ._pairs import raise_on_overflow as raise_on_overflow
from ._witness import NeighborList as NeighborList
from ._witness import _known_region as _known_region
from ._witness import _stale_coverage as _stale_coverage
from ._witness import neighbor_list as neighbor_list
