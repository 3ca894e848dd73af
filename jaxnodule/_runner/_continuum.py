"""Run a continuum scene: measured s±(q) against the analytic relations, summary and figure."""

from __future__ import annotations

import json
import os

from .._scenes import ContinuumScene, SceneError


def run_continuum_scene(scene: ContinuumScene, folder: str, *, quiet: bool = False) -> dict:
    """Measure s±(q), compare with the analytic relations, write the figure and summary.

    Writes ``folder/summary.json`` (the table, the errors, ``passed``) and
    ``folder/dispersion.png`` (analytic curves with the measured points).

    Returns:
        The summary dict. ``rel_error_semi_discrete`` is the error against the exact
        rates of the discretised system (what the solver must reproduce);
        ``rel_error_continuous`` additionally holds the O((q dx)²) discretisation error.
    """
    import jax
    import jax.numpy as jnp
    import numpy as np

    import continuum

    from .._plot import save_dispersion_figure

    continuum.limit_blas_threads(1)
    if scene.dtype == "float64" and not jax.config.jax_enable_x64:
        raise SceneError(
            "[numerics] dtype = 'float64' needs jax_enable_x64 (jaxnodule run sets it)"
        )
    params = scene.maxwell_params()
    dt = jnp.float64 if scene.dtype == "float64" else jnp.float32
    q = jnp.asarray(scene.q, dt)
    try:
        sp_n, sm_n = continuum.measure_growth_rates(
            q,
            params,
            points_per_wavelength=scene.points_per_wavelength,
            bc=scene.bc,
            solver=scene.solver,
            rtol=scene.rtol,
            atol=scene.atol,
        )
    except Exception as e:  # equinox raises its runtime errors as a generic type
        if "maximum number of solver steps" not in str(e):
            raise
        raise RuntimeError(
            f"scene {scene.name!r}: the diffrax solve ran out of steps (solver "
            f"{scene.solver}, rtol {scene.rtol:g}, {scene.dtype}); raise [numerics] rtol, use "
            "solver = 'kvaerno5' for stiff parameters, or dtype = 'float64'"
        ) from None
    ppw = scene.points_per_wavelength
    dx = 2 * jnp.pi / (q * ppw)
    sp_h, sm_h = continuum.semi_discrete_dispersion_relation(q, params, dx)
    sp_c, sm_c = continuum.dispersion_relation(q, params)
    sp_n, sm_n, sp_h, sm_h, sp_c, sm_c = (
        np.asarray(a, float) for a in (sp_n, sm_n, sp_h, sm_h, sp_c, sm_c)
    )

    def rel(a, b):
        return np.abs(a - b) / np.maximum(np.abs(b), np.finfo(float).tiny)

    err_h = np.maximum(rel(sp_n, sp_h), rel(sm_n, sm_h))
    err_c = np.maximum(rel(sp_n, sp_c), rel(sm_n, sm_c))
    finite = bool(np.all(np.isfinite([sp_n, sm_n])))
    summary = {
        "scene": scene.name,
        "model": "continuum",
        "params": dict(scene.params),
        "points_per_wavelength": ppw,
        "bc": scene.bc,
        "solver": scene.solver,
        "rtol": scene.rtol,
        "dtype": scene.dtype,
        "q": list(map(float, scene.q)),
        "s_plus_numeric": sp_n.tolist(),
        "s_minus_numeric": sm_n.tolist(),
        "s_plus_semi_discrete": sp_h.tolist(),
        "s_minus_semi_discrete": sm_h.tolist(),
        "s_plus_analytic": sp_c.tolist(),
        "s_minus_analytic": sm_c.tolist(),
        "rel_error_semi_discrete": err_h.tolist(),
        "rel_error_continuous": err_c.tolist(),
        "max_rel_error_semi_discrete": float(np.max(err_h)),
        "plateau_analytic": float(continuum.growth_rate_plateau(params)),
        "tolerance": scene.tolerance,
        "passed": finite and bool(np.max(err_h) <= scene.tolerance),
    }
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, "summary.json"), "w") as fh:
        json.dump(summary, fh, indent=1)

    qmin, qmax, npts = scene.q_curve
    qa = np.logspace(np.log10(qmin), np.log10(qmax), npts)
    sp_a, sm_a = (
        np.asarray(a, float) for a in continuum.dispersion_relation(jnp.asarray(qa, dt), params)
    )
    save_dispersion_figure(
        os.path.join(folder, "dispersion.png"),
        (qa, sp_a, sm_a),
        (np.asarray(scene.q), sp_n, sm_n),
        numeric_label="diffrax",
        xlabel=r"wavenumber $q$ (1/$d_0$)",
        ylabel=r"|growth rate| (1/(10 min))",
        title=f"{scene.name}: max rel. error vs semi-discrete "
        f"{summary['max_rel_error_semi_discrete']:.1e}",
    )

    if not quiet:
        print(f"# {scene.name}: {scene.description}")
        print(
            f"{'q':>10} {'s+ diffrax':>14} {'s+ semi-disc':>14} {'s+ analytic':>14} "
            f"{'s- diffrax':>14} {'s- semi-disc':>14} {'rel err':>9}"
        )
        for row in zip(scene.q, sp_n, sp_h, sp_c, sm_n, sm_h, err_h, strict=True):
            print(
                f"{row[0]:>10.3e} " + " ".join(f"{v:>14.6e}" for v in row[1:6]) + f" {row[6]:>9.1e}"
            )
        print(
            f"# max relative error against the semi-discrete rates: "
            f"{summary['max_rel_error_semi_discrete']:.2e} (tolerance {scene.tolerance:g}): "
            + ("passed" if summary["passed"] else "FAILED")
        )
    return summary
