"""The substrate drag α̃ as a virtual experiment: a displacement mode creeping on its anchors.

The continuum balances ∂σ/∂x = α̃ v. docs/continuum.md derives α̃ = F0 ρ/(α d0) from the
anchor rule (eq. alpha: dr⁰/dt = (α d0/F0) k0 (r − r⁰)) on the assumption that the
substrate spring is quasi-static: the cell sits where k0 (r − r⁰) balances the net force
from its neighbours, and the anchor, hence the cell, drifts at (α d0/F0) F_net. This
module tests that on the layer, and measures where it fails.

**The experiment** (:func:`drag_relaxation`). Every event and adaptation off; the
substrate and its anchor drift on (bending and the soft core as in the model). The
anchors of the free cells are displaced by a longitudinal mode
u⁰_x = A sin(m π (x − x_a)/(x_b − x_a)), zero at the inner edges x_a, x_b of the fixed band;
the cells relax onto them, and the model runs (:func:`jaxnodule.simulate`). The mode's
amplitude a(t), the projection of the anchors' displacement onto the sine over the
interior window, decays; its rate is s(q), q = m π/(x_b − x_a).

**What the particle model predicts.** With K(q) the layer's stiffness per cell for this
mode (K = Ẽ q²/ρ at small q, Ẽ = C11 the constrained modulus, measured by
:func:`elastic_modulus`), equilibrium gives u = k0 u⁰/(k0 + K) and the anchor rule
du⁰/dt = −γ K/(k0 + K) u⁰, γ = α k0 d0/F0:

    s(q) = γ K/(k0 + K) = (α d0/F0)(Ẽ q²/ρ) / (1 + Ẽ q²/(ρ k0)).

At small q this is the continuum's s = Ẽ q²/α̃ with **α̃ = F0 ρ/(α d0)**; the factor
1/(1 + Ẽ q²/(ρ k0)) is the failure of the quasi-static assumption: modes shorter than
2π (Ẽ/(ρ k0))^(1/2) (10 d0 at the defaults) relax at the anchor rate γ itself, faster
than the Maxwell fluid allows them. The event loop integrates the anchors exactly for
frozen cells over each step Δt and then re-solves equilibrium, so its rate is
s_Δt = −ln(1 − (1 − e^{−γΔt}) K/(k0 + K))/Δt, which tends to s as Δt → 0 (error ≈ γΔt/2
relative). Results report α̃_eff = Ẽ q²/s (what a continuum fit would see) and
α̃ = α̃_eff/(1 + Ẽ q²/(ρ k0)) (the quasi-static drag).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .._core import Mechanisms, NewtonCG, Params, SimConfig, State, simulate
from .._errors import SimulationError
from ._modulus import _relax, _soft_core_pairs
from ._relaxation import fit_exponential

#: Anchor drift on the elastic layer: substrate and drift on; no events, adaptation or
#: noise (the relaxation of σ is C̃'s experiment, not this one).
DRAG_MECHANISMS = Mechanisms(
    rest_length_adaptation=False, noise=False, removal=False, insertion=False
)

_PER_HOUR = 6.0


class DragResult(NamedTuple):
    """Outcome of :func:`drag_relaxation` for one mode (times in units of 1/B).

    Attributes:
        mode: m, half-wavelengths across the free region.
        q: wavenumber m π/(x_b − x_a), 1/d0.
        t: (T,) frame times.
        amplitude: (T,) projection of the anchors' x-displacement on the mode, d0.
        cell_amplitude: (T,) the same for the cells.
        rate: fitted decay rate s of ``amplitude``.
        misfit: relative RMS misfit of the exponential fit.
        density: cells per d0² of the free region.
        gamma: anchor rate γ = α k0 d0/F0.
    """

    mode: int
    q: float
    t: np.ndarray
    amplitude: np.ndarray
    cell_amplitude: np.ndarray
    rate: float
    misfit: float
    density: float
    gamma: float


def drag_predicted_rate(q, modulus, density, params: Params, dt: float | None = None) -> float:
    """s(q) = γ K/(k0 + K), K = Ẽ q²/ρ (module docstring); with ``dt`` the event loop's
    split-step rate −ln(1 − (1 − e^{−γΔt}) K/(k0 + K))/Δt."""
    gamma = float(params.alpha * params.k0 / params.F0)
    kq = float(modulus) * q * q / float(density)
    frac = kq / (float(params.k0) + kq)
    if dt is None:
        return gamma * frac
    step = -math.expm1(-gamma * dt)  # 1 − e^{−γΔt}
    return -math.log1p(-step * frac) / dt


def drag_relaxation(
    state: State,
    params: Params = Params(),
    *,
    box: float,
    modes=(1, 2, 3),
    amplitude: float = 0.02,
    decays: float = 2.0,
    frames: int = 24,
    dt_cap: float = 0.05,
    margin: float | None = None,
    symmetric: bool = False,
    throw: bool = True,
) -> list[DragResult]:
    """Measure the decay rate s(q) of longitudinal anchor-displacement modes.

    Protocol and prediction: module docstring of :mod:`jaxnodule._bridge._drag`.

    Args:
        state: the layer, e.g. :func:`jaxnodule.init_state` (anchors at the cells).
        params: physical parameters (α, k0 set the drag; k, g the stiffness).
        box: side L of the square [0, L]², d0.
        modes: the m to measure.
        amplitude: A, d0 (small: the response is linear).
        decays: run length in units of 1/s_pred(q) of each mode, with s_pred from the
            single-chain Ẽ = k d0 (only to size the run).
        frames: frames per run.
        dt_cap: largest step of the event loop (the split-step error is ≈ γ Δt/2).
        margin: inset of the projection window beyond the band in y, d0 (default d_max).
        symmetric: run +A and −A and take half the difference. Needed for a pre-stressed
            layer (e.g. the final state of :func:`steady_tension`): its anchors are reset
            to the cells, which the links' tensions then pull on, and the whole layer
            creeps; the difference cancels that background to O(A²). A stress-free layer
            has no background (one run suffices).
        throw: raise :class:`jaxnodule.SimulationError` if a solve fails.

    Returns:
        one :class:`DragResult` per mode.
    """
    if not 0 < amplitude < 0.2:
        raise ValueError(f"amplitude={amplitude} must be small and positive (< 0.2 d0)")
    n = state.n_particles
    cap = 3 * n
    mech = DRAG_MECHANISMS
    pairs = _soft_core_pairs(np.asarray(state.particles.r), params, cap)[0]
    ref, info = _relax(state.particles, state.links, params, pairs, mech, NewtonCG())
    if throw and not bool(info.converged):
        raise SimulationError("drag_relaxation: the reference did not relax; check the layer")
    # anchors at the relaxed cells: a stress-free reference carries no substrate load (a
    # pre-stressed one then creeps: see ``symmetric``)
    ref = ref._replace(r0=ref.r, phi0=ref.phi)
    r_ref = np.asarray(ref.r)
    fixed = np.asarray(ref.fixed, bool)
    free_x = r_ref[~fixed, 0]
    x_a, x_b = float(free_x.min()), float(free_x.max())
    band = float(params.fixed_band)
    x_a, x_b = min(x_a, band), max(x_b, box - band)
    m_y = float(params.d_max) if margin is None else float(margin)
    y0, y1 = band + m_y, box - band - m_y
    inside = (~fixed) & (r_ref[:, 1] >= y0) & (r_ref[:, 1] <= y1)
    density = float(np.sum(~fixed)) / ((x_b - x_a) * (box - 2 * band))
    gamma = float(params.alpha * params.k0 / params.F0)
    out = []
    for m in modes:
        q = m * math.pi / (x_b - x_a)
        shape = np.where(fixed, 0.0, np.sin(q * (r_ref[:, 0] - x_a)))
        s_guess = drag_predicted_rate(q, float(params.k), density, params)
        t_end = decays / s_guess
        save_every = t_end / frames
        config = SimConfig(
            box=float(box),
            mechanisms=mech,
            dt_cap=min(float(dt_cap), save_every),
            save_every=save_every,
        )
        norm = float(np.sum(shape[inside] ** 2))
        series = []
        for sign in (1.0, -1.0) if symmetric else (1.0,):
            u0 = np.zeros_like(r_ref)
            u0[:, 0] = sign * amplitude * shape
            r0 = jnp.asarray(r_ref + u0, ref.r.dtype)
            p = ref._replace(r=r0, r0=r0)
            p, info = _relax(p, state.links, params, pairs, mech, NewtonCG())
            if throw and not bool(info.converged):
                raise SimulationError(
                    f"drag_relaxation: the cells did not relax onto the mode m={m} anchors "
                    f"(residual {float(info.residual):.3g}); use a smaller amplitude"
                )
            start = state._replace(particles=p, t=jnp.zeros((), ref.r.dtype))
            amp, cell_amp, times = [], [], []

            def record(carry, shape=shape, norm=norm, amp=amp, cell_amp=cell_amp, times=times):
                pt = carry.state.particles
                du0 = np.asarray(pt.r0)[:, 0] - r_ref[:, 0]
                du = np.asarray(pt.r)[:, 0] - r_ref[:, 0]
                amp.append(float(np.sum(du0[inside] * shape[inside]) / norm))
                cell_amp.append(float(np.sum(du[inside] * shape[inside]) / norm))
                times.append(float(carry.state.t))

            simulate(
                params,
                start,
                t_end_h=t_end / _PER_HOUR,
                config=config,
                chunk_frames=1,
                on_chunk=lambda frames, carry, record=record: record(carry),
                throw=throw,
            )
            series.append((np.asarray(times), sign * np.asarray(amp), sign * np.asarray(cell_amp)))
        times = series[0][0]
        # ±A: a background creep of a pre-stressed reference cancels to O(A²)
        amp = np.mean([s_[1] for s_ in series], axis=0)
        cell_amp = np.mean([s_[2] for s_ in series], axis=0)
        t = np.asarray(times)
        a = np.asarray(amp)
        rate, _, _, misfit = fit_exponential(t, a, rate_bounds=(1e-4, 1e2))
        out.append(
            DragResult(
                mode=int(m),
                q=q,
                t=t,
                amplitude=a,
                cell_amplitude=np.asarray(cell_amp),
                rate=rate,
                misfit=misfit,
                density=density,
                gamma=gamma,
            )
        )
    return out
