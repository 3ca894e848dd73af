"""The measured bridge: every continuum coefficient from the particle model, in one call.

:func:`measure_bridge` runs the virtual experiments of this package on the *remodelled*
layer, the state the continuum linearises about, not on the freshly made one:

1. ``steady_tension`` at ρ0 and at ρ0(1 ± δ) (the whole rule set, anchors fixed): σ*(ρ0),
   and σ*'(ρ0)ρ0 from a straight line through the three densities of each seed. The
   initial packings are geometrically similar (d_min ∝ ρ^(-1/2)): the paper's d_min = 0.8
   cannot pack ρ > 1.09, and only the initial placement depends on it;
2. on the final state at ρ0, ``stress_relaxation``: C̃ and Ẽ = G0, the instantaneous
   uniaxial modulus of the pre-stressed layer (what ∂σ/∂t = Ẽ ∂v/∂x means at the steady
   tension), and G∞ (what does not relax at fixed topology);
3. on the same state, ``drag_relaxation`` of the m = 2 anchor mode (±A): the quasi-static
   drag α̃ = (Ẽq²/s)/(1 + Ẽq²/(ρk0)).

Each coefficient is one number per seed (independent layers); values are means with their
standard error over seeds, next to the single-chain estimates of docs/continuum.md.
:meth:`BridgeMeasurement.maxwell_params` returns :class:`continuum.MaxwellParams` with the
measured values (``continuum`` itself must not import jaxnodule, so this lives here).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .._core import Params
from ._drag import drag_relaxation
from ._ensemble import mean_se
from ._relaxation import stress_relaxation
from ._steady import steady_tension


class Coefficient(NamedTuple):
    """One measured coefficient.

    Attributes:
        value: mean over seeds.
        se: standard error over seeds.
        assumed: the single-chain estimate of docs/continuum.md at the same parameters.
        per_seed: the per-seed values.
    """

    value: float
    se: float
    assumed: float
    per_seed: tuple

    def to_dict(self) -> dict:
        return {
            "value": self.value,
            "se": self.se,
            "assumed": self.assumed,
            "per_seed": list(self.per_seed),
        }


def _coef(values, assumed) -> Coefficient:
    m, se = mean_se(values)
    return Coefficient(m, se, float(assumed), tuple(float(v) for v in values))


class BridgeMeasurement(NamedTuple):
    """Outcome of :func:`measure_bridge` (units d0, F0, 1/B = 10 min).

    Attributes:
        density: ρ0, cells per d0².
        n: cells per layer.
        seeds: the seeds.
        hours: length of the steady-tension runs.
        delta: relative density step of the σ*' line.
        modulus: Ẽ, F0 (per d0 of width).
        relaxation_rate: C̃, per unit time.
        residual_modulus: G∞ at fixed topology, F0.
        drag: α̃, F0·T/d0².
        sigma_star: σ*(ρ0), F0.
        sigma_slope: σ*'(ρ0) ρ0, F0.
    """

    density: float
    n: int
    seeds: tuple
    hours: float
    delta: float
    modulus: Coefficient
    relaxation_rate: Coefficient
    residual_modulus: Coefficient
    drag: Coefficient
    sigma_star: Coefficient
    sigma_slope: Coefficient

    def maxwell_params(self, assumed: bool = False, **model):
        """:class:`continuum.MaxwellParams` of the measured (or the assumed) bridge.

        Density is measured in units of ρ0 (rho0 = 1), so the linear stress law's F_star is
        σ*'(ρ0)ρ0. ``model`` goes to MaxwellParams unchanged (e.g. ``k0=5.0`` and
        ``coefficients="density"`` for an aggregate on empty substrate: the coefficients
        measured here are those of a bulk layer at ρ0, and Ẽ, α̃ ∝ ρ carry them into
        the aggregate without a phantom medium around it; docs/fitting.md).
        """
        from continuum import MaxwellParams

        pick = (lambda c: c.assumed) if assumed else (lambda c: c.value)  # noqa: E731
        return MaxwellParams(
            E=pick(self.modulus),
            C=pick(self.relaxation_rate),
            alpha=pick(self.drag),
            rho0=1.0,
            F_star=pick(self.sigma_slope),
            **model,
        )

    def predictions(self, assumed: bool = False) -> dict:
        """The continuum's linear predictions at these coefficients (docs/continuum.md).

        Returns:
            ``a`` = C̃σ*'ρ0/α̃ (d0²/T²), ``plateau`` = s+(q → ∞) = C̃σ*'ρ0/Ẽ (1/T),
            ``plateau_per_hour``, ``diffusivity`` = Ẽ/α̃ (d0²/T) and ``crossover_q`` =
            (C̃α̃/Ẽ)^(1/2) (1/d0).
        """
        pick = (lambda c: c.assumed) if assumed else (lambda c: c.value)  # noqa: E731
        e, c, al, sp = (
            pick(self.modulus),
            pick(self.relaxation_rate),
            pick(self.drag),
            pick(self.sigma_slope),
        )
        return {
            "a": c * sp / al,
            "plateau": c * sp / e,
            "plateau_per_hour": 6.0 * c * sp / e,
            "diffusivity": e / al,
            "crossover_q": math.sqrt(c * al / e),
        }

    def to_dict(self) -> dict:
        coefs = (
            "modulus",
            "relaxation_rate",
            "residual_modulus",
            "drag",
            "sigma_star",
            "sigma_slope",
        )
        return {
            "density": self.density,
            "n": self.n,
            "seeds": list(self.seeds),
            "hours": self.hours,
            "delta": self.delta,
            **{k: getattr(self, k).to_dict() for k in coefs},
            "predictions": {
                "measured": self.predictions(),
                "assumed": self.predictions(assumed=True),
            },
        }


def assumed_bridge(params: Params = Params(), density: float = 1.0) -> dict:
    """The single-chain estimates of docs/continuum.md, keyed as the fields of
    :class:`BridgeMeasurement`: Ẽ = k d0, C̃ = C k d0/F*, G∞ = 0 (a fluid),
    α̃ = F0 ρ/(α d0), σ*(ρ0) = F* ρ0 and σ*'(ρ0)ρ0 = F* ρ0 (the law σ* = F* ρ)."""
    k, c, fs = float(params.k), float(params.C), float(params.F_star)
    return {
        "modulus": k,
        "relaxation_rate": c * k / fs,
        "residual_modulus": 0.0,
        "drag": float(params.F0) * density / float(params.alpha),
        "sigma_star": fs * density,
        "sigma_slope": fs * density,
    }


