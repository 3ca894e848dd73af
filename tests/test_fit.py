"""Fitting F*, α, C to contraction rates through the continuum model (jaxnodule.fit).

Cost: every diffrax program compiles once per process (about 20 s each for the gradient
and the Hessian on a 2-core machine); the fits share one tiny setup (32 cells, 13
frames) so that they reuse the compiled code.
"""

from __future__ import annotations

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import continuum
from jaxnodule import internal as F
from jaxnodule.internal import fit_main as fit_main

continuum.limit_blas_threads(1)

TRUE = {"F_star": 2.0, "alpha": 0.1, "C": 1.0 / 6.0}
# ≥ factor 3 away in every parameter.
FAR = {"F_star": 6.0, "alpha": 0.1 / 3.0, "C": 0.5}
# cfl=2 (default 1) halves the steps; still stable (limit 3.4) and self-consistent. The
# design below is written for a 100 µm band over 0-4 h (the continuum route's default
# before both routes shared DEFAULT_AGGREGATE), so the setup names that aggregate.
SETUP = F.PAPER_BAND_SETUP._replace(
    n_cells=32, n_frames=13, cfl=2.0, width_um=100.0, t0_h=0.0, t1_h=4.0
)
# Control and a 4-fold F* inhibitor, two aggregate sizes, early and late windows: the
# early windows see the tension build-up (rate 1/C̃ = F*/(C k)) that separates α from F*.
CONDITIONS = {
    "control": {},
    "Y27632": {"F_star_factor": 0.25},
    "small": {"width_um": 40.0},
    "small_Y27632": {"width_um": 40.0, "F_star_factor": 0.25},
    "early": {"t1_h": 1.0},
    "early_Y27632": {"t1_h": 1.0, "F_star_factor": 0.25},
    "onset": {"t1_h": 0.5},
    "late": {"t0_h": 2.0, "t1_h": 6.0},
}
REL_ERR = 0.02


@pytest.fixture(scope="module")
def true_rates():
    return np.asarray(F.continuum_rates(TRUE, list(CONDITIONS.values()), SETUP))


@pytest.fixture(scope="module")
def synthetic(true_rates):
    return F.rate_data(
        list(CONDITIONS), true_rates, REL_ERR * true_rates, list(CONDITIONS.values())
    )


@pytest.fixture(scope="module")
def recovered(synthetic):
    return F.fit(synthetic, init=FAR, setup=SETUP, progress=False)


# --------------------------------------------------------------------------------------
# Forward model and its gradient
# --------------------------------------------------------------------------------------


def test_gradient_matches_central_differences():
    # Constant steps: the adjoint is then the exact derivative of the discrete model (the
    # default adaptive steps differ from finite differences by ~0.2 %, docs/fitting.md).
    setup = F.PAPER_BAND_SETUP._replace(n_cells=32, n_frames=9, t1_h=2.0, dt=0.05)

    def rate(z):
        th = dict(zip(("F_star", "alpha", "C"), jnp.exp(z), strict=True))
        return F.continuum_rate(th, {"F_star_factor": 0.5}, setup)

    vg = jax.jit(jax.value_and_grad(rate))
    z = jnp.log(jnp.asarray([2.0, 0.1, 1.0 / 6.0]))
    value, grad = vg(z)
    assert 0.5 < float(value) < 20.0
    h = 1e-4
    fd = []
    for i in range(3):
        e = jnp.zeros(3).at[i].set(h)
        fd.append((float(vg(z + e)[0]) - float(vg(z - e)[0])) / (2 * h))
    np.testing.assert_allclose(np.asarray(grad), fd, rtol=1e-4)
    assert np.all(np.asarray(grad) > 0)  # faster contraction with larger F*, α, C


def test_rates_depend_on_conditions(true_rates):
    r = dict(zip(CONDITIONS, true_rates, strict=True))
    assert all(v > 0 for v in r.values())
    assert r["Y27632"] < 0.5 * r["control"]  # lower tension contracts more slowly
    assert r["onset"] < r["early"] < r["control"]  # the tension builds up first


# --------------------------------------------------------------------------------------
# Data files
# --------------------------------------------------------------------------------------

GOOD = """# measured 2024
condition,rate,error,F_star_factor,width_um
control,7.9,0.4,,100
Y27632, 2.1 ,0.3,0.25,100

small,8.0,0.5,,40
"""


