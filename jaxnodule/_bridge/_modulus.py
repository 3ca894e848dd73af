"""The layer's elastic modulus Ẽ(ρ) as a virtual experiment: step strain, relax, virial.

The 1D continuum (``continuum``, docs/continuum.md) writes ∂σ/∂t = Ẽ ∂v/∂x. A plane-wave
perturbation of a 2D layer varies along x only, so its strain is uniaxial (ε_yy = 0) and
the modulus that enters is the constrained (P-wave) modulus C11 = σ_xx/ε_xx = λ + 2μ, with
σ the force per unit length across the layer (F0/d0). The 1D Ẽ of the continuum (a force,
F0: the tension of a strip) is C11 times the strip's width; per d0 of width the numbers
are the same.

Protocol of :func:`elastic_modulus`:

1. Every event and every adaptation is off (:data:`MODULUS_MECHANISMS`: no removal, no
   insertion, no rest-length adaptation, no noise, no anchor drift), so the layer is a
   fixed elastic network. The given state is first relaxed (ε = 0).
2. The uniaxial step strain ε_xx = ε, F = diag(1 + ε, 1) about the centre of the particles'
   bounding box, is imposed through the fixed boundary band: held particles are moved
   affinely (their angles kept, a pure strain has no rotation); free particles start from
   the affine positions (``affine_guess``) and relax with :func:`jaxnodule.equilibrate`.
3. **Substrate springs off by default.** k0 and g0 tie cells to the substrate, not to each
   other: in the continuum they are the drag α̃, not part of Ẽ. With them on and the
   anchors left in place, a displacement u costs a body force k0 ρ u per unit area, so the
   strain imposed at the band would be screened within sqrt(C11/(k0 ρ)) ≈ 1.6 d0 (defaults)
   and the interior would hardly deform. The alternative, ``mechanisms.substrate=True``,
   moves the anchors affinely with the strain: the substrate is then unloaded in the
   affine state but still resists non-affine relaxation and pushes the result towards the
   affine bound. It is supported for that comparison only.
4. The stress is the window average of the virial (:mod:`._virial`): Hooke forces, the
   bending shear forces (the position gradient of the bending energy, by ``jax.grad``), and
   the soft core when it is on. **Window**: the box [0, L]² (or the particles' bounding
   box) shrunk by the fixed band plus ``margin`` (default d_max). Every link is shorter
   than d_max in the initial layer, so no link with a held end reaches into the window:
   the held band enforces affine motion on its links, and excluding them keeps that
   constraint out of the measurement. The window moves with the strain (its image under
   F), so A is the current area.
5. Strains 0, +ε, −ε and +2ε: C = (σ(ε) − σ(−ε))/(2ε) (central: its error is O(ε²) and a
   residual stress of the reference cancels); the linearity error is the largest
   deviation of the one-sided estimates (σ(ε) − σ(0))/ε, (σ(0) − σ(−ε))/ε,
   (σ(2ε) − σ(0))/(2ε), in σ_xx and σ_yy, relative to |C11|. For a pre-stressed
   reference (soft-core overlaps, or a state from a simulation) C is the increment of
   the Cauchy stress (current window area) per strain, prestress terms included.
"""

from __future__ import annotations

import math
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._core import Mechanisms, NewtonCG, Pairs, Params, State, equilibrate, init_state, pack
from .._errors import SimulationError
from ._affine import AffineEstimate, Moduli, affine_moduli
from ._virial import window_stress

#: Every event and adaptation off; substrate off (see the module docstring); bending, the
#: soft core and the fixed band on.
MODULUS_MECHANISMS = Mechanisms(
    bending=True,
    substrate=False,
    anchor_drift=False,
    rest_length_adaptation=False,
    noise=False,
    removal=False,
    insertion=False,
    fixed_boundary=True,
    repulsion=True,
)

# Soft-core pairs are listed once, on the reference, out to d_core plus this margin (d0):
# a strain of 1e-3 moves particles by far less, and the list is checked after the solves.
_PAIR_MARGIN = 0.3


