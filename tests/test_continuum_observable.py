"""The continuum route's width measured as the particle route measures it.

``ContinuumSetup(observable="variance")`` takes sqrt(12 Var x) of the density above
twice its background instead of the kymograph's soft-threshold width, so that the two
routes can be compared on one observable. References, none of them the code under test:

* a uniform band of width W on a background has sqrt(12 Var x) = W (the second moment
  of a uniform distribution), to the grid's discretisation;
* the route's rate equals minus the least-squares slope (``numpy.polyfit``) of that width,
  computed here in NumPy from the solution of ``simulate_condition`` at the route's
  frame times.

Mutants killed: the factor 12 replaced by 4; the background not subtracted (the
near-empty domain's large x² weight widens the band); the rate's sign flipped; the
frames' times taken in time units instead of hours.
"""

from __future__ import annotations

import jax
import numpy as np
import pytest

from jaxnodule.internal import (
    PAPER_BAND_SETUP,
    ContinuumSetup,
    FitError,
    continuum_rate,
    simulate_condition,
    variance_width,
)

jax.config.update("jax_enable_x64", True)


def test_a_uniform_band_has_its_width():
    x = (np.arange(400) + 0.5) * 0.05  # 20 d0 domain, dx = 0.05
    rho = np.where((x > 7.0) & (x < 13.0), 1.0, 1e-3)
    w = float(variance_width(rho, x, 1e-3))
    assert abs(w - 6.0) <= 0.05  # one cell


def test_the_variance_rate_is_minus_the_slope_of_the_width():
    # the soft-edged band of PAPER_BAND_SETUP, where the two widths differ by > 5 % (on
    # the default aggregate by 0.4-1.7 %)
    setup = PAPER_BAND_SETUP._replace(
        n_cells=64, observable="variance", t0_h=0.0, t1_h=1.0, n_frames=7
    )
    got = float(continuum_rate(None, None, setup))
    times_h = np.linspace(0.0, 1.0, 7)
    sol = simulate_condition(None, None, setup, times_h=times_h)
    rho, x = np.asarray(sol.rho), np.asarray(sol.x)
    m = np.maximum(rho - 2e-3, 0.0)
    xm = (m * x).sum(1) / m.sum(1)
    w_um = 10.0 * np.sqrt(12.0 * (m * (x - xm[:, None]) ** 2).sum(1) / m.sum(1))
    want = -np.polyfit(times_h, w_um, 1)[0]
    assert want > 1.0  # the band contracts
    np.testing.assert_allclose(got, want, rtol=1e-9)
    # and it is not the threshold observable
    other = float(continuum_rate(None, None, setup._replace(observable="threshold")))
    assert abs(other - got) > 0.05 * got


def test_an_unknown_observable_is_an_error_naming_the_choices():
    with pytest.raises(FitError, match="observable='edge'.*'variance'.*'threshold'"):
        continuum_rate(None, None, ContinuumSetup(observable="edge"))