def test_read_rates_csv(tmp_path):
    p = tmp_path / "rates.csv"
    p.write_text(GOOD, encoding="utf-8")
    d = F.read_rates_csv(p)
    assert d.condition == ("control", "Y27632", "small")
    np.testing.assert_allclose(d.rate, [7.9, 2.1, 8.0])
    np.testing.assert_allclose(d.error, [0.4, 0.3, 0.5])
    assert d.overrides == (
        {"width_um": 100.0},
        {"F_star_factor": 0.25, "width_um": 100.0},
        {"width_um": 40.0},
    )
    assert d.n == 3


@pytest.mark.parametrize(
    "text, match",
    [
        ("", "empty file"),
        ("# only a comment\n\n", "empty file"),
        ("condition,rate,error\n", "no data rows"),
        ("condition,rate\nctrl,1\n", "missing column 'error'"),
        ("cond,rate,error\nctrl,1,0.1\n", "missing column 'condition'"),
        ("condition,rate,error\nctrl,fast,0.1\n", r"line 2, column 'rate': 'fast' is not a number"),
        ("condition,rate,error\nctrl,nan,0.1\n", r"column 'rate': value is NaN"),
        ("condition,rate,error\nctrl,1,inf\n", r"column 'error': 'inf' is not finite"),
        ("condition,rate,error\nctrl,1,0\n", r"column 'error': '0' must be > 0"),
        ("condition,rate,error\nctrl,1,-0.2\n", r"must be > 0"),
        ("condition,rate,error,Fstar\nctrl,1,0.1,2\n", r"unknown column 'Fstar'.*'F_star'"),
        ("condition,rate,error,colour\nctrl,1,0.1,red\n", "unknown column 'colour'"),
        ("condition,rate,error\nctrl,1,0.1\nctrl,2,0.1\n", "duplicate condition 'ctrl'"),
        ("condition,rate,error\nctrl,1\n", "2 fields but the header has 3"),
        ("condition,rate,error\n,1,0.1\n", "column 'condition': empty"),
        (
            "condition,rate,error,F_star,F_star_factor\nx,1,0.1,2,0.5\n",
            "both 'F_star' and 'F_star_factor'",
        ),
        ("condition,rate,error,F_star_factor\nx,1,0.1,0\n", "F_star_factor=0.0 must be > 0"),
        ("condition,rate,error,t0_h,t1_h\nx,1,0.1,2,1\n", "t1_h=1.0 must be larger than t0_h"),
        ("condition,rate,error,rate\nx,1,0.1,2\n", "column 'rate' appears twice"),
        ("condition,rate,error\nx,1,0.1\x00\n", "NUL"),
    ],
)
def test_csv_validation(text, match):
    with pytest.raises(F.FitError, match=match):
        F.parse_rates_csv(text, source="rates.csv")


def test_csv_file_errors(tmp_path):
    with pytest.raises(F.FitError, match="does not exist"):
        F.read_rates_csv(tmp_path / "missing.csv")
    p = tmp_path / "latin1.csv"
    p.write_bytes("condition,rate,error\nkontrolle\xe9,1,0.1\n".encode("latin-1"))
    with pytest.raises(F.FitError, match="not UTF-8"):
        F.read_rates_csv(p)


_CSV_ALPHABET = st.sampled_from(list(',\n"# .-+_eE0123456789abcrtFsalphCkwidthumfctor\x00é'))


@settings(max_examples=50, deadline=None)
@given(
    st.one_of(
        st.text(max_size=200),
        st.text(_CSV_ALPHABET, max_size=200),
        st.text(_CSV_ALPHABET, max_size=120).map(lambda t: "condition,rate,error\n" + t),
        st.text(_CSV_ALPHABET, max_size=120).map(
            lambda t: "condition,rate,error,F_star_factor,t0_h,t1_h\n" + t
        ),
    )
)
def test_fuzz_parse_rates_csv(text):
    try:
        d = F.parse_rates_csv(text)
    except F.FitError:
        return
    assert d.n >= 1
    assert np.all(np.isfinite(d.rate)) and np.all(d.error > 0)
    assert len(set(d.condition)) == d.n


def test_rate_data_validation():
    with pytest.raises(F.FitError, match="same length"):
        F.rate_data(["a", "b"], [1.0], [0.1])
    with pytest.raises(F.FitError, match="error=0.0 must be a finite number > 0"):
        F.rate_data(["a"], [1.0], [0.0])
    with pytest.raises(F.FitError, match="unknown override 'F_star_fac'"):
        F.rate_data(["a"], [1.0], [0.1], [{"F_star_fac": 0.5}])


