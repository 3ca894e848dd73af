"""The steady tension σ*(ρ) of a remodelling layer, as a virtual experiment.

The continuum's stress relaxes to σ*(ρ), and the instability needs σ*'(ρ0) > 0
(docs/continuum.md: a = C̃ σ*' ρ0/α̃). The docs assume σ*(ρ) = F* ρ d0 (the number of
load-bearing links per cross-section ∝ ρ), so σ*'ρ0 = F*. :func:`steady_tension` measures
it instead: the whole rule set runs (Bell-rule removal, insertion between Voronoi
neighbours, rest-length adaptation and noise, substrate, bending, soft core) **except the
anchor drift**. With the anchors fixed the layer cannot flow, its density stays the one it
was made with, and no pattern grows; links turn over and adapt until their statistics
are steady. The stress is the window-averaged virial of the links and the soft core
(:mod:`._virial`; the substrate is the continuum's drag, an external force, not part of
σ), read from the full state after every frame, so newly inserted links carry their own
preferred directions.

Why this must differ from the fixed-topology tension network of
:func:`stress_relaxation`: there, σ*(ρ) *falls* with density (a stretched network at
fixed tension gets stiffer, σ*'ρ0 = −G∞ < 0). Here the number of links per area follows
the balance of insertion B(1 − d/d_max) on Voronoi pairs closer than d_max, whose
distances shrink as ρ^(-1/2), against removal A e^{F/F0}: a denser layer keeps more links.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._core import (
    Mechanisms,
    Params,
    SimConfig,
    State,
    init_state,
    link_tension,
    pack,
    simulate,
)
from ._modulus import _soft_core_pairs, default_window
from ._virial import segment_fraction, window_stress

#: The model with its anchors fixed: every rule but the drift (no flow, no pattern).
STEADY_MECHANISMS = Mechanisms(anchor_drift=False)

_PER_HOUR = 6.0  # model time units (1/B = 10 min) per hour


class SteadyTensionResult(NamedTuple):
    """Outcome of :func:`steady_tension` (stresses F0/d0, times in units of 1/B).

    Attributes:
        t: (T,) frame times.
        stress: (T,) isotropic stress (σ_xx + σ_yy)/2 of links and soft core.
        hooke: (T,) its Hooke part.
        bending: (T,) its bending part.
        repulsion: (T,) its soft-core part.
        links_per_area: (T,) Σ_l w_l / A over the window, d0⁻².
        mean_tension: (T,) mean F∥ of the window's links (weighted by w_l), F0.
        sigma: mean of ``stress`` over frames with t ≥ t_burn.
        tension_net: mean over the same frames of (1/2A) Σ w_l F* d_l, the stress the same
            links would carry at exactly F* (the tension-network estimate).
        density: cells per d0² of the layer.
        window: (x0, x1, y0, y1), d0.
        removals: removal events over the run.
        insertions: insertion events over the run.
        removals_after_burn: removal events between the first averaged frame and the end.
        insertions_after_burn: insertion events over the same span (in a steady state
            equal to the removals within their Poisson error).
        final: the :class:`jaxnodule.State` at the end (the remodelled layer, e.g. for
            :func:`stress_relaxation` or :func:`drag_relaxation` on it).
    """

    t: np.ndarray
    stress: np.ndarray
    hooke: np.ndarray
    bending: np.ndarray
    repulsion: np.ndarray
    links_per_area: np.ndarray
    mean_tension: np.ndarray
    sigma: float
    tension_net: float
    density: float
    window: tuple[float, float, float, float]
    removals: int
    insertions: int
    removals_after_burn: int
    insertions_after_burn: int
    final: State


@jax.jit
def _state_stress(r, phi, links, params, window, pairs):
    s = window_stress(pack(r, phi), links, params, window, STEADY_MECHANISMS, pairs)
    iso = lambda m: 0.5 * (m[0, 0] + m[1, 1])  # noqa: E731
    d = jnp.linalg.norm(r[links.j] - r[links.i], axis=-1)
    w = jnp.where(links.active, segment_fraction(r[links.i], r[links.j], window), 0.0)
    f = link_tension(pack(r, phi), links, params.k)
    net = 0.5 * jnp.sum(w * params.F_star * d) / s.area
    mean_f = jnp.sum(w * f) / jnp.maximum(jnp.sum(w), 1e-300)
    return jnp.stack(
        [iso(s.hooke), iso(s.bending), iso(s.repulsion), s.weight / s.area, mean_f, net]
    )


def steady_tension(
    params: Params = Params(),
    *,
    n: int = 400,
    density: float = 1.0,
    seed: int = 0,
    t_end: float = 48.0,
    t_burn: float = 18.0,
    save_every: float = 1.0,
    leap_tau: float = 0.0,
    margin: float | None = None,
    pair_capacity: int | None = None,
) -> SteadyTensionResult:
    """Measure the steady isotropic stress σ*(ρ) of the remodelling layer (anchors fixed).

    Protocol and why: module docstring of :mod:`jaxnodule._bridge._steady`.

    Args:
        params: physical parameters (``alpha``/``beta`` are unused: the drift is off).
        n: cells N; L = (N/ρ)^(1/2).
        density: ρ, cells per d0².
        seed: seed of the layer and of the run.
        t_end: length of the run, units of 1/B (default 48 = 8 h).
        t_burn: frames before this time are not averaged, units of 1/B (default 18 = 3 h:
            turnover and adaptation relax within ~1/(λ) and ~1/(A e^{F*/F0} + B) ≈ 2).
        save_every: frame interval, units of 1/B.
        leap_tau: 0 (default) runs exact mode; > 0 leap mode with that window.
        margin: window inset beyond the fixed band, d0 (default d_max).
        pair_capacity: soft-core pair slots of the stress (default 3N).

    Returns:
        :class:`SteadyTensionResult`.
    """
    if not (density > 0 and t_end > t_burn >= 0):
        raise ValueError(
            f"density={density}, t_end={t_end}, t_burn={t_burn}: need density > 0 and "
            "t_end > t_burn >= 0"
        )
    box = math.sqrt(n / float(density))
    state = init_state(seed=seed, n=n, box=box, params=params)
    window = default_window(np.asarray(state.particles.r), params, box, margin)
    w = jnp.asarray(window, state.particles.r.dtype)
    cap = 3 * n if pair_capacity is None else int(pair_capacity)
    rows, times_seen = [], []

    def record(carry):
        st = carry.state
        r = np.asarray(st.particles.r)
        pairs = _soft_core_pairs(r, params, cap)[0]
        rows.append(
            np.asarray(_state_stress(st.particles.r, st.particles.phi, st.links, params, w, pairs))
        )
        times_seen.append(float(st.t))

    config = SimConfig(
        box=box, mechanisms=STEADY_MECHANISMS, save_every=float(save_every), leap_tau=leap_tau
    )
    traj = simulate(
        params,
        state,
        seed=seed,
        t_end_h=t_end / _PER_HOUR,
        config=config,
        chunk_frames=1,
        on_chunk=lambda frames, carry: record(carry),
    )
    # one chunk per frame: each callback sees the state at its frame's time (a frame is
    # saved before any further step), so rows[f] belongs to frames.t[f]
    rows = np.asarray(rows)
    times = np.asarray(traj.frames.t)
    if rows.shape[0] != times.size or not np.allclose(times, np.asarray(times_seen)):
        raise RuntimeError("steady_tension: frames and recorded states are out of step")
    keep = times >= t_burn
    fr = traj.frames
    first = int(np.argmax(keep))
    stress = rows[:, 0] + rows[:, 1] + rows[:, 2]
    return SteadyTensionResult(
        t=times,
        stress=stress,
        hooke=rows[:, 0],
        bending=rows[:, 1],
        repulsion=rows[:, 2],
        links_per_area=rows[:, 3],
        mean_tension=rows[:, 4],
        sigma=float(stress[keep].mean()),
        tension_net=float(rows[keep, 5].mean()),
        density=float(density),
        window=window,
        removals=int(traj.final.counters.removals),
        insertions=int(traj.final.counters.insertions),
        removals_after_burn=int(fr.removals[-1] - fr.removals[first]),
        insertions_after_burn=int(fr.insertions[-1] - fr.insertions[first]),
        final=traj.final.state,
    )