class ModulusResult(NamedTuple):
    """Outcome of :func:`elastic_modulus` (moduli in F0/d0, force per unit length).

    Attributes:
        modulus: C11 = σ_xx/ε_xx = λ + 2μ, the uniaxial-strain modulus (the continuum's Ẽ
            per d0 of width).
        c12: σ_yy/ε_xx = λ.
        lam: λ = C12.
        mu: μ = (C11 − C12)/2.
        hooke: :class:`Moduli` (C11, C12) of the Hooke springs alone.
        bending: :class:`Moduli` of the bending shear forces.
        repulsion: :class:`Moduli` of the soft core.
        linearity_error: largest relative deviation of the one-sided responses from the
            central one (see the module docstring); ~ε for a smooth response.
        asymmetry: |σ_xy − σ_yx| / |σ_xx| of the stress increment at +ε (the torque
            imbalance inside the window; small in equilibrium).
        affine: :class:`AffineEstimate` of the reference (upper bound for a disordered
            layer, exact for the triangular lattice).
        window: (x0, x1, y0, y1) of the reference window, d0.
        n_cells: particles inside the reference window.
        n_links: Σ_l w_l, links inside the window (fractional at its edges).
        strain: ε.
        residual: largest equilibrium residual of the four solves, F0 or F0·d0.
    """

    modulus: float
    c12: float
    lam: float
    mu: float
    hooke: Moduli
    bending: Moduli
    repulsion: Moduli
    linearity_error: float
    asymmetry: float
    affine: AffineEstimate
    window: tuple[float, float, float, float]
    n_cells: int
    n_links: float
    strain: float
    residual: float


@partial(jax.jit, static_argnames=("mechanisms", "solver"))
def _relax(particles, links, params, pairs, mechanisms, solver):
    return equilibrate(particles, links, params, mechanisms, neighbors=pairs, solver=solver)


@partial(jax.jit, static_argnames=("mechanisms",))
def _stress(particles, links, params, window, pairs, mechanisms):
    x = pack(particles.r, particles.phi)
    s = window_stress(x, links, params, window, mechanisms, pairs)
    return jnp.stack([s.hooke, s.bending, s.repulsion]), s.weight


def _pairs_np(r: np.ndarray, cutoff: float) -> set[tuple[int, int]]:
    """Pairs (i < j) closer than ``cutoff``: brute force in row blocks (NumPy only; scipy is
    not a core dependency, and this runs once per experiment)."""
    if cutoff <= 0:
        return set()
    n = r.shape[0]
    out: set[tuple[int, int]] = set()
    block = 512
    for a in range(0, n, block):
        d2 = np.sum((r[a : a + block, None, :] - r[None, :, :]) ** 2, axis=-1)
        ii, jj = np.nonzero(d2 < cutoff**2)
        ii = ii + a
        keep = ii < jj
        out.update(zip(ii[keep].tolist(), jj[keep].tolist(), strict=True))
    return out


def _soft_core_pairs(r: np.ndarray, params: Params, capacity: int) -> tuple[Pairs, set]:
    listed = sorted(_pairs_np(r, float(params.d_core) + _PAIR_MARGIN))
    if len(listed) > capacity:
        raise ValueError(
            f"{len(listed)} soft-core pairs closer than d_core + {_PAIR_MARGIN} exceed the "
            f"capacity {capacity}; pass pair_capacity >= {len(listed)}"
        )
    n = r.shape[0]
    ij = np.full((capacity, 2), n, np.int32)  # padding = N: skipped by the soft core
    if listed:
        ij[: len(listed)] = np.asarray(listed, np.int32)
    return Pairs(jnp.asarray(ij[:, 0]), jnp.asarray(ij[:, 1])), set(listed)


def strained_window(window, centre, stretch_x: float) -> tuple[float, float, float, float]:
    """The image of a window (x0, x1, y0, y1) under F = diag(stretch_x, 1) about ``centre``."""
    cx = float(centre[0])
    return (
        cx + (window[0] - cx) * stretch_x,
        cx + (window[1] - cx) * stretch_x,
        window[2],
        window[3],
    )


def default_window(r, params: Params, box=None, margin=None) -> tuple[float, float, float, float]:
    """Interior window: the box shrunk by the fixed band plus ``margin`` on every side.

    Args:
        r: (N, 2) positions, d0 (their bounding box stands in for the box when ``box`` is
            None).
        params: uses ``fixed_band`` and ``d_max`` (the default margin).
        box: side L of the square [0, L]², d0, or None.
        margin: extra inset beyond the band, d0; default d_max.

    Returns:
        (x0, x1, y0, y1), d0.
    """
    r = np.asarray(r, float)
    if box is None:
        x0, y0 = r.min(axis=0)
        x1, y1 = r.max(axis=0)
    else:
        x0 = y0 = 0.0
        x1 = y1 = float(box)
    inset = float(params.fixed_band) + (float(params.d_max) if margin is None else float(margin))
    win = (x0 + inset, x1 - inset, y0 + inset, y1 - inset)
    if win[1] <= win[0] or win[3] <= win[2]:
        raise ValueError(
            f"the interior window {win} is empty: the box is too small for the fixed band "
            f"{float(params.fixed_band)} plus margin {inset - float(params.fixed_band)}; "
            "use a larger box or a smaller margin"
        )
    return tuple(float(v) for v in win)


