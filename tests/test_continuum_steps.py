"""Courant steps (continuum.CourantController), the default aggregate's "auto" steps.

The continuum route's default aggregate (the substrate spring, density-scaled
coefficients, a sharp edge on 256 cells) is limited by the Courant number of its
near-empty background, which grows as the band contracts: constant steps of 0.01 fail at
one of the 9 cross-validation truths (point 6 under C×3, where the band's edges pile up),
and an error-controlled step finds the limit only by rejecting steps (docs/fitting.md,
"Solver"). References here are independent of the controller: the Jacobian's
eigenvalues for the rate bound, and a tightly error-controlled (PID) solve for rates and
derivatives.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import continuum
from jaxnodule import internal as F

continuum.limit_blas_threads(1)

SETUP = F.ContinuumSetup()._replace(bridge=F.CALIBRATED_BRIDGE)
PID = dict(dt=None, rtol=1e-9, atol=1e-12)
#: Cross-validation point 6 (F* × 2, α / 2, C × 2 of the defaults) under C × 3: the
#: hardest of the 9 truths (its edges pile up to 11 ρ0 by 2 h).
HARD = {"F_star": 4.0, "alpha": 0.05, "C": 1.0 / 3.0}
HARD_OV = {"C_factor": 3.0}
#: Cross-validation point 0 (F*, α, C at half the defaults), its control: smooth.
EASY = {"F_star": 1.0, "alpha": 0.05, "C": 1.0 / 12.0}
WINDOWS = ({"t0_h": 0.0, "t1_h": 0.5}, {"t0_h": 0.5, "t1_h": 2.0})


@pytest.mark.parametrize(
    "k0, C", [(None, 0.83), (5.0, 0.83), (5.0, 0.1)], ids=["no spring", "spring, C", "spring, q"]
)
@pytest.mark.parametrize("coefficients", ["uniform", "density"])
def test_stiffest_rate_is_the_fastest_decay_of_the_jacobian(k0, C, coefficients):
    """stiffest_rate against the eigenvalues of jax.jacfwd(rhs) at the uniform state (32
    periodic cells). Without the spring the Nyquist stress mode decays at 4Ẽ/(α̃dx²) + C̃
    (65 here); with it at max(C̃, a/α̃ + C̃(1 − a/(k0ρ0))): C̃ for C̃ = 0.83, the
    screened Nyquist mode (0.497) for C̃ = 0.1. Mutants: the screening dropped (65
    instead of 0.83), C̃ added in full at the Nyquist mode (0.60 instead of 0.497), C̃
    left out (0.50 instead of 0.83)."""
    p = continuum.MaxwellParams(
        E=10.0,
        C=C,
        alpha=10.0,
        rho0=1.0,
        F_star=2.0,
        stress_law=continuum.SaturatingStress(1.0),
        k0=k0,
        coefficients=coefficients,
    )
    n = 32
    grid = continuum.Grid(n, 8.0, "periodic")
    y = jnp.concatenate([jnp.ones(n), jnp.full(n, float(p.sigma_star(jnp.asarray(1.0))))])

    def f(v):
        return jnp.concatenate(continuum.rhs(0.0, (v[:n], v[n:]), (p, grid)))

    ev = np.linalg.eigvals(np.asarray(jax.jacfwd(f)(y)))
    # rel 2e-3: the stress mode's coupling to the density (through σ*'(ρ)) moves the
    # eigenvalue by 6e-4 relative (0.04 at 65) from the uncoupled rate the formula gives
    assert float(continuum.stiffest_rate(p, grid)) == pytest.approx(-ev.real.min(), rel=2e-3)


def test_courant_steps_run_the_truth_that_constant_steps_blow_up():
    """At point 6 under C×3 a constant step of 0.01 makes the density negative after
    1.2 h (a non-finite state); the Courant steps run to the end with rates within 1e-5
    of a PID solve at rtol 1e-9 (measured 3.6e-7 and 7.5e-7; Courant number 1 gives
    2.8e-6, and a cap of 0.25 instead of 0.02, 2e-5), non-negative densities, and
    at most 1 % rejected steps (measured 0 of 2,020; the PID solve at rtol 1e-6 rejects
    956 of 2,585). Mutant: the Courant bound dropped (the solve blows up)."""
    ovs = [{**HARD_OV, **w} for w in WINDOWS]
    with pytest.raises(F.FitError, match="non-finite"):
        F.continuum_rates(HARD, ovs, SETUP._replace(dt=0.01))
    rates = np.asarray(F.continuum_rates(HARD, ovs, SETUP))
    ref = np.asarray(F.continuum_rates(HARD, ovs, SETUP._replace(**PID)))
    np.testing.assert_allclose(rates, ref, rtol=1e-5)
    sol = F.simulate_condition(HARD, ovs[1], SETUP)
    assert bool(np.all(np.asarray(sol.valid)))
    assert float(np.min(np.asarray(sol.rho))) >= 0.0
    acc, rej = int(sol.stats["num_accepted_steps"]), int(sol.stats["num_rejected_steps"])
    assert rej <= 0.01 * acc


def test_courant_steps_at_courant_two_reject_their_negative_candidates():
    """At courant = 2, the largest ContinuumSetup allows, point 6 under C×3 proposes a few
    steps whose densities dip below zero. The fit model wraps the Courant controller in
    continuum.NonNegative, which rejects them (measured: 3 of 642 steps; at the default
    courant = 0.5, none of 2,020), so the saved densities stay >= 0. Mutant: the Courant
    path of jaxnodule/_fit/_model.py without NonNegative. It accepts those steps, and the
    solve counts 0 rejections in 637 steps (measured)."""
    sol = F.simulate_condition(HARD, {**HARD_OV, **WINDOWS[1]}, SETUP._replace(courant=2.0))
    assert bool(np.all(np.asarray(sol.valid)))
    assert float(np.min(np.asarray(sol.rho))) >= 0.0
    assert int(sol.stats["num_rejected_steps"]) >= 1


def test_courant_gradient_is_the_derivative_of_the_converged_rates():
    """The reverse-mode Jacobian of the two windows' rates in log (F*, α, C), with the
    Courant step sizes held fixed, against central differences (h = 1e-4) of PID
    solves at rtol 1e-9: each entry within 2e-3 (measured 1.1e-3 at most with the default
    cap courant_dt_max = 0.02, 2.5e-4 with 0.05). With courant_dt_max = 0.25 the late
    window's derivative in C moves by 0.7 % (0.936 against 0.930) and fails; NaN
    Jacobians (a rejection by a NaN vector field) fail too."""
    names = ("F_star", "alpha", "C")
    lv = jnp.log(jnp.asarray([EASY[n] for n in names]))

    def rates(z, setup):
        th = {n: jnp.exp(z[i]) for i, n in enumerate(names)}
        return F.continuum_rates(th, list(WINDOWS), setup, throw=False)

    jac = np.asarray(jax.jacrev(lambda z: rates(z, SETUP))(lv))
    ref_setup = SETUP._replace(**PID)
    h = 1e-4
    fd = np.stack(
        [
            (
                np.asarray(rates(lv.at[i].add(h), ref_setup))
                - np.asarray(rates(lv.at[i].add(-h), ref_setup))
            )
            / (2 * h)
            for i in range(3)
        ],
        axis=1,
    )
    assert np.all(np.isfinite(jac))
    np.testing.assert_allclose(jac, fd, rtol=2e-3)  # every entry is O(1), none near 0


def test_courant_controller_names_a_bad_setting():
    with pytest.raises(ValueError, match="courant=0.0 must be in"):
        continuum.CourantController(courant=0.0)
    with pytest.raises(ValueError, match="growth=1.0 must be > 1"):
        continuum.CourantController(growth=1.0)
    with pytest.raises(F.FitError, match="courant=3.0 must be in"):
        F.ContinuumSetup(courant=3.0).validate()


def test_pid_steps_have_a_finite_jacobian_where_they_reject_negative_densities():
    """dt=None (PID, rtol 1e-6) at point 6 under C×3 rejects a third of its steps, many
    for negative densities. continuum.NonNegative rejects those without NaNs; with
    solve's NaN-based reject_negative the reverse-mode Jacobian was NaN (the mutant).
    The Jacobian must be finite and within 5 % of the Courant one (measured: 1.6 % from
    converged central differences, the Courant one 3.3 %)."""
    names = ("F_star", "alpha", "C")
    lv = jnp.log(jnp.asarray([HARD[n] for n in names]))
    ovs = [{**HARD_OV, **w} for w in WINDOWS]

    def jac(setup):
        def rates(z):
            th = {n: jnp.exp(z[i]) for i, n in enumerate(names)}
            return F.continuum_rates(th, ovs, setup, throw=False)

        return np.asarray(jax.jacrev(rates)(lv))

    pid = jac(SETUP._replace(dt=None))
    assert np.all(np.isfinite(pid))
    np.testing.assert_allclose(pid, jac(SETUP), rtol=0.05)