def test_rates_from_images(tmp_path):
    from jaxnodule import Kymograph, save_kymograph

    # A bright band 80 µm wide shrinking at 6 µm/h (3 µm/h per edge), 2 µm pixels.
    t_h = np.arange(25) / 6.0
    x = np.arange(100) * 2.0 + 1.0
    half = 40.0 - 3.0 * t_h[:, None]
    data = 1.0 / (1.0 + np.exp((np.abs(x[None, :] - 100.0) - half) / 1.5))
    path = save_kymograph(Kymograph(data, t_h, x), tmp_path / "agg.png")
    d = F.rates_from_images([path])
    assert d.condition == ("agg",)
    assert d.rate[0] == pytest.approx(6.0, rel=0.05)
    assert d.error[0] >= 0.02 * d.rate[0]
    assert d.overrides[0]["width_um"] == pytest.approx(80.0, abs=4.0)
    assert d.overrides[0]["t0_h"] == pytest.approx(0.0)
    assert d.overrides[0]["t1_h"] == pytest.approx(4.0)
    with pytest.raises(F.FitError, match="does not exist"):
        F.rates_from_images([tmp_path / "nope.png"])


# --------------------------------------------------------------------------------------
# Fitting
# --------------------------------------------------------------------------------------


def test_fit_recovers_parameters_from_far_start(recovered):
    res = recovered
    assert res.converged, res.message
    for n, v in TRUE.items():
        assert res.values[n] == pytest.approx(v, rel=0.10), n
        assert res.values[n] == pytest.approx(v, rel=1e-3), n  # noise-free: essentially exact
    assert res.values["k"] == 10.0 and res.fixed == {"k": 10.0}
    assert res.chi2 < 1e-4
    assert res.n_evals >= res.n_steps > 3
    assert res.loss_history[-1] < 1e-6 * res.loss_history[0]
    # With 2 % errors these 8 conditions determine every parameter to better than 10 %.
    for n in TRUE:
        assert 0 < res.stderr_log[n] < 0.10, (n, res.stderr_log[n])
    np.testing.assert_allclose(res.corr, res.corr.T)
    assert np.all(np.abs(res.corr) <= 1 + 1e-9)
    assert "F_star" in res.summary() and "identified combinations" in res.summary()


def test_laplace_hessian_matches_finite_differences(recovered, synthetic):
    # Central differences of the compiled adjoint gradient vs the exact (forward-over-
    # forward) Hessian used for the Laplace approximation.
    vg, _ = F._continuum_fns(SETUP, (0, 1, 2))
    tab = F._table_arrays(F._cond_table(synthetic.overrides, SETUP))
    u = jnp.log(jnp.asarray([recovered.values[n] for n in F.MODEL_NAMES]))
    args = (u, tab, jnp.asarray(synthetic.rate), jnp.asarray(synthetic.error))
    z = u[:3]
    h = 1e-3
    cols = []
    for i in range(3):
        e = jnp.zeros(3).at[i].set(h)
        cols.append((np.asarray(vg(z + e, *args)[1]) - np.asarray(vg(z - e, *args)[1])) / (2 * h))
    H_fd = np.stack(cols, axis=1)
    scale = np.sqrt(np.outer(np.diag(recovered.hessian), np.diag(recovered.hessian)))
    np.testing.assert_allclose(recovered.hessian / scale, H_fd / scale, atol=2e-2)
    # The best-identified combination is the common scale of all three parameters.
    top = recovered.identifiability.eigvecs[:, -1]
    assert np.all(top * np.sign(top[0]) > 0.1)


def _rate_jacobian(values, h=1e-5):
    """(M, 3) ∂ rate / ∂ log θ by central differences of :func:`continuum_rates` (not the
    fit's own derivative code)."""
    cols = []
    for n in TRUE:
        up = {**values, n: values[n] * math.exp(h)}
        dn = {**values, n: values[n] * math.exp(-h)}
        r_up = np.asarray(F.continuum_rates(up, list(CONDITIONS.values()), SETUP))
        r_dn = np.asarray(F.continuum_rates(dn, list(CONDITIONS.values()), SETUP))
        cols.append((r_up - r_dn) / (2 * h))
    return np.stack(cols, axis=1)