def elastic_modulus(
    state: State,
    params: Params = Params(),
    *,
    strain: float = 1e-3,
    box: float | None = None,
    window: tuple[float, float, float, float] | None = None,
    margin: float | None = None,
    mechanisms: Mechanisms = MODULUS_MECHANISMS,
    solver=NewtonCG(),
    affine_guess: bool = True,
    pair_capacity: int | None = None,
    linearity_tol: float = 1e-2,
    throw: bool = True,
) -> ModulusResult:
    """Measure C11 = λ + 2μ and C12 = λ of a layer by a uniaxial step strain.

    The protocol (mechanisms, how the strain is imposed, the window, the virial) is in the
    module docstring of :mod:`jaxnodule._bridge._modulus`. One compilation per shape
    (N, M): seeds, strains, parameters and windows reuse it.

    Args:
        state: the layer, e.g. from :func:`jaxnodule.init_state` (N particles, M slots);
            its fixed mask is the band that imposes the strain. It is relaxed first with
            ``mechanisms``: a state from a simulation, partly held by its anchors, then
            contracts once the substrate is off; pass ``substrate=True`` to keep it.
        params: physical parameters (k, g, and k_rep, d_core when the soft core is on).
        strain: ε_xx of the step, dimensionless.
        box: side L of the square [0, L]², d0, for the default window.
        window: (x0, x1, y0, y1) reference window, d0; default :func:`default_window`.
        margin: inset of the default window beyond the fixed band, d0 (default d_max).
        mechanisms: static switches; only ``bending``, ``substrate``, ``repulsion`` and
            ``fixed_boundary`` matter (no events run). With ``substrate`` on, the anchors
            move affinely with the strain.
        solver: equilibrium minimiser.
        affine_guess: start free particles at their affine positions (else at the
            reference: the solve must then carry the strain in from the band).
        pair_capacity: static number of soft-core pair slots (default 3N: a triangular
            lattice closer than d_core has about 3N pairs).
        linearity_tol: with ``throw``, a linearity error above this raises.
        throw: raise :class:`jaxnodule.SimulationError` when a solve does not converge or
            the response is not linear; with ``False`` the result reports both.

    Returns:
        :class:`ModulusResult`.

    Raises:
        ValueError: for ``fixed_boundary`` off without the substrate (nothing would impose
            the strain), a bad strain, an empty window, or too many soft-core pairs.
        SimulationError: see ``throw``.
    """
    if not mechanisms.fixed_boundary:
        raise ValueError("the strain is imposed through the fixed band: fixed_boundary=True")
    if not (0 < abs(strain) < 0.1):
        raise ValueError(f"strain={strain} must be small and non-zero (|strain| < 0.1)")
    n = state.n_particles
    links = state.links
    p0 = state.particles
    repulsion = bool(mechanisms.repulsion)
    pairs, listed = (None, set())
    if repulsion:
        cap = 3 * n if pair_capacity is None else int(pair_capacity)
        pairs, listed = _soft_core_pairs(np.asarray(p0.r), params, cap)
    ref, info = _relax(p0, links, params, pairs, mechanisms, solver)
    infos = [info]
    r_ref = np.asarray(ref.r)
    fixed = np.asarray(ref.fixed, bool)
    if window is None:
        window = default_window(r_ref, params, box, margin)
    window = tuple(float(v) for v in window)
    centre = 0.5 * (r_ref.min(axis=0) + r_ref.max(axis=0))

    def strained(eps):
        stretch = np.array([1.0 + eps, 1.0])
        r_aff = centre + (r_ref - centre) * stretch
        start = r_aff if affine_guess else np.where(fixed[:, None], r_aff, r_ref)
        r0 = ref.r0
        if mechanisms.substrate:
            r0 = jnp.asarray(centre + (np.asarray(ref.r0) - centre) * stretch, ref.r.dtype)
        p = ref._replace(r=jnp.asarray(start, ref.r.dtype), r0=r0)
        if eps != 0.0:
            p, info = _relax(p, links, params, pairs, mechanisms, solver)
            infos.append(info)
        w = strained_window(window, centre, stretch[0])
        s, weight = _stress(p, links, params, jnp.asarray(w, ref.r.dtype), pairs, mechanisms)
        if repulsion:
            _check_pairs(np.asarray(p.r), params, listed)
        return np.asarray(s), float(weight)

    s0, weight = strained(0.0)
    sp, _ = strained(strain)
    sm, _ = strained(-strain)
    s2, _ = strained(2 * strain)

    central = (sp - sm) / (2 * strain)  # (3 terms, 2, 2)
    tot = central.sum(axis=0)
    c11, c12 = float(tot[0, 0]), float(tot[1, 1])
    one_sided = [
        (sp - s0).sum(axis=0) / strain,
        (s0 - sm).sum(axis=0) / strain,
        (s2 - s0).sum(axis=0) / (2 * strain),
    ]
    lin = max(
        max(abs(o[0, 0] - c11), abs(o[1, 1] - c12)) / max(abs(c11), 1e-300) for o in one_sided
    )
    ds = (sp - s0).sum(axis=0)
    asym = float(abs(ds[0, 1] - ds[1, 0]) / max(abs(ds[0, 0]), 1e-300))
    residual = max(float(i.residual) for i in infos)
    converged = all(bool(i.converged) for i in infos)
    if throw and not converged:
        raise SimulationError(
            f"elastic_modulus: an equilibrium solve did not converge (residual {residual:.3g});"
            " raise solver.max_iter / cg_max_iter, or check for floppy (unlinked) particles"
        )
    if throw and lin > linearity_tol:
        raise SimulationError(
            f"elastic_modulus: response not linear (error {lin:.3g} > {linearity_tol}); "
            "use a smaller strain, or throw=False to inspect"
        )
    inside = (
        (r_ref[:, 0] >= window[0])
        & (r_ref[:, 0] <= window[1])
        & (r_ref[:, 1] >= window[2])
        & (r_ref[:, 1] <= window[3])
    )
    bending_on = bool(mechanisms.bending)
    return ModulusResult(
        modulus=c11,
        c12=c12,
        lam=c12,
        mu=0.5 * (c11 - c12),
        hooke=Moduli(float(central[0, 0, 0]), float(central[0, 1, 1])),
        bending=Moduli(float(central[1, 0, 0]), float(central[1, 1, 1])),
        repulsion=Moduli(float(central[2, 0, 0]), float(central[2, 1, 1])),
        linearity_error=float(lin),
        asymmetry=asym,
        affine=affine_moduli(r_ref, links, fixed, window, params, bending=bending_on),
        window=window,
        n_cells=int(np.sum(inside)),
        n_links=weight,
        strain=float(strain),
        residual=residual,
    )


