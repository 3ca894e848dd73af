"""The stress relaxation rate C̃: a step strain held while rest lengths adapt (issue 15).

``stress_relaxation`` lets the unstrained layer's tension network form (rest-length
adaptation only), steps ε_xx = ±1e-3 through the fixed band, runs the model itself
(``simulate`` with adaptation on, no events, no noise, substrate off) and reads the window
virial of every frame; G(t) = Δσ_xx/Δε.

**The closed form** it must reproduce on the triangular lattice (spacing a, derived here,
not taken from the code): after the pre-stage every link carries F* at rest length
a − F*/k, and the lattice stays affine (each particle is a centre of inversion). After
the step a link of direction (c_x, c_y) has F(t) = F* + k a c_x² ε e^{−λt} with
λ = C d0 k/F* (eq. link_adjust with d frozen by the symmetry), so

    G(t) = √3 g/(2a²)  +  √3 F*/(4a)  +  (3√3 k/4) e^{−λt}

(bending, which the rule does not relax; the tension network's own stiffness,
(F*/A) Σ a c_x² c_y² with Σ c_x² c_y² = 3/8 per particle in √3a²/2; the springs). The
test holds every frame to it at two parameter sets (relative 1e-6; measured 7e-9).
Mutants it catches:

* rate C instead of C k/F* (λ = 1/6 instead of 5/6): G(1) off by a factor ~2;
* adaptation towards tension 0 instead of F* (ℓ* = d): the √3F*/(4a) plateau is missing;
* rest lengths in the stress not recovered from the frames' tensions (ℓ = d − F/k):
  the frames' Hooke stress would stay at its t = 0 value;
* the step about the tensionless layer (no pre-stage): the rule's kink at F = 0
  (compressed links shrink at C d0 whatever their force) breaks the central difference,
  7e-4 off;
* F* entering λ as F*/k or k alone: the second parameter set (F* = 4, C = 1/3) differs.

**The random layer** has no closed form. The projector argument of docs/bridge.md (with
Hooke springs only, the tension increments live in the network's self-stress space, on
which equilibrium is the identity, so they decay at exactly λ) predicts C̃ = λ up to the
bending and prestress couplings; measured at N = 400 (8 seeds) it is 0.98 λ. Asserted at
reduced size: C̃ within 5 % of λ at F* = 2 and F* = 4 (so the 1/F* scaling, not only one
number), a nearly single exponential (misfit < 1 %), and G∞'s Hooke part within 20 % of
the affine tension-network estimate (F*/A) Σ d c_x² c_y².
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from _layers import lattice_window, triangular_layer

import jaxnodule as jn
from jaxnodule.internal import fit_exponential, stress_relaxation

SQ3 = math.sqrt(3.0)


def _lattice_closed_form(t, p: jn.Params, a=1.0):
    lam = p.C * p.k / p.F_star
    return SQ3 * p.g / (2 * a * a) + SQ3 * p.F_star / (4 * a) + 0.75 * SQ3 * p.k * np.exp(-lam * t)


@pytest.mark.parametrize(
    "params",
    [jn.Params(), jn.Params(F_star=4.0, C=1.0 / 3.0, g=0.5)],
    ids=["defaults", "F*=4,C=1/3,g=0.5"],
)
def test_lattice_relaxation_equals_closed_form(params):
    state, _ = triangular_layer()
    res = stress_relaxation(
        state,
        params,
        window=lattice_window(),
        repulsion=False,
        t_end=6.0,
        t_pre=24.0,
        save_every=0.5,
        dt_cap=0.5,
    )
    expect = _lattice_closed_form(res.t, params)
    err = np.max(np.abs(res.modulus - expect)) / expect[0]
    assert err < 1e-6, (err, res.modulus, expect)
    lam = params.C * params.k / params.F_star
    assert res.rate == pytest.approx(lam, rel=1e-6)
    assert res.predicted_rate == pytest.approx(lam, rel=1e-12)
    # the affine tension-network estimate is exact on the lattice
    assert res.prestress_estimate == pytest.approx(SQ3 * params.F_star / 4, rel=1e-6)
    assert res.misfit < 1e-6
    assert res.residual < 1e-7


def test_fit_exponential_recovers_a_known_curve():
    t = np.linspace(0.0, 8.0, 17)
    rate, y0, y_inf, misfit = fit_exponential(t, 1.5 + 12.0 * np.exp(-0.62 * t))
    assert (rate, y0, y_inf) == pytest.approx((0.62, 13.5, 1.5), rel=1e-7)
    assert misfit < 1e-7
    # two exponentials are not one: the misfit says so
    *_, misfit2 = fit_exponential(t, np.exp(-0.3 * t) + np.exp(-3.0 * t))
    assert misfit2 > 1e-2
    with pytest.raises(ValueError, match="at least 3"):
        fit_exponential(t[:2], t[:2])


def test_relaxation_rejects_bad_input():
    state, _ = triangular_layer(nx=6, ny=6)
    with pytest.raises(ValueError, match="strain"):
        stress_relaxation(state, strain=0.0)
    with pytest.raises(ValueError, match="save_every"):
        stress_relaxation(state, t_end=1.0, save_every=2.0)


@pytest.mark.parametrize("f_star", [2.0, 4.0])
def test_random_layer_relaxes_at_c_k_over_f_star(f_star):
    params = jn.Params(F_star=f_star)
    lam = params.C * params.k / params.F_star
    n, box = 144, 12.0
    rates, hooke, est = [], [], []
    for seed in range(3):
        state = jn.init_state(seed=seed, n=n, box=box, params=params)
        res = stress_relaxation(state, params, box=box, t_end=7.0 / lam, save_every=0.5)
        assert res.misfit < 1e-2, res.misfit
        rates.append(res.rate)
        hooke.append(fit_exponential(res.t, res.hooke)[2])
        est.append(res.prestress_estimate)
    ratio = np.mean(rates) / lam
    print(f"F*={f_star}: C~ = {np.mean(rates):.4f} (lambda {lam:.4f}, ratio {ratio:.3f})")
    assert 0.95 < ratio < 1.05, rates
    assert np.mean(hooke) == pytest.approx(np.mean(est), rel=0.2)