def test_laplace_hessian_is_the_full_hessian_where_residuals_are_large(synthetic, true_rates):
    """At a poor optimum the reported Hessian must include the residual-curvature term.

    Data: the true rates plus 8× the stated 2 % errors of Gaussian noise (fixed seed), as
    when the errors are underestimated; residuals are ~5 σ. There the Gauss–Newton JᵀWJ
    differs from the full Hessian by the term Σ wᵢ rᵢ ∇²mᵢ (measured: by 2.7 % of the
    largest entry). Reference: central differences of the loss gradient at the fit's
    optimum, step 1e-5 in log θ. The step must be that small: the loss is smooth only
    piecewise (at 1e-3 the differences were off by 48 % in the C column, at 1e-4 by 6 %;
    at 3e-6 to 3e-5 they agree with the Hessian to 2e-9). Mutant it catches: a
    Gauss–Newton-only Hessian (asserted > 100× the tolerance away, so it cannot pass); the
    old check sat at the noise-free optimum, where the two are equal, with atol 2e-2.
    """
    noise = np.random.default_rng(1).normal(size=true_rates.shape)
    d = synthetic._replace(rate=true_rates + 8.0 * synthetic.error * noise)
    res = F.fit(d, init=TRUE, setup=SETUP, progress=False)
    assert res.converged, res.message
    assert res.chi2 > 20 * res.dof  # the residuals are large, as intended
    vg, _ = F._continuum_fns(SETUP, (0, 1, 2))
    tab = F._table_arrays(F._cond_table(d.overrides, SETUP))
    u = jnp.log(jnp.asarray([res.values[n] for n in F.MODEL_NAMES]))
    args = (u, tab, jnp.asarray(d.rate), jnp.asarray(d.error))
    h = 1e-5
    cols = []
    for i in range(3):
        e = jnp.zeros(3).at[i].set(h)
        g_up = np.asarray(vg(u[:3] + e, *args)[1])
        g_dn = np.asarray(vg(u[:3] - e, *args)[1])
        cols.append((g_up - g_dn) / (2 * h))
    H_fd = np.stack(cols, axis=1)
    J = _rate_jacobian(res.values)
    H_gn = J.T @ (J / np.square(d.error)[:, None])
    scale = np.sqrt(np.outer(np.diag(H_fd), np.diag(H_fd)))
    tol = 1e-6
    np.testing.assert_allclose(res.hessian / scale, H_fd / scale, atol=tol)
    assert np.abs(H_gn - H_fd).max() / scale.max() > 100 * tol


def test_laplace_covariance_matches_the_spread_of_noisy_fits(synthetic, true_rates):
    """Eight replicate data sets with Gaussian noise of the stated errors, each fitted.

    Statistic: Q = Σ_r δ_rᵀ Σ⁻¹ δ_r over replicates, δ_r the fitted minus true
    log-parameters and Σ the *reported* covariance (``cov_log``). If Σ is right, Q ~
    χ²(8 × 3) (the correlations between parameters are in Σ, so the 24 terms are
    independent). Acceptance: the two-sided 1e-4 quantiles of χ²(24). Mutant it catches:
    standard errors half their true size (Q ≈ 4 χ²(24), mean 96 against the bound 56,
    never passes); the old check, an RMS z-score in [0.4, 2.5] over 4 replicates, let
    errors be 2.5× off either way.
    """
    from scipy.stats import chi2

    rng = np.random.default_rng(0)
    u_true = np.log([TRUE[n] for n in TRUE])
    q = 0.0
    n_rep = 8
    for _ in range(n_rep):
        noisy = true_rates + rng.normal(0.0, 1.0, true_rates.shape) * synthetic.error
        d = synthetic._replace(rate=noisy)
        # gtol 1e-2: the remaining offset |H⁻¹g| < 1e-4 in log is far below the s.e.
        res = F.fit(d, init=TRUE, setup=SETUP, gtol=1e-2, progress=False)
        assert res.converged, res.message
        delta = np.log([res.values[n] for n in TRUE]) - u_true
        q += float(delta @ np.linalg.solve(res.cov_log, delta))
    dof = 3 * n_rep
    lo, hi = chi2.ppf(1e-4, dof), chi2.ppf(1 - 1e-4, dof)
    assert lo < q < hi, (q, lo, hi)


def test_adam_runs_reduces_the_loss_and_reports_progress(synthetic, capsys):
    res = F.fit(synthetic, init=FAR, setup=SETUP, optimizer="adam", steps=10, progress=True)
    assert res.n_steps == 10 and res.n_evals >= 10
    assert res.loss_history[-1] < 0.8 * res.loss_history[0]
    err = capsys.readouterr().err
    assert "jaxnodule fit step    1: chi2/2 =" in err and "step    5" in err


