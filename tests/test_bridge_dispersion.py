"""The particle model's own dispersion relation at reduced size, against the continuum.

docs/bridge.md ("The particle model's own dispersion relation") measures s(q) of the
anchor density at N = 400 with 32 seeds: the long-wavelength modes grow at ~0.4/h, in
agreement with the continuum's s+(q) at the measured bridge around λ ≈ 7–10 d0, and the
cell-scale modes (λ ≲ 2.3 d0) *decay*, where the continuum predicts its fastest growth
(~0.8/h). This test asserts that regime structure on a smaller layer (N = 256, window
12 d0, 12 independent seeds, leap mode τ = 0.5 for the growth phase, and a 3 h preparation
that is the same loop with α = β = 0, i.e. with anchors that never move). At N = 400 leap grows
up to 17 % slower than exact at q ≤ 1.6/d0 (3.0 paired s.e. at worst), well inside this
test's tolerances. Seeds 100+ are not the benchmark's.

Mutants it catches: anchor drift switched off in the growth phase (the anchors do not
move, s = 0: the growth and agreement checks fail; run, see the closing note of issue 15);
a model whose cell-scale modes follow the Maxwell continuum (the cell-scale check fails);
an estimator or window scaled wrongly in q (the agreement check at λ ≈ 10 d0).
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

import continuum
import jaxnodule as jn
from jaxnodule.internal import (
    default_window,
    density_modes,
    grow_layer,
    mode_growth,
    prepare_layer,
    windowed_rate,
)

ROOT = Path(__file__).resolve().parents[1]
N, SEEDS, MARGIN = 256, 12, 1.0
PER_HOUR = 6.0


@pytest.fixture(scope="module")
def growth():
    params = jn.Params()
    box = math.sqrt(N)
    window = default_window(np.zeros((1, 2)), params, box, MARGIN)
    frozen = params._replace(alpha=0.0, beta=0.0)
    amps = []
    for s in range(SEEDS):
        # the preparation is the growth loop with zero drift rates (the anchors never move,
        # checked below): one compiled loop instead of two, ~1 min less in CI. Its event
        # stream (seed 5000 + s) is not the growth phase's (100 + s).
        fresh = prepare_layer(params, n=N, seed=100 + s, prep_hours=0.0)
        prep = grow_layer(fresh, frozen, box=box, seed=5000 + s, hours=3.0, leap_tau=0.5)
        assert np.array_equal(prep.r0[0], prep.r0[-1])
        g = grow_layer(prep.final, params, box=box, seed=100 + s, hours=2.0, leap_tau=0.5)
        ns, q, a, _ = density_modes(g.r0, window, n_max=6)
        amps.append(a)
    res = mode_growth(np.stack(amps), g.t, ns, q=q)
    return res, window[1] - window[0], g.t


def _bridge():
    b = json.loads((ROOT / "docs/results/bridge_N144/bridge.json").read_text())
    keys = ("modulus", "relaxation_rate", "drag", "sigma_slope")
    return [b[k]["value"] for k in keys], [b[k]["se"] for k in keys]


def _continuum_windowed(vals, n, side, t):
    p = continuum.MaxwellParams(E=vals[0], C=vals[1], alpha=vals[2], rho0=1.0, F_star=vals[3])
    base = t[(t >= 2.0 - 1e-9) & (t <= t[-1] - 6.0 + 1e-9)]

    def rate(qq):
        return np.asarray(continuum.dispersion_relation(np.asarray(qq, float), p)[0])

    return windowed_rate(rate, n, side, t_base=base)


def test_long_waves_grow(growth):
    res, _, _ = growth
    s, se = res.rate[0] * PER_HOUR, res.se[0] * PER_HOUR
    assert s - 3 * se > 0, (s, se)


def test_cell_scale_modes_grow_far_slower_than_the_continuum(growth):
    """The shell at λ ≈ 2 d0 grows at less than half the continuum's s+ there (> 0.7/h),
    by 3 s.e.: discreteness stops the continuum's fastest modes.

    The stronger claim, that this shell *decays*, holds at N = 400 (−0.272 ± 0.033/h,
    32 seeds, exact mode; docs/bridge.md) but is too weak at this size for a 3-s.e. test
    with 12 seeds: measured −0.181 ± 0.044/h (seeds 100–111, certified geometry),
    −0.087 ± 0.073 (the same seeds, kinetic geometry) and −0.195 ± 0.056 (seeds 112–123);
    −0.142 ± 0.047 over all 24. A "s + 3 s.e. < 0" check passed or failed by seed."""
    res, side, _ = growth
    k = int(np.argmin(np.abs(2 * np.pi / res.q - 2.0)))
    s, se = res.rate[k] * PER_HOUR, res.se[k] * PER_HOUR
    assert abs(2 * np.pi / res.q[k] - 2.0) < 0.15
    vals, _ = _bridge()
    p = continuum.MaxwellParams(E=vals[0], C=vals[1], alpha=vals[2], rho0=1.0, F_star=vals[3])
    s_cont = float(continuum.dispersion_relation(np.asarray([res.q[k]]), p)[0][0]) * PER_HOUR
    assert s_cont > 0.7
    assert s + 3 * se < 0.5 * s_cont, (res.q[k], s, se, s_cont)


def test_growth_agrees_with_continuum_at_ten_cell_wavelengths(growth):
    """Shell 1 (λ ≈ W = 10 d0 after the taper's lobe): the particle rate and the continuum's,
    seen through the same taper at the measured bridge, agree within 2.5 combined s.e.;
    the continuum's error comes from normal draws of the bridge coefficients."""
    res, side, t = growth
    s, se = res.rate[0] * PER_HOUR, res.se[0] * PER_HOUR
    vals, ses = _bridge()
    n = (int(res.shell[0]), 0)
    s_c = _continuum_windowed(vals, n, side, t) * PER_HOUR
    rng = np.random.default_rng(0)
    draws = [
        _continuum_windowed([rng.normal(v, e) for v, e in zip(vals, ses, strict=True)], n, side, t)
        * PER_HOUR
        for _ in range(40)
    ]
    se_c = float(np.std(draws, ddof=1))
    assert abs(s - s_c) < 2.5 * math.hypot(se, se_c), (s, se, s_c, se_c)
