"""Density-scaled coefficients (``MaxwellParams(coefficients="density")``).

Every cell brings its own links and its own anchor, so Ẽ(ρ) = Ẽρ/ρ0 and α̃(ρ) = α̃ρ/ρ0.
An aggregate on empty substrate then moves against its own cells' drag only; with the
paper's constant coefficients the empty background has the aggregate's modulus and
drag. The checks, each against a formula written here and not taken from the code:

* the face velocities are the solution of the operator written out in numpy (both
  boundary conditions, with and without the spring), which catches index slips in the
  variable-coefficient (cyclic) tridiagonal solve;
* the linearisation about the uniform state is unchanged: the simulated modes follow the
  semi-discrete dispersion relation;
* the overdamped virial identity of a free band, d Var(x)/dt = −(2ρ0/(α̃M)) ∫σ dx,
  which holds when the drag is per cell; the uniform-coefficient model breaks it by the
  background's share of the stress balance.

(The extent of the empty substrate is not a test: a band's rates in a 200 and a 300 µm
domain agree to 5e-6 with either coefficients, since the phantom medium acts within a
screening length of the edges.)
"""

import jax
import numpy as np
import pytest

import continuum as cm

cm.limit_blas_threads(1)


def _written_velocity(rho, sigma, p, n, length, bc):
    """Face velocities from the equations in continuum/_discretise.py, assembled densely."""
    dx = length / n
    E, C, al, r0 = float(p.E), float(p.C), float(p.alpha), float(p.rho0)
    floor = p.density_floor * r0
    relax = C * (sigma - np.asarray(p.sigma_star(rho)))
    e_cell = E * np.maximum(rho, floor) / r0
    faces = range(n) if bc == "periodic" else range(1, n)
    idx = {f: k for k, f in enumerate(faces)}
    A = np.zeros((len(idx), len(idx)))
    b = np.zeros(len(idx))
    for f in faces:
        left, right = (f - 1) % n, f % n
        rf = max(0.5 * (rho[left] + rho[right]), floor)
        k = idx[f]
        b[k] = (sigma[right] - sigma[left]) * r0 / (al * rf * dx)
        A[k, k] = 1.0
        if p.k0 is None:
            continue
        k0 = float(p.k0)
        b[k] -= (relax[right] - relax[left]) / (k0 * rf * dx)
        c = 1.0 / (k0 * rf * dx**2)
        # −c [Ẽ_right (v_{f+1} − v_f) − Ẽ_left (v_f − v_{f−1})]
        A[k, k] += c * (e_cell[right] + e_cell[left])
        for g, w in (((f + 1), e_cell[right]), ((f - 1), e_cell[left])):
            g = g % n if bc == "periodic" else g
            if g in idx:  # no-flux walls (faces 0 and N) have v = 0
                A[k, idx[g]] -= c * w
    v = np.linalg.solve(A, b)
    out = np.zeros(n + 1)
    for f, k in idx.items():
        out[f] = v[k]
    if bc == "periodic":
        out[n] = out[0]
    return out


@pytest.mark.parametrize("bc", ["noflux", "periodic"])
@pytest.mark.parametrize("k0", [None, 5.0])
def test_density_velocity_is_the_written_operator(bc, k0):
    rng = np.random.default_rng(7)
    n, length = 24, 6.0
    rho = rng.uniform(0.2, 2.0, n)
    rho[3] = rho[4] = 1e-4  # cells 3, 4 and the face between them below the floor
    sigma = rng.normal(0.0, 1.0, n)
    p = cm.MaxwellParams(
        k0=k0, coefficients="density", stress_law=cm.SaturatingStress(1.5), rho0=0.8
    )
    grid = cm.Grid(n, length, bc=bc)
    got = np.asarray(cm.velocity(jax.numpy.asarray(rho), jax.numpy.asarray(sigma), p, grid))
    want = _written_velocity(rho, sigma, p, n, length, bc)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)
    # the stress equation: dσ/dt = Ẽ max(ρ, floor)/ρ0 (v_{f+1} − v_f)/dx − C̃(σ − σ*(ρ))
    _, dsig = cm.rhs(0.0, (jax.numpy.asarray(rho), jax.numpy.asarray(sigma)), (p, grid))
    e_cell = float(p.E) * np.maximum(rho, p.density_floor * float(p.rho0)) / float(p.rho0)
    relax = float(p.C) * (sigma - np.asarray(p.sigma_star(rho)))
    want_ds = e_cell * np.diff(want) / (length / n) - relax
    np.testing.assert_allclose(np.asarray(dsig), want_ds, rtol=1e-9, atol=1e-10)
    # at uniform density it is the uniform-coefficient velocity
    flat = np.full(n, float(p.rho0))
    u = p.replace(coefficients="uniform")
    np.testing.assert_allclose(
        np.asarray(cm.velocity(flat, sigma, p, grid)),
        np.asarray(cm.velocity(flat, sigma, u, grid)),
        rtol=1e-10,
        atol=1e-12,
    )