def test_fit_option_errors(synthetic):
    with pytest.raises(F.FitError, match="route='particle' takes setup=PatchSetup"):
        F.fit(synthetic, route="particle", setup=SETUP)
    with pytest.raises(F.FitError, match="n_starts=3: multi-start is a particle-route"):
        F.fit(synthetic, n_starts=3)
    with pytest.raises(F.FitError, match="optimizer='sgd' is unknown; use 'lm' or 'adam'"):
        F.fit(synthetic, route="particle", optimizer="sgd")
    with pytest.raises(F.FitError, match="route='fem' is unknown"):
        F.fit(synthetic, route="fem")
    with pytest.raises(F.FitError, match="'k0' cannot be fitted"):
        F.fit(synthetic, fit=("F_star", "k0"))
    with pytest.raises(F.FitError, match="both fitted and fixed"):
        F.fit(synthetic, fixed={"alpha": 0.1})
    with pytest.raises(F.FitError, match="must be a finite number > 0"):
        F.fit(synthetic, init={"F_star": -1.0})
    with pytest.raises(F.FitError, match="optimizer='sgd' is unknown"):
        F.fit(synthetic, optimizer="sgd")
    bad = F.rate_data(["a"], [1.0], [0.1], [{"k0": 2.0}])
    with pytest.raises(F.FitError, match="'k0' does not enter the continuum model"):
        F.fit(bad, setup=SETUP)
    wide = F.rate_data(["a"], [1.0], [0.1], [{"width_um": 190.0}])
    with pytest.raises(F.FitError, match="does not fit in the model domain"):
        F.fit(wide, setup=SETUP)


def test_custom_model_callable():
    # A plug-in model (what the particle route will provide): rate = a·F*^p with the
    # inhibitor factor applied by the model itself.
    def model(theta, overrides):
        f = theta["F_star"] * overrides.get("F_star_factor", 1.0)
        return theta["a"] * f ** theta["p"]

    conds = [{}, {"F_star_factor": 0.25}, {"F_star_factor": 0.5}]
    truth = {"a": 3.0, "p": 0.7}
    rates = [truth["a"] * (2.0 * c.get("F_star_factor", 1.0)) ** truth["p"] for c in conds]
    d = F.rate_data(["c", "y", "h"], rates, [0.05, 0.05, 0.05], conds)
    res = F.fit(
        d,
        model=model,
        fit=("a", "p"),
        fixed={"F_star": 2.0},
        init={"a": 1.0, "p": 2.0},
        progress=False,
    )
    assert res.route == "custom"
    assert res.values["a"] == pytest.approx(3.0, rel=1e-3)
    assert res.values["p"] == pytest.approx(0.7, rel=1e-3)
    # Standard errors against the Fisher matrix written out by hand: exact data, so the
    # Hessian of chi²/2 is JᵀJ/σ² with ∂m/∂log a = m and ∂m/∂log p = p m ln(F*·factor).
    x = np.array([2.0 * c.get("F_star_factor", 1.0) for c in conds])
    m = truth["a"] * x ** truth["p"]
    J = np.stack([m, truth["p"] * m * np.log(x)], axis=1)
    cov = np.linalg.inv(J.T @ J / 0.05**2)
    se = [res.stderr_log[n] for n in ("a", "p")]
    np.testing.assert_allclose(se, np.sqrt(np.diag(cov)), rtol=1e-3)
    rho = cov[0, 1] / np.sqrt(cov[0, 0] * cov[1, 1])
    np.testing.assert_allclose(res.corr[0, 1], rho, rtol=1e-3)


def test_laplace_of_singular_hessian_reports_unidentified():
    # One rate and two parameters that enter only as a product: the Hessian has rank 1.
    v = np.array([1.0, 1.0]) / math.sqrt(2.0)
    H = 400.0 * np.outer(v, v)
    cov, se, corr, ident = F._laplace(("F_star", "alpha"), H)
    assert np.all(np.isinf(se))
    assert ident.eigvals[0] == pytest.approx(0.0, abs=1e-9)
    assert "not identified" in ident.combinations[1]
    assert ident.combinations[0].startswith("F_star^+1.00 · alpha^+1.00")
    assert "±7.07%" in ident.combinations[0]  # log se of F*·α = sqrt(2)/sqrt(400)


# --------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------


