"""The substrate drag α̃: a longitudinal anchor-displacement mode creeping on the substrate.

``drag_relaxation`` displaces the free cells' anchors by u⁰_x = A sin(q (x − x_a)), zero at
the fixed band, and runs the model with the substrate and its anchor drift on (no events,
no adaptation). The anchor rule dr⁰/dt = (α d0/F0) k0 (r − r⁰) (eq. alpha) with the cells in
equilibrium on their anchors gives, written out here from the paper and independently of
the code, s(q) = γ K/(k0 + K), γ = α k0 d0/F0, K = Ẽ q²/ρ; the event loop's split step
(anchors exact for frozen cells over Δt, then equilibrium) turns it into
−ln(1 − (1 − e^{−γΔt}) K/(k0 + K))/Δt. Ẽ is measured on the same layer by
``elastic_modulus``.

Asserted at N = 144, L = 12 (2 seeds, modes m = 2, 3; q = 0.63, 0.94 /d0):

* the measured rate is 0.88–1.02 of the prediction (measured 0.936–0.961: K(q) softens at
  the cell scale, K < Ẽq²/ρ, as the triangular lattice's
  k[2(1 − cos qa) + (1 − cos(qa/2))] < (9/8) k q²a² does by 3 % and 7 % at these q);
* the quasi-static drag α̃ = (Ẽq²/s)/(1 + Ẽq²/(ρk0)) is within 12 % of the docs'
  F0 ρ/(α d0) (measured +4 to +7 %);
* the decay is one exponential (misfit < 1e-2), and the cells' lag behind their anchors
  is the one the rate implies: u/u⁰ = k0/(k0 + K) and s = γ K/(k0 + K) give
  u/u⁰ = 1 − s/γ with no K at all (split-step form in the test; 2 %). The lag also
  measures K: at m = 3 it is 20 % below Ẽq²/ρ (disordered layers soften at the cell scale
  more than the lattice), which moves the rate only by the factor k0/(k0 + K) ≈ 1/3.

Mutant checked: the drift rate α d0/F0 without k0 (γ 5× too small) fails both seeds.
The lag check catches what moves cells and anchors apart without changing the rate
formula (cells not in equilibrium on their anchors, the cells' displacement projected in
place of the anchors').
"""

from __future__ import annotations

import math

import pytest

import jaxnodule as jn
from jaxnodule.internal import drag_predicted_rate, drag_relaxation, elastic_modulus

DT = 0.05


@pytest.mark.parametrize("seed", [0, 1])
def test_anchor_mode_decays_at_the_quasi_static_drag(seed):
    p = jn.Params()
    box = 12.0
    state = jn.init_state(seed=seed, n=144, box=box, params=p)
    c11 = elastic_modulus(state, p, box=box).modulus
    for r in drag_relaxation(state, p, box=box, modes=(2, 3), dt_cap=DT):
        pred = drag_predicted_rate(r.q, c11, r.density, p, dt=DT)
        kq = c11 * r.q**2 / r.density
        alpha_qs = (c11 * r.q**2 / r.rate) / (1 + kq / p.k0)
        assumed = p.F0 * r.density / p.alpha
        print(
            f"m={r.mode}: s = {r.rate:.4f} (pred {pred:.4f}), alpha~ {alpha_qs:.2f} ({assumed:.2f})"
        )
        assert 0.88 < r.rate / pred < 1.02
        assert alpha_qs == pytest.approx(assumed, rel=0.12)
        assert r.misfit < 1e-2
        # quasi-static: the cells sit at k0/(k0 + K) of their anchors' displacement, and the
        # same K/(k0 + K) sets the rate, so lag = 1 − (1 − e^{−sΔt})/(1 − e^{−γΔt}) with no
        # K at all (the split step's exact relation)
        lag = r.cell_amplitude[0] / r.amplitude[0]
        step = -math.expm1(-r.gamma * DT)
        assert lag == pytest.approx(1 + math.expm1(-r.rate * DT) / step, rel=0.02)


def test_drag_rejects_bad_amplitude():
    state = jn.init_state(seed=0, n=36, box=6.0)
    with pytest.raises(ValueError, match="amplitude"):
        drag_relaxation(state, box=6.0, amplitude=0.5)
