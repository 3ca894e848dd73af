"""The stress relaxation rate C̃ as a virtual experiment: step strain, then adaptation.

The continuum writes ∂σ/∂t = Ẽ ∂v/∂x − C̃ (σ − σ*(ρ)) (docs/continuum.md). Held at a fixed
strain after a step (v = 0), its stress increment relaxes as a single exponential at rate
C̃, to σ*(ρ(ε)) − σ*(ρ0) = −ρ0 σ*'(ρ0) ε. docs/continuum.md estimates C̃ = C k d0/F* from a
single chain: the rest-length law dℓ/dt = C d0 (F − F*)/F* (eq. link_adjust) changes a
link's tension at −k dℓ/dt.

Protocol of :func:`stress_relaxation`:

1. The layer is relaxed with every event and adaptation off (as :func:`elastic_modulus`,
   substrate off: k0 and g0 are the continuum's drag, not part of its stress).
2. The uniaxial step strain ε_xx = ±ε is imposed through the fixed band and the free cells
   relax (the instantaneous elastic response, t = 0).
3. From there the model itself runs (:func:`jaxnodule.simulate`) with
   :data:`RELAXATION_MECHANISMS`: rest-length adaptation on; no removal, insertion, noise,
   anchor drift or substrate. The strain stays held by the band.
4. At every frame the stress is the window-averaged virial (:mod:`._virial`), rest lengths
   recovered from the saved tensions, ℓ = d − F∥/k. The relaxation modulus is the central
   difference G(t) = (σ_xx(+ε, t) − σ_xx(−ε, t))/(2ε): the unstrained layer's own evolution
   (every link's tension goes from ~0 to F*) cancels to O(ε²).
5. G(t) = G∞ + (G(0) − G∞) e^{−C̃ t} is fitted by least squares (C̃ by golden section on
   log C̃, the two amplitudes linear at each C̃).

What the closed form says (tested on the triangular lattice, where the layer stays affine
and every link relaxes alone): a link's tension F(t) = F* + (F(0) − F*) e^{−λt},
λ = C k d0/F*, so the Hooke part of G decays at λ exactly, and what it decays *to* is the
increment of the tension network's own stress: links at tension F* that the strain
lengthens and turns, (F*/A) Σ d c_x² c_y² for affine motion (√3 F*/(4a) on the lattice).
The bending part does not relax at all: the rule adapts rest lengths, not the links'
preferred directions. So with a fixed link topology the layer is a solid, G∞ > 0; in the
continuum's terms its σ*(ρ) *falls* with density at fixed topology (σ*'ρ0 = −G∞). The
fluidity and the σ*' > 0 that the instability needs must come from link turnover, which
this experiment switches off on purpose (docs/bridge.md).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._core import Links, NewtonCG, Params, SimConfig, State, pack, simulate
from .._errors import SimulationError
from ._modulus import (
    MODULUS_MECHANISMS,
    _relax,
    _soft_core_pairs,
    default_window,
    strained_window,
)
from ._virial import segment_fraction, window_stress

#: Step-strain relaxation: rest-length adaptation on, everything else as for the modulus
#: (no events, no noise, no anchor drift, substrate off, bending and soft core on).
RELAXATION_MECHANISMS = MODULUS_MECHANISMS._replace(rest_length_adaptation=True)

_PER_HOUR = 6.0  # model time units (1/B = 10 min) per hour


class RelaxationResult(NamedTuple):
    """Outcome of :func:`stress_relaxation` (moduli F0/d0, times in units of 1/B).

    Attributes:
        t: (T,) frame times after the step.
        modulus: (T,) relaxation modulus G(t) = Δσ_xx/Δε_xx (all forces).
        hooke: (T,) its Hooke part.
        bending: (T,) its bending part.
        repulsion: (T,) its soft-core part.
        reference: (T,) σ_xx of the unstrained layer (its tension network forming), F0/d0.
        rate: fitted C̃ (per unit time) of G = G∞ + (G0 − G∞) e^{−C̃ t}.
        g0: fitted G(0), F0/d0.
        g_inf: fitted G∞, F0/d0.
        misfit: RMS of the fit's residuals relative to |G0 − G∞| (0 for one exponential).
        predicted_rate: C k d0/F*, the single-chain estimate of docs/continuum.md.
        prestress_estimate: (F*/A) Σ_l w_l d_l c_x² c_y² over the reference window: G∞ of
            a tension network at F* deformed affinely, F0/d0.
        strain: ε.
        residual: largest equilibrium residual over the runs' frames.
    """

    t: np.ndarray
    modulus: np.ndarray
    hooke: np.ndarray
    bending: np.ndarray
    repulsion: np.ndarray
    reference: np.ndarray
    rate: float
    g0: float
    g_inf: float
    misfit: float
    predicted_rate: float
    prestress_estimate: float
    strain: float
    residual: float


def fit_exponential(t, y, rate_bounds=(1e-3, 1e2)) -> tuple[float, float, float, float]:
    """Least-squares fit y ≈ y∞ + (y0 − y∞) e^{−s t}.

    At fixed s the model is linear in (y∞, y0 − y∞); s is found by golden-section search
    on log s (the profile residual is smooth and, for data close to one exponential,
    unimodal). NumPy only.

    Args:
        t: (T,) times, T ≥ 3.
        y: (T,) values.
        rate_bounds: search interval for s.

    Returns:
        (s, y0, y∞, relative RMS misfit).
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    if t.shape != y.shape or t.size < 3:
        raise ValueError("fit_exponential needs matching t and y with at least 3 points")

    def solve(log_s):
        basis = np.stack([np.ones_like(t), np.exp(-math.exp(log_s) * t)], axis=1)
        coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
        return float(np.sum((basis @ coef - y) ** 2)), coef

    lo, hi = math.log(rate_bounds[0]), math.log(rate_bounds[1])
    # coarse scan first: golden section then refines inside the best bracket
    grid = np.linspace(lo, hi, 61)
    sse = [solve(g)[0] for g in grid]
    i = int(np.argmin(sse))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    phi = (math.sqrt(5.0) - 1.0) / 2.0
    c, d = b - phi * (b - a), a + phi * (b - a)
    fc, fd = solve(c)[0], solve(d)[0]
    for _ in range(80):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - phi * (b - a)
            fc = solve(c)[0]
        else:
            a, c, fc = c, d, fd
            d = a + phi * (b - a)
            fd = solve(d)[0]
    log_s = 0.5 * (a + b)
    sse, (y_inf, amp) = solve(log_s)
    misfit = math.sqrt(sse / t.size) / max(abs(amp), 1e-300)
    return math.exp(log_s), float(y_inf + amp), float(y_inf), misfit


