"""The measured bridge as users meet it: ``BridgeMeasurement`` and ``jaxnodule bridge``.

The virtual experiments behind it are tested one by one (test_bridge*.py); here:

* ``assumed_bridge`` (the column ``measure_bridge`` reports) at the default particle
  parameters, through ``maxwell_params(assumed=True)``, is the
  ``continuum.MaxwellParams()`` default set (Ẽ = 10, C̃ = 5/6, α̃ = 10, σ*'ρ0 = 2), i.e. the
  "assumed" column really is docs/continuum.md's single-chain bridge; at ρ0 = 0.8 the
  density factors are checked by hand values (mutants run: C̃ = C fails two tests,
  α̃ = F0/(αρ) fails the ρ = 0.8 check; at ρ = 1 it would pass);
* ``predictions()`` agree with the continuum's own dispersion relation evaluated at
  ``maxwell_params()``: the plateau s+(q → ∞) = C̃σ*'ρ0/Ẽ at q = 1e4, and the small-q
  limit s+ ≈ q² σ*'ρ0/α̃ = q² a/C̃ (relative 1e-6); a swapped Ẽ and α̃ fails;
* the CLI prints every coefficient with its error and the assumed value and writes the
  JSON (the measurement itself replaced by a fixed result: it takes minutes), and refuses
  one seed with a message that names the fix.
"""

from __future__ import annotations

import json

import jax.numpy as jnp
import pytest

import continuum
import jaxnodule as jn
from jaxnodule.internal import BridgeMeasurement, Coefficient, assumed_bridge


def _measurement(params=jn.Params(), density=1.0):
    """Made-up measured values; the assumed column is what measure_bridge puts there."""
    assumed = assumed_bridge(params, density)
    values = {
        "modulus": 14.8,
        "relaxation_rate": 0.82,
        "residual_modulus": 1.5,
        "drag": 10.3,
        "sigma_star": 1.97,
        "sigma_slope": 2.63,
    }
    coefs = {k: Coefficient(v, 0.1 * v, assumed[k], (v, v)) for k, v in values.items()}
    return BridgeMeasurement(density=density, n=144, seeds=(0, 1), hours=8.0, delta=0.15, **coefs)


def test_assumed_bridge_is_the_continuum_default():
    assert assumed_bridge()["residual_modulus"] == 0.0
    # away from rho0 = 1 the density enters: alpha~ = F0 rho/(alpha d0), sigma* = F* rho
    # (docs/continuum.md), 8 and 1.6 at rho = 0.8 with the defaults
    at = assumed_bridge(jn.Params(), 0.8)
    assert (at["drag"], at["sigma_star"], at["sigma_slope"]) == pytest.approx((8.0, 1.6, 1.6))
    mp = _measurement().maxwell_params(assumed=True)
    ref = continuum.MaxwellParams()
    for name in ("E", "C", "alpha", "rho0", "F_star"):
        assert float(getattr(mp, name)) == pytest.approx(float(getattr(ref, name)), rel=1e-12)
    # model options pass through (an aggregate on empty substrate: docs/fitting.md)
    agg = _measurement().maxwell_params(assumed=True, k0=5.0, coefficients="density")
    assert (agg.coefficients, float(agg.k0), float(agg.E)) == ("density", 5.0, float(mp.E))


@pytest.mark.parametrize("assumed", [False, True])
def test_predictions_agree_with_the_dispersion_relation(assumed):
    m = _measurement()
    mp = m.maxwell_params(assumed=assumed)
    pred = m.predictions(assumed=assumed)
    s_inf = float(continuum.dispersion_relation(jnp.asarray(1e4), mp)[0])
    assert s_inf == pytest.approx(pred["plateau"], rel=1e-6)
    q = 1e-4
    s_small = float(continuum.dispersion_relation(jnp.asarray(q), mp)[0])
    c_rel = float(mp.C)
    assert s_small / q**2 == pytest.approx(pred["a"] / c_rel, rel=1e-6)
    assert pred["plateau_per_hour"] == pytest.approx(6 * pred["plateau"])
    assert pred["diffusivity"] == pytest.approx(float(mp.E) / float(mp.alpha))


def test_bridge_cli_prints_and_writes(monkeypatch, tmp_path, capsys):
    from jaxnodule.cli import main

    # the CLI looks measure_bridge up when it runs; replace it where it lives
    monkeypatch.setattr("jaxnodule._bridge.measure_bridge", lambda *a, **k: _measurement())
    assert main(["bridge", "--seeds", "2", "--quiet", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "14.8000 ±" in out and "0.8333" in out and "sigma*'(rho0) rho0" in out
    data = json.loads((tmp_path / "bridge.json").read_text())
    assert data["sigma_slope"]["value"] == pytest.approx(2.63)
    assert data["predictions"]["assumed"]["a"] == pytest.approx((5 / 6) * 2 / 10)
    assert main(["bridge", "--seeds", "1"]) == 2
    assert "--seeds must be >= 2" in capsys.readouterr().err
