"""Closed forms for the layer's elastic constants: the triangular lattice and the affine bound.

Both are linear elasticity of a stress-free network (every link at its rest length, every
preferred direction t along its link), in 2D, per unit area: moduli in F0/d0 (force per
unit length; the 1D continuum's Ẽ, a force, is this times the width d0 of its strip).

**Affine deformation.** Under a small uniform strain ε (symmetric, no rotation) a link of
length ℓ and direction u = (c_x, c_y) stretches by δℓ = ℓ u·εu and turns by
δθ = u⊥·εu, u⊥ = (−c_y, c_x). To second order the paper's energy per link is

    e = k δℓ²/2 + g [(1 − cos(δθ − φ_i)) + (1 − cos(δθ − φ_j))]
      ≈ k δℓ²/2 + (g/2) [(δθ − φ_i)² + (δθ − φ_j)²],

the Hooke term (eq. Hook) and the bending term whose φ-derivative is the torque of eq.
(Mbend); φ_i is the particle's rotation. For uniaxial strain ε_xx = ε (ε_yy = 0, the
constrained response the 1D continuum sees) δℓ = ℓ c_x² ε and δθ = −c_x c_y ε, and the
stress (virial, or ∂w/∂ε: the same at a torque-balanced φ) gives

    C11 = σ_xx/ε = (1/A) Σ_l [k ℓ² c_x⁴ + g (2δ̂ − φ̂_i − φ̂_j) δ̂],  δ̂ = −c_x c_y,
    C12 = σ_yy/ε = (1/A) Σ_l [k ℓ² c_x² c_y² − g (2δ̂ − φ̂_i − φ̂_j) δ̂],

with φ̂ = φ/ε from each free particle's torque balance Σ_l g (δ̂_l − φ̂_i) = 0: the particle
turns by the mean turn of its links (held particles do not turn). Non-affine relaxation of
the positions can only lower the energy, so on a disordered layer these are upper bounds
(up to the window's edge strip).

**Triangular lattice** (spacing a, the six nearest neighbours linked): every particle is a
centre of inversion, so the affine displacement is an exact equilibrium; under uniaxial
strain along a lattice direction the mirror symmetries keep φ = 0. Per particle there are
three links (angles 0, 60°, 120°) in an area √3 a²/2:

* Hooke: Σ c_x⁴ = 1 + 1/16 + 1/16 = 9/8 and Σ c_x² c_y² = 0 + 3/16 + 3/16 = 3/8, so
  C11 = (2/√3)(9/8) k = 3√3 k/4 and C12 = (2/√3)(3/8) k = √3 k/4: λ = μ = √3 k/4 (Cauchy
  relation of central forces), independent of a.
* Bending: δ̂ = 0, −√3/4, +√3/4, so Σ 2δ̂² = 3/4 and C11 = (2/√3)(3/4) g/a² = √3 g/(2a²),
  C12 = −√3 g/(2a²): bending adds μ_b = √3 g/(2a²) to the shear modulus and nothing to
  the bulk modulus (the same follows for any strain: w_b = (√3 g/(2a²)) |ε_dev|², so the
  lattice stays isotropic).

At density ρ = 2/(√3 a²): C11 = λ + 2μ = 3√3 k/4 + 3 g ρ/4 and C12 = λ = √3 k/4 − 3 g ρ/4.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .._core import Params


class Moduli(NamedTuple):
    """Uniaxial-strain moduli, F0/d0.

    Attributes:
        c11: σ_xx/ε_xx = λ + 2μ.
        c12: σ_yy/ε_xx = λ.
    """

    c11: float
    c12: float


def triangular_lattice_moduli(params: Params = Params(), density: float = 1.0, *, bending=True):
    """Closed-form C11 = λ + 2μ and C12 = λ of the stress-free triangular lattice.

    Args:
        params: uses k (F0/d0) and g (F0·d0).
        density: particles per d0²; the lattice spacing is a = (2/(√3 ρ))^(1/2) d0.
        bending: include the bending term (eq. Mbend).

    Returns:
        :class:`Moduli` in F0/d0: (3√3 k/4 + 3 g ρ/4, √3 k/4 − 3 g ρ/4), without the g
        terms when ``bending`` is off. See the module docstring for the derivation.
    """
    k = float(params.k)
    gb = 0.75 * float(params.g) * float(density) if bending else 0.0
    return Moduli(3 * math.sqrt(3) / 4 * k + gb, math.sqrt(3) / 4 * k - gb)


def segment_fraction_np(p: np.ndarray, q: np.ndarray, window) -> np.ndarray:
    """NumPy twin of :func:`jaxnodule._bridge._virial.segment_fraction`; (M,) in [0, 1]."""
    d = q - p
    lo = np.array([window[0], window[2]])
    hi = np.array([window[1], window[3]])
    par = np.abs(d) < 1e-300
    d_safe = np.where(par, 1.0, d)
    t1 = (lo - p) / d_safe
    t2 = (hi - p) / d_safe
    inside = (p >= lo) & (p <= hi)
    s_in = np.where(par, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
    s_out = np.where(par, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
    a = np.maximum(s_in.max(axis=1), 0.0)
    b = np.minimum(s_out.min(axis=1), 1.0)
    return np.maximum(b - a, 0.0)


class AffineEstimate(NamedTuple):
    """Affine (upper-bound) moduli and the link statistics of the window.

    Attributes:
        hooke: :class:`Moduli` of the springs alone, F0/d0.
        bending: :class:`Moduli` of the bending term with rotations relaxed, F0/d0.
        link_density: n_l = Σ_l w_l / A, links per d0².
        chain_factor: n_l ⟨ℓ²⟩ = Σ_l w_l ℓ_l² / A (dimensionless); 2√3 for the triangular
            lattice at any spacing. The isotropic affine spring modulus is
            (3/8) k n_l ⟨ℓ²⟩ (⟨c_x⁴⟩ = 3/8 over uniform directions).
    """

    hooke: Moduli
    bending: Moduli
    link_density: float
    chain_factor: float

    @property
    def total(self) -> Moduli:
        return Moduli(self.hooke.c11 + self.bending.c11, self.hooke.c12 + self.bending.c12)


def affine_moduli(r, links, fixed, window, params: Params, *, bending: bool = True):
    """Affine moduli of a stress-free layer over a window (formulas in the module docstring).

    Args:
        r: (N, 2) reference positions, d0.
        links: link slots (only ``i``, ``j``, ``active`` are read: the reference is taken
            stress-free, every link at rest and t along it, as :func:`jaxnodule.init_state`
            makes it).
        fixed: (N,) bool, held particles (they do not rotate).
        window: (x0, x1, y0, y1), d0.
        params: uses k and g.
        bending: include the bending term.

    Returns:
        :class:`AffineEstimate`.
    """
    r = np.asarray(r, float)
    act = np.asarray(links.active, bool)
    i = np.asarray(links.i)[act]
    j = np.asarray(links.j)[act]
    fixed = np.asarray(fixed, bool)
    d = r[j] - r[i]
    ell2 = np.sum(d**2, axis=1)
    c = d / np.sqrt(ell2)[:, None]
    w = segment_fraction_np(r[i], r[j], window)
    area = (window[1] - window[0]) * (window[3] - window[2])
    k, g = float(params.k), float(params.g)
    h11 = k * np.sum(w * ell2 * c[:, 0] ** 4) / area
    h12 = k * np.sum(w * ell2 * c[:, 0] ** 2 * c[:, 1] ** 2) / area
    b11 = 0.0
    if bending and g != 0.0:
        n = r.shape[0]
        turn = -c[:, 0] * c[:, 1]  # link rotation per unit ε_xx, rad
        count = np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
        total = np.bincount(i, turn, minlength=n) + np.bincount(j, turn, minlength=n)
        # torque balance of the linearised eq. (Mbend): a free particle turns by the mean
        # turn of its links (all ends have the same stiffness g); held ones do not turn
        phi = np.where(fixed | (count == 0), 0.0, total / np.maximum(count, 1))
        b11 = g * np.sum(w * (2 * turn - phi[i] - phi[j]) * turn) / area
    return AffineEstimate(
        hooke=Moduli(float(h11), float(h12)),
        bending=Moduli(float(b11), float(-b11)),
        link_density=float(np.sum(w) / area),
        chain_factor=float(np.sum(w * ell2) / area),
    )
