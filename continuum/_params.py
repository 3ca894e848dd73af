"""Parameters of the 1D self-tensioned Maxwell fluid (paper, "Linear stability analysis").

The model (paper eqs. for σ, v and ρ; symbols with a tilde are macroscopic):

    ∂σ/∂t = Ẽ ∂v/∂x − C̃ (σ − σ*(ρ))
    ∂σ/∂x = α̃ v
    ∂ρ/∂t + ∂(vρ)/∂x = D_ρ ∂²ρ/∂x²       (D_ρ = 0 in the paper; optional here)

Optional substrate spring in series (``k0``; the paper's drag is its quasi-static
limit k0 → ∞): each cell sits at an offset f/k0 from an anchor that drifts at the
quasi-static velocity, f = (∂σ/∂x)/ρ0 the net force per cell, so

    v = ∂σ/∂x / α̃ + (1/(k0 ρ0)) ∂²σ/∂x∂t,   i.e.
    (1 − ℓ² ∂²/∂x²) v = ∂σ/∂x / α̃ − (C̃/(k0 ρ0)) ∂(σ − σ*(ρ))/∂x,   ℓ² = Ẽ/(k0 ρ0).

Units: 1D stress σ is a force (tension carried through a cross-section); ρ is cells per
length; Ẽ is a force; C̃ a rate; α̃ a friction per length (force·time/length²); D_ρ a
diffusivity (length²/time). The default values are the particle-model bridge of
``docs/continuum.md`` in units d0 = 10 µm, F0, 1/B = 10 min:
Ẽ = k d0 = 10, C̃ = C k d0 / F* = 5/6, α̃ = F0 ρ0/(α d0) = 10, ρ0 = 1, F* = 2.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._misc import is_concrete

__all__ = ["MaxwellParams", "LinearStress", "SaturatingStress", "PARAM_NAMES", "COEFFICIENTS"]


@dataclasses.dataclass(frozen=True)
class LinearStress:
    """Paper default σ*(ρ) = F*·ρ. Hashable, so it can be a static field."""

    def __call__(self, rho, F_star):
        return F_star * rho


@dataclasses.dataclass(frozen=True)
class SaturatingStress:
    """Saturating target stress σ*(ρ) = F*·ρ / (1 + ρ/ρ_sat).

    σ*'(ρ) = F* / (1 + ρ/ρ_sat)², so contraction weakens in dense regions. ``rho_sat`` is a
    static (hashable) Python float: changing it recompiles, it is not differentiated.
    """

    rho_sat: float

    def __post_init__(self):
        if not (np.isfinite(self.rho_sat) and self.rho_sat > 0):
            raise ValueError(
                f"SaturatingStress: rho_sat={self.rho_sat!r} must be a finite number > 0."
            )

    def __call__(self, rho, F_star):
        return F_star * rho / (1.0 + rho / self.rho_sat)


#: ``MaxwellParams.coefficients`` choices.
COEFFICIENTS = ("uniform", "density")

#: Names accepted by ``MaxwellParams.replace`` / the CLI ``--set``.
PARAM_NAMES = ("E", "C", "alpha", "rho0", "F_star", "D_rho", "k0")

_RANGES = {
    "E": ("finite and >= 0", lambda x: np.isfinite(x) and x >= 0),
    "C": ("finite and > 0", lambda x: np.isfinite(x) and x > 0),
    "alpha": ("finite and > 0", lambda x: np.isfinite(x) and x > 0),
    "rho0": ("finite and > 0", lambda x: np.isfinite(x) and x > 0),
    "F_star": ("finite", lambda x: np.isfinite(x)),
    "D_rho": ("finite and >= 0", lambda x: np.isfinite(x) and x >= 0),
    "k0": ("finite and > 0 (None: the quasi-static drag)", lambda x: np.isfinite(x) and x > 0),
}


def _check(name, value):
    """Validates a concrete value; traced values (inside jit/grad) are passed through."""
    if not is_concrete(value):
        return
    arr = np.asarray(value)
    if arr.shape != ():
        raise ValueError(f"MaxwellParams: {name} must be a scalar, got shape {arr.shape}.")
    desc, ok = _RANGES[name]
    if not ok(float(arr)):
        raise ValueError(f"MaxwellParams: {name}={float(arr)!r} is invalid; it must be {desc}.")


class MaxwellParams(eqx.Module):
    """Physical parameters of the continuum model. Physical values are array leaves.

    Attributes:
        E: macroscopic elastic modulus Ẽ (force; 1D stress units). Must be >= 0.
        C: stress relaxation rate C̃ (1/time). Must be > 0.
        alpha: substrate drag α̃ (force·time/length²) in ∂σ/∂x = α̃ v. Must be > 0.
        rho0: mean density ρ0 of the uniform state (cells/length). Must be > 0.
        F_star: contractile stress scale F* of σ*(ρ) (force·length per cell for the linear
            law). Negative values give an extensile, stable fluid.
        D_rho: cell diffusivity D_ρ (length²/time), or ``None`` (static: the term is not
            built at all, as in the paper).
        k0: substrate spring per cell (force/length), in series with the drag, or
            ``None`` (static: the paper's quasi-static drag). In the particle model's
            units it is ``Params.k0`` (5 F0/d0): then the anchors relax at α k0 and the
            spring screens the stress over ℓ = (Ẽ/(k0 ρ0))^(1/2) = 1.4 d0. Not with the
            IMEX solvers (their split assumes an explicit velocity).
        stress_law: static callable ``sigma_star(rho, F_star)``; default
            :class:`LinearStress` (σ* = F*ρ). Must be hashable (e.g. a frozen dataclass).
        coefficients: static; ``"uniform"`` (default, the paper's linear analysis: Ẽ and
            α̃ are constants everywhere) or ``"density"``: Ẽ(ρ) = Ẽρ/ρ0 and
            α̃(ρ) = α̃ρ/ρ0, since every cell brings its links and its anchor. The
            dispersion relation about ρ0 is the same; an aggregate on empty substrate is
            not (the uniform coefficients give the empty background the aggregate's
            modulus and drag). Not with the IMEX solvers.
        density_floor: static; with ``coefficients="density"`` the coefficients are taken
            at max(ρ, density_floor ρ0), which bounds the velocity of a near-empty
            background (default 1e-2: with 1e-3 or less the background that a fast band
            sweeps empties towards 0 and explicit solvers blow up; measured in
            ``jaxnodule.ContinuumSetup``'s docstring).
    """

    E: jax.Array
    C: jax.Array
    alpha: jax.Array
    rho0: jax.Array
    F_star: jax.Array
    D_rho: jax.Array | None
    k0: jax.Array | None
    stress_law: Callable = eqx.field(static=True)
    coefficients: str = eqx.field(static=True)
    density_floor: float = eqx.field(static=True)

    def __init__(
        self,
        E=10.0,
        C=5.0 / 6.0,
        alpha=10.0,
        rho0=1.0,
        F_star=2.0,
        D_rho=None,
        stress_law: Callable | None = None,
        k0=None,
        coefficients: str = "uniform",
        density_floor: float = 1e-2,
    ):
        for name, val in (("E", E), ("C", C), ("alpha", alpha), ("rho0", rho0)):
            _check(name, val)
        _check("F_star", F_star)
        if D_rho is not None:
            _check("D_rho", D_rho)
        if k0 is not None:
            _check("k0", k0)
        if stress_law is None:
            stress_law = LinearStress()
        if not callable(stress_law):
            raise ValueError(f"MaxwellParams: stress_law={stress_law!r} must be callable.")
        try:
            hash(stress_law)
        except TypeError as err:
            raise ValueError(
                f"MaxwellParams: stress_law={stress_law!r} must be hashable (it is a static "
                "field); use a frozen dataclass such as SaturatingStress."
            ) from err
        self.E = jnp.asarray(E)
        self.C = jnp.asarray(C)
        self.alpha = jnp.asarray(alpha)
        self.rho0 = jnp.asarray(rho0)
        self.F_star = jnp.asarray(F_star)
        self.D_rho = None if D_rho is None else jnp.asarray(D_rho)
        self.k0 = None if k0 is None else jnp.asarray(k0)
        if coefficients not in COEFFICIENTS:
            raise ValueError(
                f"MaxwellParams: coefficients={coefficients!r} is not one of {COEFFICIENTS}."
            )
        try:
            floor_ok = bool(np.isfinite(float(density_floor)) and 0 < float(density_floor) < 1)
        except (TypeError, ValueError):
            floor_ok = False
        if not floor_ok:
            raise ValueError(
                f"MaxwellParams: density_floor={density_floor!r} must lie in (0, 1) (a "
                "fraction of rho0; default 1e-2)."
            )
        self.stress_law = stress_law
        self.coefficients = coefficients
        self.density_floor = float(density_floor)

    def sigma_star(self, rho):
        """Target stress σ*(ρ) (force), elementwise."""
        return self.stress_law(rho, self.F_star)

    def dsigma_star(self, rho):
        """σ*'(ρ), elementwise, by forward-mode differentiation of the stress law."""
        rho = jnp.asarray(rho)
        _, d = jax.jvp(self.sigma_star, (rho,), (jnp.ones_like(rho),))
        return d

    def replace(self, **changes) -> MaxwellParams:
        """Returns a copy with some fields changed (validated like the constructor).

        Raises:
            ValueError: for an unknown name (the message lists valid names).
        """
        valid = PARAM_NAMES + ("stress_law", "coefficients", "density_floor")
        for name in changes:
            if name not in valid:
                raise ValueError(
                    f"MaxwellParams: unknown parameter {name!r}; valid names are "
                    f"{', '.join(valid)}."
                )
        kw = {
            "E": self.E,
            "C": self.C,
            "alpha": self.alpha,
            "rho0": self.rho0,
            "F_star": self.F_star,
            "D_rho": self.D_rho,
            "k0": self.k0,
            "stress_law": self.stress_law,
            "coefficients": self.coefficients,
            "density_floor": self.density_floor,
        }
        kw.update(changes)
        return MaxwellParams(**kw)

    def astype(self, dtype) -> MaxwellParams:
        """Casts all array leaves to ``dtype`` (e.g. ``jnp.float32``)."""
        return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), self)