def _write_csv(path, data):
    lines = ["condition,rate,error,F_star_factor,width_um,t0_h,t1_h"]
    for c, r, e, o in zip(data.condition, data.rate, data.error, data.overrides, strict=True):
        cells = [o.get(k, "") for k in ("F_star_factor", "width_um", "t0_h", "t1_h")]
        lines.append(",".join([c, repr(float(r)), repr(float(e)), *map(str, cells)]))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def test_cli_json(tmp_path, synthetic, capsys):
    p = tmp_path / "rates.csv"
    _write_csv(p, synthetic)
    argv = [str(p), "--json", "--quiet", "--n-cells", "32", "--n-frames", "13", "--cfl", "2"]
    argv += ["--aggregate", "paper-band", "--width-um", "100", "--window", "0", "4"]  # SETUP's
    argv += ["--init", "F_star=6,alpha=0.0333", "--init", "C=0.5"]
    assert fit_main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["route"] == "continuum" and out["converged"]
    for n, v in TRUE.items():
        assert out["values"][n] == pytest.approx(v, rel=0.10)
        assert out["stderr"][n] > 0
    assert len(out["correlation"]) == 3 and len(out["combinations"]) == 3
    assert out["data"]["conditions"] == list(CONDITIONS)
    assert out["setup"]["n_cells"] == 32


def test_cli_text_and_errors(tmp_path, synthetic, capsys):
    p = tmp_path / "rates.csv"
    _write_csv(p, synthetic)
    argv = [str(p), "--quiet", "--n-cells", "32", "--n-frames", "13", "--cfl", "2"]
    argv += ["--aggregate", "paper-band", "--width-um", "100", "--window", "0", "4", "--steps", "3"]
    assert fit_main(argv) == 0
    out = capsys.readouterr().out
    assert "identified combinations" in out and "Y27632" in out
    with pytest.raises(F.FitError, match="--init expects NAME=VALUE"):
        fit_main([str(p), "--init", "F_star"])
    with pytest.raises(F.FitError, match="does not exist"):
        fit_main([str(tmp_path / "none.csv")])


def test_cli_route_options_are_checked_and_the_particle_run_covers_every_window(tmp_path):
    """An option of the other route is an error that names it (it used to be ignored), and
    the particle route simulates long enough for the data's latest window (a window past
    2 h used to fail with "lengthen the simulation", with no option to do so)."""
    import argparse

    from jaxnodule.internal import fit_patch_setup

    p = tmp_path / "rates.csv"
    p.write_text("condition,rate,error,t0_h,t1_h\na,10,1,0,4\nb,12,1,1,6.5\n", encoding="utf-8")
    with pytest.raises(F.FitError, match=r"--n-cells, --cfl set\(s\) the continuum model.*"):
        fit_main([str(p), "--route", "particle", "--n-cells", "32", "--cfl", "2"])
    with pytest.raises(F.FitError, match="--linear-stress .*--route is particle"):
        fit_main([str(p), "--route", "particle", "--linear-stress"])
    with pytest.raises(F.FitError, match="--hours set.* the particle model.*--route particle"):
        fit_main([str(p), "--hours", "5"])
    data = F.read_rates_csv(p)

    def args(**kw):
        base = dict(
            window=None,
            hours=None,
            leap_tau=None,
            dt_cap=None,
            patch_cells=None,
            patch_size=None,
            width_um=None,
        )
        return argparse.Namespace(**{**base, **kw})

    assert fit_patch_setup(args(), data).hours == 6.5  # the latest t1_h
    assert fit_patch_setup(args(window=[0.0, 8.0]), data).hours == 8.0
    su = fit_patch_setup(args(hours=7.0, leap_tau=0.0, patch_cells=49, patch_size=7.0), data)
    assert (su.hours, su.leap_tau, su.n, su.patch, su.box) == (7.0, 0.0, 49, 7.0, 13.0)
    few = F.rate_data(["a"], [1.0], [0.1])
    assert fit_patch_setup(args(), few).hours == 2.0  # the default, when it is longer
    with pytest.raises(F.FitError, match=r"--hours nan must be a finite number > 0"):
        fit_patch_setup(args(hours=float("nan")), data)
    # NaN passed the old `leap_tau < 0` check
    with pytest.raises(F.FitError, match=r"--leap-tau nan must be a finite number >= 0"):
        fit_patch_setup(args(leap_tau=float("nan")), data)
    with pytest.raises(F.FitError, match=r"--patch-size -1.0 must be a finite number > 0"):
        fit_patch_setup(args(patch_size=-1.0), data)
    # the step cap: exact mode defaults to PATCH_DT_CAP, leap mode to none (its window is
    # the step), "none" is the paper's literal scheme, and a bad value names the option
    from jaxnodule.internal import PATCH_DT_CAP

    assert fit_patch_setup(args(), data).config().dt_cap == PATCH_DT_CAP
    assert fit_patch_setup(args(leap_tau=0.5), data).config().dt_cap is None
    assert fit_patch_setup(args(dt_cap="none"), data).config().dt_cap is None
    assert fit_patch_setup(args(dt_cap="0.05"), data).config().dt_cap == 0.05
    for bad in ("0", "-1", "nan", "fast"):
        with pytest.raises(F.FitError, match=r"--dt-cap .* must be a number > 0"):
            fit_patch_setup(args(dt_cap=bad), data)
    # --patch-size alone keeps the density 1/d0² (n = side²) and the 6 d0 margin, the rule
    # a condition's width_um uses
    su = fit_patch_setup(args(patch_size=5.0), data)
    assert (su.n, su.patch, su.box) == (25, 5.0, 11.0)
    # --width-um sets the aggregate on both routes: here the patch, in µm
    su = fit_patch_setup(args(width_um=80.0), data)
    assert (su.n, su.patch, su.box) == (64, 8.0, 14.0)
    with pytest.raises(F.FitError, match="--width-um 80.0 and --patch-size 5.0 both set"):
        fit_patch_setup(args(width_um=80.0, patch_size=5.0), data)