def _check_pairs(r: np.ndarray, params: Params, listed: set) -> None:
    missing = _pairs_np(r, float(params.d_core)) - listed
    if missing:
        raise SimulationError(
            f"elastic_modulus: {len(missing)} overlapping soft-core pairs were not in the "
            "reference pair list (the strain moved particles too far); use a smaller strain"
        )


def layer_modulus(
    params: Params = Params(),
    *,
    n: int = 400,
    box: float | None = None,
    density: float | None = None,
    seed: int = 0,
    **kwargs,
) -> ModulusResult:
    """:func:`elastic_modulus` of the paper's random initial layer (:func:`jaxnodule.init_state`).

    Args:
        params: physical parameters (d_min, d_max and fixed_band shape the layer).
        n: number of cells N.
        box: side L of the square, d0; default from ``density``, else 20.
        density: cells per d0², sets L = (N/ρ)^(1/2); give ``box`` or ``density``.
        seed: placement seed.
        **kwargs: passed to :func:`elastic_modulus` (``strain``, ``margin``, ...).

    Returns:
        :class:`ModulusResult`.
    """
    if box is not None and density is not None:
        raise ValueError("give box= or density=, not both")
    if box is None:
        box = 20.0 if density is None else math.sqrt(n / float(density))
    state = init_state(seed=seed, n=n, box=float(box), params=params)
    return elastic_modulus(state, params, box=float(box), **kwargs)
