"""Method-of-lines solver: conservation, positivity, concentration detection, gradients."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import continuum as cm

cm.limit_blas_threads(1)

L = 2 * np.pi


def _x(n, length=L):
    return (np.arange(n) + 0.5) * length / n


@pytest.mark.parametrize("bc", ["periodic", "noflux"])
def test_mass_conserved_to_rounding_and_density_positive(bc):
    n = 64
    x = _x(n)
    # Compactly supported bump: half the domain starts empty, so positivity is tested
    # where it is hardest (ρ = 0 next to steep fronts).
    rho0 = np.where(np.abs(x - 2.0) < 1.0, 2.0 * np.cos(0.5 * np.pi * (x - 2.0)) ** 2, 0.0)
    sol = cm.solve(
        cm.MaxwellParams(), rho0, None, 3.0, bc=bc, solver="tsit5", n_save=11, rho_cap=1e3
    )
    m = np.asarray(sol.mass)
    assert abs(m[0] - rho0.sum() * L / n) <= 1e-14 * m[0]
    assert np.max(np.abs(m / m[0] - 1)) <= 1e-12
    assert float(jnp.min(sol.rho)) >= 0.0
    assert not sol.report.stopped_early
    # Something happened: the material moved.
    assert np.max(np.abs(np.asarray(sol.rho[-1]) - rho0)) > 1e-2


def test_noflux_walls_have_zero_velocity():
    n = 32
    rho0 = 1 + 0.2 * np.cos(np.pi * _x(n) / L)
    sol = cm.solve(cm.MaxwellParams(), rho0, None, 1.0, bc="noflux", solver="tsit5", n_save=3)
    assert np.all(np.asarray(sol.v[:, 0]) == 0) and np.all(np.asarray(sol.v[:, -1]) == 0)
    assert sol.v.shape == (3, n + 1) and sol.rho.shape == (3, n) and sol.x.shape == (n,)


@pytest.mark.slow
def test_concentration_from_noise_is_detected_without_nan():
    n = 128
    rng = np.random.default_rng(1)
    rho0 = 1 + 0.01 * rng.standard_normal(n)
    t_end = 500.0
    sol = cm.solve(
        cm.MaxwellParams(), rho0, None, t_end, solver="kvaerno5", n_save=101, rho_cap=10.0
    )
    rep = sol.report
    assert rep.concentrated and rep.reason.startswith("density cap")
    t_stop = float(rep.t_stop)
    assert 0 < t_stop < t_end
    assert float(rep.rho_max) >= float(rep.rho_cap) == 10.0
    # The reported position is where the final density peaks.
    assert float(rep.x_peak) == pytest.approx(float(sol.x[jnp.argmax(sol.rho_final)]))
    assert "stopped at t=" in str(rep) and "D_rho" in str(rep)
    for arr in (sol.rho, sol.sigma, sol.v, sol.mass):
        assert bool(jnp.all(jnp.isfinite(arr)))
    valid = np.asarray(sol.valid)
    ts = np.asarray(sol.ts)
    assert valid[0] and not valid[-1] and np.all(valid == (ts <= t_stop))
    assert np.max(np.abs(np.asarray(sol.mass) / float(sol.mass[0]) - 1)) <= 1e-12
    assert float(jnp.min(sol.rho)) >= 0.0


@pytest.mark.slow
def test_diffusion_regularises_when_switched_on():
    # Dα̃ > σ*'ρ0: every mode decays (docs/continuum.md), so the same noise relaxes.
    n = 64
    rho0 = 1 + 0.05 * np.random.default_rng(2).standard_normal(n)
    p = cm.MaxwellParams(D_rho=0.3)
    sol = cm.solve(p, rho0, None, 50.0, n_save=3)
    assert not sol.report.stopped_early
    assert float(jnp.std(sol.rho[-1])) < 1e-3 * float(np.std(rho0))


def test_float32_solve_stays_finite_and_conservative():
    n = 32
    rho0 = (1 + 0.1 * np.cos(_x(n))).astype(np.float32)
    sol = cm.solve(
        cm.MaxwellParams().astype(jnp.float32),
        rho0,
        None,
        2.0,
        solver="tsit5",
        rtol=1e-4,
        atol=1e-6,
    )
    assert sol.rho.dtype == jnp.float32
    assert bool(jnp.all(jnp.isfinite(sol.rho)))
    m = np.asarray(sol.mass, np.float64)
    assert np.max(np.abs(m / m[0] - 1)) < 1e-5


@pytest.mark.slow
def test_solver_choices_agree():
    n = 32
    rho0 = 1 + 0.1 * np.cos(_x(n))
    p = cm.MaxwellParams()
    a = cm.solve(p, rho0, None, 3.0, solver="tsit5", rtol=1e-8, atol=1e-11, n_save=2)
    b = cm.solve(p, rho0, None, 3.0, solver="kvaerno5", rtol=1e-8, atol=1e-11, n_save=2)
    np.testing.assert_allclose(np.asarray(b.rho[-1]), np.asarray(a.rho[-1]), rtol=1e-6)
    # A user-supplied diffrax solver and controller.
    c = cm.solve(
        p,
        rho0,
        None,
        3.0,
        solver=diffrax.Dopri5(),
        stepsize_controller=diffrax.PIDController(rtol=1e-8, atol=1e-11),
        n_save=2,
    )
    np.testing.assert_allclose(np.asarray(c.rho[-1]), np.asarray(a.rho[-1]), rtol=1e-6)


@pytest.mark.slow
def test_nonlinear_spatial_convergence_order():
    # Smooth nonlinear evolution (before concentration) against a fine-grid reference.
    p = cm.MaxwellParams()

    def cell_avg(n):
        dx = L / n
        xl = np.arange(n) * dx
        return 1 + 0.3 * (np.sin(xl + dx) - np.sin(xl)) / dx

    T = 2.0
    ref_n = 256

    def final(n):
        sol = cm.solve(p, cell_avg(n), None, T, solver="tsit5", rtol=1e-10, atol=1e-12, n_save=2)
        return np.asarray(sol.rho[-1])

    ref = final(ref_n)
    ns = [16, 32, 64]
    errs = [np.mean(np.abs(final(n) - ref.reshape(n, -1).mean(axis=1))) for n in ns]
    order = -np.polyfit(np.log(ns), np.log(errs), 1)[0]
    # Second order in smooth regions; the minmod limiter clips at the two extrema.
    assert 1.5 <= order <= 2.3, (order, errs)


@pytest.mark.slow
def test_gradient_of_final_density_matches_finite_differences():
    n = 16
    rho0 = 1 + 0.1 * np.cos(_x(n)) + 0.05 * np.sin(2 * _x(n))
    names = ("E", "C", "alpha", "F_star")
    base = cm.MaxwellParams()
    x0 = jnp.array([float(getattr(base, k)) for k in names])
    w = jnp.asarray(np.cos(_x(n)) + 0.3)

    def f(x):
        p = base.replace(**dict(zip(names, x, strict=True)))
        sol = cm.solve(p, rho0, None, 2.0, solver="tsit5", rtol=1e-10, atol=1e-12, n_save=2)
        return jnp.dot(w, sol.rho[-1])

    g = np.asarray(jax.grad(f)(x0))
    assert np.all(np.abs(g) > 1e-6)
    for i in range(4):
        h = 1e-4 * float(x0[i])
        e = jnp.zeros(4).at[i].set(h)
        fd = (float(f(x0 + e)) - float(f(x0 - e))) / (2 * h)
        assert g[i] == pytest.approx(fd, rel=1e-5, abs=1e-9)


def test_bad_inputs_raise_clear_errors():
    p = cm.MaxwellParams()
    good = np.ones(16)
    with pytest.raises(ValueError, match="negative entries"):
        cm.solve(p, -good, None, 1.0)
    with pytest.raises(ValueError, match="too small"):
        cm.solve(p, np.ones(4), None, 1.0)
    with pytest.raises(ValueError, match="does not match"):
        cm.solve(p, good, np.ones(15), 1.0)
    with pytest.raises(ValueError, match="t_end"):
        cm.solve(p, good, None, -1.0)
    with pytest.raises(ValueError, match="bc="):
        cm.solve(p, good, None, 1.0, bc="open")
    with pytest.raises(ValueError, match="solver="):
        cm.solve(p, good, None, 1.0, solver="euler")
    with pytest.raises(ValueError, match="1D"):
        cm.solve(p, np.ones((4, 4)), None, 1.0)
    with pytest.raises(ValueError, match="non-finite"):
        cm.solve(p, np.full(16, np.nan), None, 1.0)