def test_an_empty_row_means_the_same_aggregate_and_window_on_both_routes():
    """A CSV row with empty width_um, t0_h, t1_h describes one experiment: the continuum
    band and the particle patch start equally wide, and both routes fit the rate over the
    same window. Before DEFAULT_AGGREGATE the continuum route read it as a 100 µm band over
    0-4 h and the particle route as a 60 µm patch over 0.5-2 h: the mutant with
    ContinuumSetup.width_um = 100 (or t1_h = 4) fails here."""
    row = F.parse_rates_csv("condition,rate,error,width_um,t0_h,t1_h\na,10,1,,,\n")
    ov = dict(row.overrides[0])
    assert ov == {}  # empty cells are no overrides
    _, _, _, width, t0, t1 = F._cond_table([ov], F.ContinuumSetup())
    _, _, patch, _ = F.particle_condition(dict(TRUE), F.Params(), ov, F.PatchSetup())
    assert (float(t0[0]), float(t1[0])) == tuple(patch.window_h) == (0.5, 2.0)
    # the initial extents, measured in each model's own state (not read off the setups):
    # the band's extent at half height, and the patch's sqrt(12 Var x) (the side of a
    # uniform square) over 4 packings, in µm
    sol = F.simulate_condition(TRUE, ov, F.ContinuumSetup(), times_h=[0.0, 0.01])
    rho0 = np.asarray(sol.rho[0])
    dx = float(sol.x[1] - sol.x[0]) * 10.0
    band = float(np.sum(rho0 > 0.5)) * dx
    assert band == pytest.approx(float(width[0]), abs=dx) and band == pytest.approx(60.0, abs=dx)
    widths = [float(F.patch_width(F.patch_state(s, patch).particles.r)) * 10.0 for s in range(4)]
    assert np.mean(widths) == pytest.approx(band, rel=0.08)
    # and a row's own width_um moves both the same way
    _, _, _, w80, _, _ = F._cond_table([{"width_um": 80.0}], F.ContinuumSetup())
    _, _, p80, _ = F.particle_condition(dict(TRUE), F.Params(), {"width_um": 80.0}, F.PatchSetup())
    assert float(w80[0]) == 80.0 and p80.patch * 10.0 == 80.0 and p80.n == 64
    # the same aggregate: the particle model's substrate spring under the band, and the
    # particle route's width, sqrt(12 Var x) (PAPER_BAND_SETUP, the earlier default, had
    # neither)
    assert F.ContinuumSetup().k0 == float(F.Params().k0)
    assert F.ContinuumSetup().observable == "variance"
    assert F.ContinuumSetup().coefficients == "density"


def test_bridge_factors_are_the_bridge_at_rescaled_parameters():
    """ContinuumSetup.bridge multiplies (Ẽ, C̃, α̃, σ*'ρ0). From the bridge formulas
    (Ẽ = k d0, C̃ = C k d0/F*, α̃ = F0 ρ0/(α d0), σ* ∝ F*), factors c are the plain bridge
    at F* c_σ, α/c_α, C c_C c_σ/c_E and k c_E. A factor applied to the wrong coefficient,
    or σ*'s factor left out of C̃'s F*, fails this."""
    c = (0.8, 1.3, 0.7, 1.2)  # c_E, c_C, c_α, c_σ, far from 1 and from each other
    ovs = [{}, {"F_star_factor": 0.5, "t0_h": 0.0, "t1_h": 1.0}]
    th = {"F_star": 2.0, "alpha": 0.1, "C": 1 / 6, "k": 10.0}
    scaled = {
        "F_star": th["F_star"] * c[3],
        "alpha": th["alpha"] / c[2],
        "C": th["C"] * c[1] * c[3] / c[0],
        "k": th["k"] * c[0],
    }
    with_factors = F.continuum_rates(th, ovs, SETUP._replace(bridge=c))
    plain = F.continuum_rates(scaled, ovs, SETUP)
    np.testing.assert_allclose(np.asarray(with_factors), np.asarray(plain), rtol=1e-9)
    assert abs(float(with_factors[0]) / float(F.continuum_rates(th, ovs, SETUP)[0]) - 1) > 0.05
    for bad in ((1.0, 1.0, 1.0), (1.0, 1.0, 0.0, 1.0), (1.0, float("nan"), 1.0, 1.0)):
        with pytest.raises(F.FitError, match="bridge=.* must be 4 finite factors > 0"):
            SETUP._replace(bridge=bad).validate()
    assert F.ContinuumSetup().bridge == F.MEASURED_BRIDGE  # the default aggregate's
    assert F.PAPER_BAND_SETUP.bridge == (1.0, 1.0, 1.0, 1.0)  # the assumed bridge
    assert len(F.MEASURED_BRIDGE) == 4


