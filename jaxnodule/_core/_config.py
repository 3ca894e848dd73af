"""Static settings of a run (:class:`SimConfig`) and the frame count of a time span."""

from __future__ import annotations

import math
from typing import NamedTuple

from ._energy import Mechanisms
from ._minimise import NewtonCG


class SimConfig(NamedTuple):
    """Static settings of a run (hashable; changing them recompiles).

    Attributes:
        box: side length L, d0 (sets the cell grid and the S bins).
        mechanisms: switches; a switched-off mechanism is not traced at all.
        solver: equilibrium minimiser (its fields are static here).
        dt_cap: optional cap on the waiting time Δt (time units); ``None`` = no cap.
        save_every: frame interval, time units (default 1 = 10 min).
        cell_capacity: particles per grid cell of the neighbour search.
        per_sector: witnesses per angular sector of the neighbour search.
        s_bin: bin size of the density S, d0.
        grid_cell: cell size of the neighbour-search grid, d0; must be ≥ d_max
            (1.5 d_max lets the empty circles of edges along holes be certified).
        skin: the witness list is rebuilt when a particle moved more than this (d0)
            since it was built, or when the stale list cannot certify a row. A stale list
            is never wrong (its bounds are widened by the displacement), only more often
            uncertain, so the skin trades list rebuilds against re-tests.
        leap_tau: leap window τ, time units. 0 (default) is exact mode: one Gillespie
            event, then equilibrium. τ > 0 is leap mode: with rates frozen at the start of
            a window of length τ, every link is removed with probability
            −expm1(−R_l τ) and every insertion candidate inserted with −expm1(−R_p τ)
            (each at most once), then equilibrium is solved once. The event statistics
            over a window are exact for frozen rates; the error is that rates do not
            respond to events and tension changes inside the window (O(τ)). Measured in
            ``benchmarks/speed_accuracy.py``.
        pair_capacity: soft-core pair slots per particle. Pairs closer than
            d_core + 0.3 d0 are taken from the witness list before each solve (measured
            1.6 per particle in the nodules at 8 h); the list is rebuilt, and the solve
            continued, if a particle moved more than 0.15 d0 during it. Overflow stops
            the run with a flag.
        geometry: how the insertion candidates (Voronoi neighbours) are found each step.
            ``"kinetic"`` (default): a Delaunay triangulation kept in the loop state and
            repaired by Lawson edge flips after each step, rebuilt by Qhull when a
            triangle inverts or the hull turns reflex (:mod:`jaxnodule._geometry._kinetic`).
            ``"certified"``: the witness-list search with its exact completion, recomputed
            every step (:func:`jaxnodule.voronoi_candidates`); slower, kept as the
            independent check. Both give the same candidate set; their order differs, so
            a seed gives a different (equally distributed) trajectory in each.
        max_flips: flips per step before the kinetic repair gives up and rebuilds.
        rebuild: where the kinetic triangulation's Qhull rebuild runs (a few times per
            run: at the start, and when a triangle inverts). ``"callback"``: inside the
            compiled loop through ``jax.pure_callback``; works under ``vmap`` and
            ``grad``, but JAX never writes an executable with a host callback to its
            persistent compilation cache, so every process compiles the loop again.
            ``"host"``: the loop stops before the step, :func:`jaxnodule.simulate`
            rebuilds on the host and re-enters; the loop has no host callback and is
            cached. The trajectory is the same bit for bit. ``"auto"`` (default):
            ``"host"`` in :func:`jaxnodule.simulate`, ``"callback"`` in ensembles and
            wherever the loop is called directly.
        leap_substeps: leap mode only: the window's rest-length adaptation, noise and
            anchor drift are integrated in this many sub-steps of τ/K, each followed by
            an equilibrium solve on the window's geometry (the events are applied after
            the first). K = 1 (default) is one adaptation over τ, then the events, then
            one solve. K > 1 shrinks the splitting error between adaptation and
            mechanics at K solves per window; measured in ``benchmarks/speed_accuracy.py``.
    """

    box: float = 20.0
    mechanisms: Mechanisms = Mechanisms()
    solver: NewtonCG = NewtonCG()
    dt_cap: float | None = None
    save_every: float = 1.0
    cell_capacity: int = 48
    per_sector: int = 3
    s_bin: float = 2.0
    grid_cell: float = 3.0
    skin: float = 0.2
    leap_tau: float = 0.0
    pair_capacity: int = 4
    geometry: str = "kinetic"
    max_flips: int = 256
    rebuild: str = "auto"
    leap_substeps: int = 1


def n_frames_for(t_end: float, save_every: float) -> int:
    """Number of frames at 0, save_every, …, ≤ t_end (inclusive)."""
    return int(math.floor(t_end / save_every + 1e-9)) + 1