@jax.jit
def _frame_stress(r, phi, tension, links: Links, params: Params, window, pairs):
    """(3,) σ_xx of the Hooke, bending and soft-core terms of one saved frame.

    Frames save tensions, not rest lengths: ℓ = d − F∥/k recovers them (no events run, so
    the link table is otherwise the start's).
    """
    d = jnp.linalg.norm(r[links.j] - r[links.i], axis=-1)
    ell = jnp.where(links.active, d - tension / params.k, links.ell)
    mech = RELAXATION_MECHANISMS._replace(repulsion=pairs is not None)
    s = window_stress(pack(r, phi), links._replace(ell=ell), params, window, mech, pairs)
    return jnp.stack([s.hooke[0, 0], s.bending[0, 0], s.repulsion[0, 0]])


def stress_relaxation(
    state: State,
    params: Params = Params(),
    *,
    strain: float = 1e-3,
    t_end: float = 8.0,
    t_pre: float = 24.0,
    save_every: float = 0.25,
    dt_cap: float = 0.25,
    box: float | None = None,
    window: tuple[float, float, float, float] | None = None,
    margin: float | None = None,
    repulsion: bool = True,
    pair_capacity: int | None = None,
    throw: bool = True,
) -> RelaxationResult:
    """Measure the stress relaxation rate C̃ by a step strain with rest-length adaptation.

    Protocol and interpretation: module docstring of :mod:`jaxnodule._bridge._relaxation`.
    One compilation of the event loop per shape (N, M) and frame count.

    Args:
        state: the layer (N particles, M slots), e.g. from :func:`jaxnodule.init_state`;
            its fixed mask is the band that holds the strain.
        params: physical parameters (C, k, F* set the expected rate; g and the soft core
            enter the response).
        strain: ε_xx of the step.
        t_end: time after the step, units of 1/B (default 8 ≈ 6.7/λ at the defaults).
        t_pre: time the unstrained layer adapts before the step, units of 1/B (default
            24 = 20/λ at the defaults): the step is then a perturbation of links at
            tension ~F*, where the rule is smooth (see the code comment).
        save_every: frame interval, units of 1/B.
        dt_cap: largest step of the event loop, units of 1/B. With no events this is the
            splitting step between adaptation (exact for frozen geometry) and equilibrium;
            its effect on the rate is measured in ``benchmarks/bridge_relaxation.py``.
        box: side L of the square [0, L]², d0 (default window and the loop's grid; default
            the particles' bounding box).
        window: (x0, x1, y0, y1) reference window, d0; default :func:`default_window`.
        margin: inset of the default window beyond the fixed band, d0.
        repulsion: soft core on (the model's default); the pair list of each frame's
            stress is rebuilt from its positions.
        pair_capacity: soft-core pair slots of the stress (default 3N).
        throw: raise :class:`jaxnodule.SimulationError` when a solve does not converge.

    Returns:
        :class:`RelaxationResult`.

    Raises:
        ValueError: a bad strain, duration or frame interval.
        SimulationError: see ``throw``.
    """
    if not (0 < abs(strain) < 0.1):
        raise ValueError(f"strain={strain} must be small and non-zero (|strain| < 0.1)")
    if not (t_end > 0 and 0 < save_every <= t_end):
        raise ValueError(
            f"t_end={t_end} and save_every={save_every} must satisfy 0 < save_every <= t_end"
        )
    mech_static = MODULUS_MECHANISMS._replace(repulsion=repulsion)
    mech_run = RELAXATION_MECHANISMS._replace(repulsion=repulsion)
    n = state.n_particles
    links = state.links
    cap = 3 * n if pair_capacity is None else int(pair_capacity)
    r_start = np.asarray(state.particles.r)
    pairs0 = _soft_core_pairs(r_start, params, cap)[0] if repulsion else None
    ref, info = _relax(state.particles, links, params, pairs0, mech_static, NewtonCG())
    _check(info, throw, "the reference")
    r_ref = np.asarray(ref.r)
    lo, hi = r_ref.min(axis=0), r_ref.max(axis=0)
    if box is None:
        box_run = float(max(hi - lo)) + 1.0
    else:
        box_run = float(box)
    if window is None:
        window = default_window(r_ref, params, box, margin)
    window = tuple(float(v) for v in window)
    centre = 0.5 * (lo + hi)
    config = SimConfig(
        box=box_run,
        mechanisms=mech_run,
        dt_cap=float(dt_cap),
        save_every=float(save_every),
        grid_cell=max(3.0, 1.5 * float(params.d_max)),
    )
    residual = 0.0
    if t_pre > 0:
        # the tension network first forms at fixed strain: the rule acts on the tensile
        # part F^t = k max(d - l, 0), which has a kink at F = 0, so a step about the
        # tensionless reference would not be a linear perturbation (compressed links
        # shrink at C d0 whatever their force); about F ~ F* it is
        pre = state._replace(particles=ref, links=links, t=jnp.zeros((), ref.r.dtype))
        traj = simulate(params, pre, t_end_h=t_pre / _PER_HOUR, config=config, throw=throw)
        residual = float(np.max(traj.frames.residual))
        ref = traj.final.state.particles
        links = traj.final.state.links
        r_ref = np.asarray(ref.r)
    runs = {}
    for eps in (strain, -strain, 0.0):
        stretch = np.array([1.0 + eps, 1.0])
        r_aff = centre + (r_ref - centre) * stretch
        p = ref._replace(r=jnp.asarray(r_aff, ref.r.dtype))
        if eps != 0.0:
            pr = _soft_core_pairs(r_aff, params, cap)[0] if repulsion else None
            p, info = _relax(p, links, params, pr, mech_static, NewtonCG())
            _check(info, throw, f"the strained layer (eps={eps:g})")
        start = state._replace(particles=p, links=links, t=jnp.zeros((), ref.r.dtype))
        traj = simulate(params, start, t_end_h=t_end / _PER_HOUR, config=config, throw=throw)
        fr = traj.frames
        residual = max(residual, float(np.max(fr.residual)))
        w = jnp.asarray(strained_window(window, centre, stretch[0]), ref.r.dtype)
        parts = []
        for f in range(fr.t.shape[0]):
            # one frame at a time: the soft-core pair list is the frame's own
            pr = _soft_core_pairs(fr.r[f], params, cap)[0] if repulsion else None
            parts.append(
                np.asarray(_frame_stress(fr.r[f], fr.phi[f], fr.tension[f], links, params, w, pr))
            )
        runs[eps] = (np.asarray(fr.t), np.stack(parts))
    t = runs[strain][0]
    dsig = (runs[strain][1] - runs[-strain][1]) / (2 * strain)  # (T, 3)
    g = dsig.sum(axis=1)
    rate, g0, g_inf, misfit = fit_exponential(t, g)
    return RelaxationResult(
        t=t,
        modulus=g,
        hooke=dsig[:, 0],
        bending=dsig[:, 1],
        repulsion=dsig[:, 2],
        reference=runs[0.0][1].sum(axis=1),
        rate=rate,
        g0=g0,
        g_inf=g_inf,
        misfit=misfit,
        predicted_rate=float(params.C * params.k / params.F_star),
        prestress_estimate=_prestress_estimate(r_ref, links, window, params),
        strain=float(strain),
        residual=residual,
    )