def measure_bridge(
    params: Params = Params(),
    *,
    density: float = 1.0,
    n: int = 144,
    seeds=(0, 1, 2, 3),
    hours: float = 8.0,
    burn_hours: float = 3.0,
    delta: float = 0.15,
    mode: int = 2,
    progress=None,
) -> BridgeMeasurement:
    """Measure Ẽ, C̃, α̃, σ*(ρ0) and σ*'(ρ0)ρ0 of the particle model (module docstring).

    Args:
        params: physical parameters.
        density: ρ0, cells per d0².
        n: cells per layer (L = (N/ρ)^(1/2)).
        seeds: independent layers; each gives one value of every coefficient.
        hours: length of each steady-tension run.
        burn_hours: frames before this are not averaged.
        delta: the σ*' line uses ρ0(1 − δ), ρ0, ρ0(1 + δ).
        mode: the anchor mode m of the drag measurement (m = 1 feels the band's shear).
        progress: optional callable ``progress(message)``.

    Returns:
        :class:`BridgeMeasurement`.
    """
    if not 0 < delta < 0.5:
        raise ValueError(f"delta={delta} must be in (0, 0.5)")
    if len(tuple(seeds)) < 2:
        raise ValueError("measure_bridge needs >= 2 seeds for a standard error")
    say = progress or (lambda msg: None)
    t_end, t_burn = 6.0 * hours, 6.0 * burn_hours
    rhos = (density * (1 - delta), density, density * (1 + delta))
    rows = {k: [] for k in ("E", "C", "Ginf", "alpha", "sigma", "slope")}
    for seed in seeds:
        sig = []
        final = None
        for rho in rhos:
            say(f"seed {seed}: steady tension at rho={rho:.3g} ({hours:g} h)")
            # geometrically similar initial packings (d_min ∝ ρ^(-1/2), the same RSA
            # coverage at every density: a denser one may not exist at the given d_min);
            # d_min shapes only the initial placement, which turnover forgets
            p_rho = params._replace(d_min=float(params.d_min) * math.sqrt(density / rho))
            st = steady_tension(p_rho, n=n, density=rho, seed=seed, t_end=t_end, t_burn=t_burn)
            sig.append(st.sigma)
            if rho == density:
                final = st.final
        x = np.asarray(rhos) / density - 1.0
        rows["slope"].append(float(np.polyfit(x, sig, 1)[0]))
        rows["sigma"].append(sig[1])
        box = math.sqrt(n / density)
        say(f"seed {seed}: stress relaxation on the remodelled layer")
        rel = stress_relaxation(final, params, box=box)
        rows["E"].append(rel.g0)
        rows["C"].append(rel.rate)
        rows["Ginf"].append(rel.g_inf)
        say(f"seed {seed}: anchor mode m={mode}")
        (dr,) = drag_relaxation(final, params, box=box, modes=(mode,), symmetric=True)
        kq = rel.g0 * dr.q**2 / dr.density
        rows["alpha"].append((rel.g0 * dr.q**2 / dr.rate) / (1.0 + kq / float(params.k0)))
    assumed = assumed_bridge(params, density)
    return BridgeMeasurement(
        density=float(density),
        n=int(n),
        seeds=tuple(int(s) for s in seeds),
        hours=float(hours),
        delta=float(delta),
        modulus=_coef(rows["E"], assumed["modulus"]),
        relaxation_rate=_coef(rows["C"], assumed["relaxation_rate"]),
        residual_modulus=_coef(rows["Ginf"], assumed["residual_modulus"]),
        drag=_coef(rows["alpha"], assumed["drag"]),
        sigma_star=_coef(rows["sigma"], assumed["sigma_star"]),
        sigma_slope=_coef(rows["slope"], assumed["sigma_slope"]),
    )
