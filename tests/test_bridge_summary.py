"""The measured bridge as users meet it: ``BridgeMeasurement`` and ``jaxnodule bridge``.

The virtual experiments behind it are tested one by one (test_bridge*.py); here:

* ``maxwell_params(assumed=True)`` at the default particle parameters is the
  ``continuum.MaxwellParams()`` default set (Ẽ = 10, C̃ = 5/6, α̃ = 10, σ*'ρ0 = 2), i.e. the
  "assumed" column really is docs/continuum.md's single-chain bridge (a wrong formula,
  e.g. C̃ = C or α̃ = F0/(αρ), fails);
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
from jaxnodule.internal import BridgeMeasurement, Coefficient


def _measurement(params=jn.Params(), density=1.0):
    def c(v, a):
        return Coefficient(v, 0.1 * abs(v) + 1e-3, a, (v, v))

    k, cc, fs, al = params.k, params.C, params.F_star, params.alpha
    return BridgeMeasurement(
        density=density,
        n=144,
        seeds=(0, 1),
        hours=8.0,
        delta=0.15,
        modulus=c(14.8, k),
        relaxation_rate=c(0.82, cc * k / fs),
        residual_modulus=c(1.5, 0.0),
        drag=c(10.3, params.F0 * density / al),
        sigma_star=c(1.97, fs * density),
        sigma_slope=c(2.63, fs * density),
    )


def test_assumed_bridge_is_the_continuum_default():
    mp = _measurement().maxwell_params(assumed=True)
    ref = continuum.MaxwellParams()
    for name in ("E", "C", "alpha", "rho0", "F_star"):
        assert float(getattr(mp, name)) == pytest.approx(float(getattr(ref, name)), rel=1e-12)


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