def _check(info, throw, what):
    if throw and not bool(info.converged):
        raise SimulationError(
            f"stress_relaxation: the equilibrium solve of {what} did not converge "
            f"(residual {float(info.residual):.3g}); check for floppy (unlinked) particles"
        )


def _prestress_estimate(r, links: Links, window, params: Params) -> float:
    """(F*/A) Σ_l w_l d_l c_x² c_y²: G∞ of a tension network at F* under affine strain.

    A link at fixed tension F* contributes F* d c_x² to A σ_xx; under ε_xx its length gains
    d c_x² ε, c_x² gains 2 c_x² c_y² ε and the area ε A, net d c_x² c_y² ε.
    """
    i = np.asarray(links.i)
    j = np.asarray(links.j)
    act = np.asarray(links.active, bool)
    ri, rj = r[i[act]], r[j[act]]
    w = np.asarray(segment_fraction(jnp.asarray(ri), jnp.asarray(rj), jnp.asarray(window)))
    sep = rj - ri
    d = np.linalg.norm(sep, axis=1)
    cx2, cy2 = (sep[:, 0] / d) ** 2, (sep[:, 1] / d) ** 2
    area = (window[1] - window[0]) * (window[3] - window[2])
    return float(params.F_star * np.sum(w * d * cx2 * cy2) / area)
