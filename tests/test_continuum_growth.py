"""Growth rates measured from diffrax simulations against the analytic relations."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import continuum as cm

cm.limit_blas_threads(1)

PPW = cm.DEFAULT_POINTS_PER_WAVELENGTH

CASES = {
    # (params, wavenumbers): each spans >= 3 decades.
    "bridge": (dict(), [1e-3, 1e-1, 1e1, 1e3]),
    "stiff": (dict(E=1e3, C=1.0, alpha=1.0, rho0=2.0), [1e-3, 1e-1, 1e1, 1e2]),
    "weak": (dict(F_star=1e-3), [1e-3, 1e-1, 1e1, 1e3]),
}


def _dx(q, ppw=PPW):
    return 2 * np.pi / (np.asarray(q) * ppw)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CASES))
def test_numeric_matches_semi_discrete_and_continuous(name):
    kw, q = CASES[name]
    p = cm.MaxwellParams(**kw)
    q = np.asarray(q)
    sp, sm = cm.measure_growth_rates(q, p)
    hp, hm = cm.semi_discrete_dispersion_relation(q, p, _dx(q))
    cp, cmi = cm.dispersion_relation(q, p)
    np.testing.assert_allclose(np.asarray(sp), np.asarray(hp), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(sm), np.asarray(hm), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(sp), np.asarray(cp), rtol=1e-3)
    np.testing.assert_allclose(np.asarray(sm), np.asarray(cmi), rtol=1e-3)
    assert np.all(np.asarray(sp) > 0) and np.all(np.asarray(sm) < 0)


@pytest.mark.slow
def test_regularised_model_numeric_matches_extended_relation():
    # Diffusion (cut-off near q ≈ 1.3) and a saturating law together; q on both sides
    # of the cut-off, so the measured s+ changes sign.
    p = cm.MaxwellParams(D_rho=0.05, stress_law=cm.SaturatingStress(1.5))
    q = np.array([1e-2, 0.3, 3.0, 30.0])
    sp, sm = cm.measure_growth_rates(q, p)
    hp, hm = cm.semi_discrete_dispersion_relation(q, p, _dx(q))
    assert np.asarray(hp)[0] > 0 and np.asarray(hp)[-1] < 0
    np.testing.assert_allclose(np.asarray(sp), np.asarray(hp), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(sm), np.asarray(hm), rtol=1e-6)
    cp, cmi = cm.dispersion_relation(q, p)
    np.testing.assert_allclose(np.asarray(sp), np.asarray(cp), rtol=1e-3)
    np.testing.assert_allclose(np.asarray(sm), np.asarray(cmi), rtol=1e-3)


@pytest.mark.slow
def test_noflux_growth_rates():
    p = cm.MaxwellParams(E=3.0, alpha=2.0)
    q = np.array([1e-2, 1.0, 1e2])
    sp, sm = cm.measure_growth_rates(q, p, bc="noflux")
    hp, hm = cm.semi_discrete_dispersion_relation(q, p, _dx(q))
    np.testing.assert_allclose(np.asarray(sp), np.asarray(hp), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(sm), np.asarray(hm), rtol=1e-6)


@pytest.mark.slow
def test_finite_amplitude_nonlinear_runs_agree_to_order_amplitude():
    p = cm.MaxwellParams()
    q = np.array([0.5])
    sp, sm = cm.measure_growth_rates(q, p, amplitude=1e-6, solver="tsit5")
    hp, hm = cm.semi_discrete_dispersion_relation(q, p, _dx(q))
    np.testing.assert_allclose(np.asarray(sp), np.asarray(hp), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(sm), np.asarray(hm), rtol=1e-5)


@pytest.mark.slow
def test_spatial_convergence_order_of_growth_rates():
    # q = 0.5 is non-stiff at these resolutions, so the cheaper explicit solver is used.
    p = cm.MaxwellParams()
    q = np.array([0.5])
    ppws = [8, 16, 32]
    cp, cmi = (np.asarray(a) for a in cm.dispersion_relation(q, p))
    err_p, err_m = [], []
    for ppw in ppws:
        sp, sm = cm.measure_growth_rates(q, p, points_per_wavelength=ppw, solver="tsit5")
        err_p.append(abs(float(sp[0]) / cp[0] - 1))
        err_m.append(abs(float(sm[0]) / cmi[0] - 1))
    log_dx = np.log(2 * np.pi / (q[0] * np.asarray(ppws, float)))
    for err in (err_p, err_m):
        order = np.polyfit(log_dx, np.log(err), 1)[0]
        assert 1.8 <= order <= 2.2, order


@pytest.mark.slow
def test_gradients_of_measured_rates_match_finite_differences():
    p = cm.MaxwellParams()
    q = jnp.array([0.7])
    names = ("E", "C", "alpha", "F_star")
    x0 = jnp.array([float(getattr(p, n)) for n in names])

    def f(x):
        pp = p.replace(**{n: x[i] for i, n in enumerate(names)})
        sp, sm = cm.measure_growth_rates(
            q, pp, points_per_wavelength=16, solver="tsit5", rtol=1e-11
        )
        return jnp.stack([sp[0], sm[0]])

    J = np.asarray(jax.jacrev(f)(x0))
    for i in range(len(names)):
        h = 1e-4 * float(x0[i])
        e = jnp.zeros(4).at[i].set(h)
        fd = (np.asarray(f(x0 + e)) - np.asarray(f(x0 - e))) / (2 * h)
        np.testing.assert_allclose(J[:, i], fd, rtol=2e-5, atol=1e-9)
    # The measured derivative is also the derivative of the semi-discrete relation.
    g = jax.jacrev(
        lambda x: jnp.stack(
            cm.semi_discrete_dispersion_relation(
                q[0], p.replace(**{n: x[i] for i, n in enumerate(names)}), 2 * np.pi / (0.7 * 16)
            )
        )
    )(x0)
    np.testing.assert_allclose(J, np.asarray(g), rtol=1e-5, atol=1e-9)


def test_growth_input_validation():
    p = cm.MaxwellParams()
    with pytest.raises(ValueError, match="q="):
        cm.measure_growth_rates(np.array([-1.0]), p)
    with pytest.raises(ValueError, match="points_per_wavelength"):
        cm.measure_growth_rates(np.array([1.0]), p, points_per_wavelength=4)
    with pytest.raises(ValueError, match="bc="):
        cm.measure_growth_rates(np.array([1.0]), p, bc="dirichlet")
