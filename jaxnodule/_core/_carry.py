"""The loop's carried state and its outputs: counters, status bits, saved frames.

:class:`Status` carries a :class:`jaxnodule.RESULTS` bit set; :func:`check_status` is the
host-side check that turns it into :class:`jaxnodule.SimulationError` under ``throw=True``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._errors import RESULTS
from .._geometry import NeighborList, Triangulation
from ._config import SimConfig
from ._density import density_std
from ._factor import Factor
from ._state import State

# Status bits (Status.error); the same values as RESULTS, kept as names for the loop
ERR_LINK_CAPACITY = int(RESULTS.link_capacity)
ERR_GEOMETRY = int(RESULTS.geometry)
ERR_EQUILIBRIUM = int(RESULTS.equilibrium)
ERR_NONFINITE = int(RESULTS.nonfinite)


def error_bits(*, overflow, geometry, pairs, converged, finite) -> jax.Array:
    """One step's :class:`jaxnodule.RESULTS` bits from its checks (jittable).

    Args:
        overflow: an insertion found the link table full.
        geometry: the neighbour search could not hold the layer (a grid cell over its
            capacity, a particle outside the grid, a triangulation it could not repair).
        pairs: the soft-core pair list overflowed, or a solve moved particles farther
            than the list covers.
        converged: the equilibrium solve reached its tolerance.
        finite: positions, tensions and rest lengths are all finite.

    Returns:
        int32 bit set; every failing check sets its bit, whatever the others do.
    """
    return (
        jnp.where(overflow, ERR_LINK_CAPACITY, 0)
        | jnp.where(geometry | pairs, ERR_GEOMETRY, 0)
        | jnp.where(converged, 0, ERR_EQUILIBRIUM)
        | jnp.where(finite, 0, ERR_NONFINITE)
    ).astype(jnp.int32)


class Counters(NamedTuple):
    """Cumulative event counts (int32 scalars) and integrated rates.

    Attributes:
        removals, insertions: events applied, by kind.
        refreshes: steps cut short (Δt cap or frame time) without an event.
        solves: equilibrium solves; solver_evaluations: their gradient/HVP evaluations.
        geometry_uncertain: steps whose Voronoi pairs could not all be settled even by
            the exact fallback after a rebuild (more flagged rows than its capacity, or
            float co-circularity); an insertion candidate may be missing in that step.
            Reported as a warning by :func:`jaxnodule.simulate`.
        removal_rate_integral, insertion_rate_integral: ∫ R dt of each kind's total rate
            over the steps taken (in leap mode: Σ over windows and slots of the event
            probability 1 − exp(−R τ)); the event counts minus these are martingales
            with variance at most the integrals (used by the tests).
        log_path: log-probability of the sampled event history given the mechanics
            (exact mode: Σ log R_chosen − ∫ R_total dt; leap mode: Σ over windows and
            slots of log p or log(1 − p), p = 1 − exp(−R τ)). Its derivative with respect
            to the parameters is the score of the score-function gradient estimator
            (:func:`jaxnodule.internal.rates_and_gradients`); its value is not used by the loop.
    """

    removals: jax.Array
    insertions: jax.Array
    refreshes: jax.Array
    solves: jax.Array
    solver_evaluations: jax.Array
    geometry_uncertain: jax.Array
    removal_rate_integral: jax.Array
    insertion_rate_integral: jax.Array
    log_path: jax.Array


class Frames(NamedTuple):
    """Saved frames; leading axis F = number of frames, at t = k · save_every.

    Attributes:
        t: (F,) time, units of 1/B.
        r: (F, N, 2) positions, d0.
        phi: (F, N) angles.
        link_i, link_j: (F, M) link endpoints.
        active: (F, M) active link slots.
        tension: (F, M) Hooke force F∥ per slot, F0 (0 in free slots).
        S: (F,) coarse-grained density standard deviation.
        n_links: (F,) number of active links.
        removals, insertions, refreshes: (F,) cumulative event counts by kind.
        residual: (F,) equilibrium residual (max |force|, |torque|) of the saved state.
    """

    t: jax.Array
    r: jax.Array
    phi: jax.Array
    link_i: jax.Array
    link_j: jax.Array
    active: jax.Array
    tension: jax.Array
    S: jax.Array
    n_links: jax.Array
    removals: jax.Array
    insertions: jax.Array
    refreshes: jax.Array
    residual: jax.Array


class Status(NamedTuple):
    """Loop diagnostics: ``error`` is a :class:`jaxnodule.RESULTS` bit set; ``t_stop`` its time."""

    error: jax.Array
    t_stop: jax.Array
    residual: jax.Array


class Carry(NamedTuple):
    """The loop state: the model's :class:`State` plus what the loop keeps between steps.

    ``nbrs`` is the witness list (soft core, and the certified insertion geometry);
    ``tri`` the kinetic Delaunay triangulation (``SimConfig.geometry == "kinetic"`` with
    insertion on); ``factor`` the LU preconditioner (``NewtonCG(preconditioner="lu")``,
    :mod:`._factor`). Each is ``None`` where a scene does not need it.
    """

    state: State
    nbrs: NeighborList | None
    tri: Triangulation | None
    tension: jax.Array
    residual: jax.Array
    counters: Counters
    status: Status
    factor: Factor | None = None


def save_frame(frames: Frames, k, carry: Carry, config: SimConfig, save) -> Frames:
    st = carry.state
    c = carry.counters
    row = Frames(
        t=st.t,
        r=st.particles.r,
        phi=st.particles.phi,
        link_i=st.links.i,
        link_j=st.links.j,
        active=st.links.active,
        tension=carry.tension,
        S=density_std(st.particles.r, config.box, config.s_bin),
        n_links=jnp.sum(st.links.active, dtype=jnp.int32),
        removals=c.removals,
        insertions=c.insertions,
        refreshes=c.refreshes,
        residual=carry.residual,
    )
    return jax.tree_util.tree_map(
        lambda buf, v: buf.at[k].set(jnp.where(save, v, buf[k])), frames, row
    )


def empty_frames(n_frames: int, carry: Carry) -> Frames:
    st = carry.state
    n, m = st.particles.r.shape[0], st.links.i.shape[0]
    f = st.particles.r.dtype
    z = jnp.zeros
    return Frames(
        t=z((n_frames,), f),
        r=z((n_frames, n, 2), f),
        phi=z((n_frames, n), f),
        link_i=z((n_frames, m), jnp.int32),
        link_j=z((n_frames, m), jnp.int32),
        active=z((n_frames, m), bool),
        tension=z((n_frames, m), f),
        S=z((n_frames,), f),
        n_links=z((n_frames,), jnp.int32),
        removals=z((n_frames,), jnp.int32),
        insertions=z((n_frames,), jnp.int32),
        refreshes=z((n_frames,), jnp.int32),
        residual=z((n_frames,), f),
    )


def check_status(carry: Carry, *, throw: bool = True) -> RESULTS:
    """Host side: the run's :class:`jaxnodule.RESULTS`; raise if a flag stopped it.

    Args:
        carry: the loop state after :func:`run_frames` (unbatched).
        throw: raise :class:`jaxnodule.SimulationError` (naming each cause and its fix)
            on a nonzero status; ``False`` returns the code instead.
    """
    return RESULTS.error_if(
        carry.status.error,
        throw=throw,
        where=f"simulation stopped at t = {float(carry.status.t_stop):.4g} (time units of 1/B)",
    )
