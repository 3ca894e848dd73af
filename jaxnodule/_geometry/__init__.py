"""TODO docstring."""

from ._geometry import CellGrid as CellGrid
from ._geometry import DelaunayMask as DelaunayMask
from ._geometry import DelaunayPairs as DelaunayPairs
from ._geometry import NeighborList as NeighborList
from ._geometry import VoronoiCandidates as VoronoiCandidates
from ._geometry import _known_region as _known_region
from ._geometry import _stale_coverage as _stale_coverage
from ._geometry import cell_grid as cell_grid
from ._geometry import delaunay_mask as delaunay_mask
from ._geometry import delaunay_pairs as delaunay_pairs
from ._geometry import neighbor_list as neighbor_list
from ._geometry import raise_on_overflow as raise_on_overflow
from ._geometry import voronoi_candidates as voronoi_candidates