def test_the_substrate_spring_reaches_the_continuum_route():
    """ContinuumSetup.k0 puts the particle model's substrate spring in series with the
    drag. The particle model's k0 = 5 speeds up the onset, where the anchors have not yet
    relaxed (docs/fitting.md, cross-validation; the k0 → ∞ limit is checked on the
    dispersion relation in tests/test_continuum_spring.py). The mutant that drops k0 on
    the way to MaxwellParams fails here."""
    ovs = [{"t0_h": 0.0, "t1_h": 0.5}]
    plain = float(F.continuum_rates(TRUE, ovs, SETUP)[0])
    soft = float(F.continuum_rates(TRUE, ovs, SETUP._replace(k0=5.0))[0])
    assert soft > 1.3 * plain
    with pytest.raises(F.FitError, match="k0=0.0 must be None or > 0"):
        SETUP._replace(k0=0.0).validate()


WINDOWS = ((0.0, 0.5), (0.5, 2.0))


def test_a_calibrated_fit_reports_the_calibration_s_intervals(synthetic):
    """With CALIBRATED_BRIDGE on the default aggregate the continuum fit adds the
    cross-validation's scatter
    (CALIBRATION_SPREAD over CALIBRATION_POINTS) to its own error: the reported
    ci95_calibrated contains the Laplace ci95 and is at least t(0.975, 8)(1 + 1/9)^(1/2)
    s wide in log on each side (×/÷ 2.28 for F*). Another bridge or another aggregate
    reports none, since the calibration holds only for what it was made with. Mutants:
    the interval not attached in fit(), attached for every bridge, or
    calibration_applies ignoring the aggregate."""
    from scipy.stats import t as student_t

    # the cross-validation's design: control and F*/2, each over 0-0.5 h and 0.5-2 h
    setup = F.ContinuumSetup(bridge=F.CALIBRATED_BRIDGE)
    ovs = [{**c, "t0_h": a, "t1_h": b} for c in ({}, {"F_star_factor": 0.5}) for a, b in WINDOWS]
    rates = np.asarray(F.continuum_rates(TRUE, ovs, setup))
    data = F.rate_data([f"c{i}" for i in range(4)], rates, 0.02 * rates, ovs)
    res = F.fit(data, init=TRUE, setup=setup, steps=1, progress=False)
    assert res.ci95_calibrated is not None and set(res.ci95_calibrated) == set(res.names)
    q = student_t.ppf(0.975, F.CALIBRATION_POINTS - 1) * math.sqrt(1 + 1 / F.CALIBRATION_POINTS)
    for n, (lo, hi) in res.ci95_calibrated.items():
        v = res.values[n]
        assert lo <= res.ci95[n][0] and res.ci95[n][1] <= hi
        assert math.log(hi / v) >= q * F.CALIBRATION_SPREAD[n] - 1e-12
        assert math.log(v / lo) >= q * F.CALIBRATION_SPREAD[n] - 1e-12
    assert "calibrated model error" in res.summary()
    assert res.to_dict()["ci95_calibrated"][n] == [lo, hi]
    plain = F.fit(synthetic, init=TRUE, setup=SETUP, steps=1, progress=False)
    assert plain.ci95_calibrated is None and plain.to_dict()["ci95_calibrated"] is None
    assert not F.calibration_applies(SETUP._replace(bridge=F.CALIBRATED_BRIDGE))
    assert not F.calibration_applies(F.ContinuumSetup())  # the measured bridge
    assert F.calibration_applies(F.ContinuumSetup(bridge=F.CALIBRATED_BRIDGE, courant=0.25))
