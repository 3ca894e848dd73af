"""The steady tension σ*(ρ) of the remodelling layer (issue 15): turnover makes σ*' > 0.

``steady_tension`` runs the whole rule set with the anchors fixed (no flow, no pattern)
and reads the isotropic window virial from the full state after every frame. Two facts
are asserted at reduced size (N = 144, 6 h, 3 independent seeds per density):

* **σ* grows with density**, the sign the continuum's instability needs
  (a = C̃ σ*' ρ0/α̃ > 0), compared at ρ = 0.8 and 1.05 (1.05 is near the random-packing
  limit of d_min = 0.8). Measured in benchmarks/bridge_steady_tension.py (N = 144, 6
  seeds, 16 h): σ* = 1.50 ± 0.11 and 2.18 ± 0.04, per-seed s.d. 0.26 and 0.09, so with 3
  seeds per density the expected Welch t is about 4; the test asks t > 2 (at ρ = 0.8
  against 1.0 the expected t was 2–3 and these seeds gave 1.7, too weak to assert). It
  fails for a virial with the wrong sign or an empty window, and for a layer whose links
  are lost. It does not by itself show that turnover sets the slope: layers made at
  different densities differ in their links from the start (docs/bridge.md discusses
  what the measurement can and cannot separate).
* **The state is steady after the burn-in**: removals and insertions after 3 h are equal
  within their Poisson error (|R − I| < 3 √(R + I) summed over seeds; measured 477
  against 477 per seed at ρ = 1 over 8 h). A run whose links keep disappearing fails it:
  that is the low-density layer, where σ* is still drifting at 16 h (docs/bridge.md),
  which is why the asserted densities are 0.8 and above.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import jaxnodule as jn
from jaxnodule.internal import steady_tension

N, HOURS, BURN_HOURS = 144, 6.0, 3.0


@pytest.fixture(scope="module")
def ensembles():
    out = {}
    for rho, seeds in ((0.8, (0, 1, 2)), (1.05, (3, 4, 5))):
        out[rho] = [
            steady_tension(
                jn.Params(),
                n=N,
                density=rho,
                seed=s,
                t_end=6 * HOURS,
                t_burn=6 * BURN_HOURS,
            )
            for s in seeds
        ]
    return out


def test_steady_tension_rises_with_density(ensembles):
    lo = np.array([r.sigma for r in ensembles[0.8]])
    hi = np.array([r.sigma for r in ensembles[1.05]])
    se = math.sqrt(lo.var(ddof=1) / lo.size + hi.var(ddof=1) / hi.size)
    t = (hi.mean() - lo.mean()) / se
    print(f"sigma* = {lo.mean():.3f} (rho 0.8), {hi.mean():.3f} (rho 1.05), Welch t = {t:.1f}")
    assert t > 2.0, (lo, hi)
    # the stress is the links' (the soft core barely touches at d_min = 0.8)
    for r in ensembles[1.05]:
        assert abs(np.mean(r.repulsion)) < 0.05 * abs(np.mean(r.hooke))
        assert np.all(np.isfinite(r.stress))


def test_turnover_is_balanced_after_the_burn_in(ensembles):
    for rho, runs in ensembles.items():
        rem = sum(r.removals_after_burn for r in runs)
        ins = sum(r.insertions_after_burn for r in runs)
        assert rem + ins > 200, (rho, rem, ins)  # the runs did turn over
        assert abs(rem - ins) < 3 * math.sqrt(rem + ins), (rho, rem, ins)


def test_steady_tension_rejects_bad_input():
    with pytest.raises(ValueError, match="t_burn"):
        steady_tension(n=16, density=1.0, t_end=5.0, t_burn=6.0)
    with pytest.raises(ValueError, match="density"):
        steady_tension(n=16, density=0.0)