@pytest.mark.parametrize("k0", [None, 5.0])
def test_density_coefficients_keep_the_dispersion_relation(k0):
    """About the uniform state every scaled term multiplies v, ∂σ or σ − σ* = 0, so the
    simulated modes follow the semi-discrete relation of the constant coefficients
    (rtol 1e-6, the measurement's own precision)."""
    p = cm.MaxwellParams(k0=k0, coefficients="density")
    q = np.array([0.3, 1.5])
    sp, sm = cm.measure_growth_rates(q, p, solver="tsit5")
    dx = 2 * np.pi / (q * cm.DEFAULT_POINTS_PER_WAVELENGTH)
    hp, hm = cm.semi_discrete_dispersion_relation(q, p.replace(coefficients="uniform"), dx)
    np.testing.assert_allclose(np.asarray(sp), np.asarray(hp), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(sm), np.asarray(hm), rtol=1e-6)


def _band(n, length, width=6.0, edge=0.2, bg=1e-3):
    x = (np.arange(n) + 0.5) * length / n
    bump = 0.5 * (
        np.tanh((x - 0.5 * (length - width)) / edge) - np.tanh((x - 0.5 * (length + width)) / edge)
    )
    return x, bg + (1 - bg) * bump


def _virial_terms(coefficients):
    """(d Var x/dt measured, −(2ρ0/(α̃M)) ∫σ dx) at t = 2, 4, 6 for a quasi-static band."""
    n, length = 256, 20.0
    x, rho = _band(n, length, edge=1.0)
    # a floor below the background, so that every cell moves at its own drag
    p = cm.MaxwellParams(coefficients=coefficients, density_floor=1e-5)
    h = 1e-3
    ts = np.array([t + d for t in (2.0, 4.0, 6.0) for d in (-h, 0.0, h)])
    sol = cm.solve(
        p,
        rho,
        0.0 * rho,
        t_end=6.0 + h,
        length=length,
        bc="noflux",
        ts=ts,
        solver="tsit5",
        rtol=1e-10,
        atol=1e-12,
    )
    r, s = np.asarray(sol.rho), np.asarray(sol.sigma)
    dx = length / n
    mass = r.sum(1) * dx
    mean = (r * x).sum(1) * dx / mass
    var = (r * (x - mean[:, None]) ** 2).sum(1) * dx / mass
    measured = (var[2::3] - var[0::3]) / (2 * h)
    predicted = -2.0 * float(p.rho0) * s[1::3].sum(1) * dx / (float(p.alpha) * mass[1::3])
    return measured, predicted


def test_free_band_obeys_the_virial_identity():
    """A free band in the quasi-static model: d Var x/dt = 2⟨x v⟩ and ρv = (ρ0/α̃)∂σ/∂x
    (the drag is per cell), so by parts d Var x/dt = −(2ρ0/(α̃M)) ∫σ dx. It holds to
    the upwind reconstruction's error, O(dx) at the edges: measured −0.5 to −0.8 % at
    256 cells (−0.5 to −0.6 % at 512; −1.3 to −2.4 % for an edge of 0.2 instead of 1).
    With the constant coefficients the background's stress gradient moves no cells and
    the band works against the background's tension: the identity fails by 67-69 %."""
    measured, predicted = _virial_terms("density")
    np.testing.assert_allclose(measured, predicted, rtol=0.02)
    m_u, p_u = _virial_terms("uniform")
    assert np.all(np.abs(m_u / p_u - 1) > 0.3)


def test_matched_aggregate_reproduces_the_particle_patch_out_of_sample():
    """The continuum route with ``MATCHED_SETUP`` and ``CALIBRATED_BRIDGE`` at the
    defaults against the particle patch's rates, 20.55 ± 0.23 and 15.45 ± 0.23 µm/h over
    0–0.5 h and 0.5–2 h (exact mode, 16 seeds 900,000–900,015; docs/fitting.md). Neither
    those seeds nor this θ entered the calibration (its 9 points are the L9 design around
    the defaults), so this is a held-out check. Measured: 20.52 and 15.11. Tolerance
    10 %: the particle errors (1.5 %) and the calibration's spread at an unseen point.
    Constant coefficients give 10.9 and 12.0 with this bridge (8.7 and 9.3 with the
    measured one), the measured bridge without calibration 16.7 and 13.1: all fail."""
    import jaxnodule as jn
    from jaxnodule.internal import continuum_rate

    su = jn.MATCHED_SETUP._replace(bridge=jn.CALIBRATED_BRIDGE)
    got = [float(continuum_rate(None, {"t0_h": a, "t1_h": b}, su)) for a, b in ((0, 0.5), (0.5, 2))]
    np.testing.assert_allclose(got, [20.55, 15.45], rtol=0.10)


def test_density_coefficients_are_checked():
    with pytest.raises(ValueError, match="coefficients='local' is not one of"):
        cm.MaxwellParams(coefficients="local")
    with pytest.raises(ValueError, match="density_floor=0.0 must lie in"):
        cm.MaxwellParams(coefficients="density", density_floor=0.0)
    with pytest.raises(ValueError, match="density_floor='a' must lie in"):
        cm.MaxwellParams(coefficients="density", density_floor="a")
    grid = cm.Grid(16, 4.0)
    with pytest.raises(ValueError, match="must end in the grid's 16 cells"):
        cm.velocity(np.ones(15), np.ones(15), cm.MaxwellParams(), grid)
    p = cm.MaxwellParams(coefficients="density")
    rho = 1.0 + 0.01 * np.cos(np.linspace(0, 2 * np.pi, 32, endpoint=False))
    with pytest.raises(ValueError, match="coefficients='density' needs a non-IMEX solver"):
        cm.solve(p, rho, 2.0 * rho, t_end=0.1, length=10.0, solver="kencarp4")
