"""Continuum scenes: the 1D Maxwell-fluid checks of :mod:`continuum` as a scene file.

A scene whose ``[scene]`` table says ``model = "continuum"`` describes the linear
stability check of the paper's section "Linear stability analysis": growth rates of
single Fourier modes of the uniform state, measured from diffrax simulations
(:func:`continuum.measure_growth_rates`), against the analytic dispersion relation
s±(q) (:func:`continuum.dispersion_relation`) and its semi-discrete form on the same grid
(:func:`continuum.semi_discrete_dispersion_relation`). The built-in ``dispersion`` scene
uses the particle-model bridge parameters (``docs/continuum.md``), in units d0, F0 and
1/B = 10 min.

File layout (unknown tables and keys are rejected)::

    [scene]       model = "continuum", name, description
    [parameters]  E, C, alpha, rho0, F_star, D_rho (continuum.MaxwellParams)
    [numerics]    points_per_wavelength, bc, solver, rtol, atol, dtype
    [output]      q (measured wavenumbers, 1/d0), q_curve = [min, max, points],
                  tolerance (relative error the check accepts)
"""

from __future__ import annotations

from typing import NamedTuple

from .._errors import SceneError
from ._toml import (
    as_float,
    as_int,
    check_keys,
    float_in,
    get_float,
    get_int,
    get_str,
    scene_name,
    split_tables,
    toml_string,
)

__all__ = [
    "ContinuumScene",
    "continuum_scene_from_dict",
    "continuum_scene_to_toml",
    "with_params",
]

_TABLES = ("scene", "parameters", "numerics", "output")
_PARAMS = ("E", "C", "alpha", "rho0", "F_star", "D_rho")
_SOLVERS = ("kvaerno5", "tsit5")
#: Smallest step-size tolerance usable in float32 (Kvaerno5, 16-64 cells per wavelength:
#: rtol 1e-4 gives a max relative rate error of 1.1e-3; rtol 1e-5 runs out of steps).
FLOAT32_MIN_RTOL = 1e-4


class ContinuumScene(NamedTuple):
    """A validated continuum (dispersion) scene.

    Attributes:
        name: identifier.
        description: free text.
        params: ``{name: value}`` of :class:`continuum.MaxwellParams` (``D_rho`` may be
            absent: no diffusion term is built, as in the paper).
        points_per_wavelength: grid cells per wavelength of each measured mode.
        bc: ``"periodic"`` or ``"noflux"``.
        solver: diffrax solver name.
        rtol, atol: step-size controller tolerances.
        dtype: ``"float64"`` or ``"float32"``.
        q: wavenumbers (1/d0) whose growth rates are measured.
        q_curve: ``(q_min, q_max, points)`` of the plotted analytic curve.
        tolerance: relative error |s_num − s_semi| / |s_semi| the check accepts; the
            run reports ``passed`` against it.
    """

    name: str = "dispersion"
    description: str = ""
    params: tuple = ()
    points_per_wavelength: int = 64
    bc: str = "periodic"
    solver: str = "kvaerno5"
    rtol: float = 1e-11
    atol: float = 1e-13
    dtype: str = "float64"
    q: tuple[float, ...] = (0.01, 0.1, 1.0, 10.0, 100.0)
    q_curve: tuple[float, float, int] = (1e-3, 1e3, 400)
    tolerance: float = 1e-5

    def maxwell_params(self):
        """The :class:`continuum.MaxwellParams` of the scene, in its dtype."""
        import jax.numpy as jnp

        import continuum

        p = continuum.MaxwellParams(**dict(self.params))
        return p.astype(jnp.float64 if self.dtype == "float64" else jnp.float32)


def _parse_params(pt: dict) -> dict:
    check_keys(pt, "[parameters]", _PARAMS)
    params = {k: as_float(v, f"[parameters] {k}") for k, v in pt.items()}
    try:  # the constructor's own checks (names the parameter and its range)
        import continuum

        continuum.MaxwellParams(**params)
    except ValueError as e:
        raise SceneError(f"[parameters] {e}") from None
    return params


def with_params(scene: ContinuumScene, params: dict) -> ContinuumScene:
    """``scene`` with its parameters replaced by ``params``, validated as in a file."""
    return scene._replace(params=tuple(sorted(_parse_params(params).items())))


def continuum_scene_from_dict(data: dict, default_name: str) -> ContinuumScene:
    """Build a :class:`ContinuumScene` from parsed TOML (``[scene] model = "continuum"``).

    Raises:
        SceneError: naming the table, key, value and fix.
    """
    tables = split_tables(data, _TABLES, "continuum scenes")
    sc = tables["scene"]
    check_keys(sc, "[scene]", ("model", "name", "description"))
    name = scene_name(sc, "[scene]", default_name)
    desc = get_str(sc, "[scene]", "description", "")

    params = _parse_params(tables["parameters"])

    nt = tables["numerics"]
    check_keys(nt, "[numerics]", ("points_per_wavelength", "bc", "solver", "rtol", "atol", "dtype"))
    ppw = get_int(nt, "[numerics]", "points_per_wavelength", 64, lo=8, hi=4096)
    bc = nt.get("bc", "periodic")
    if bc not in ("periodic", "noflux"):
        raise SceneError(f"[numerics] bc = {bc!r}: use 'periodic' or 'noflux'")
    if bc == "noflux" and (ppw % 2 or ppw < 16):
        raise SceneError(
            f"[numerics] points_per_wavelength = {ppw}: bc = 'noflux' needs an even value >= 16"
        )
    solver = nt.get("solver", "kvaerno5")
    if solver not in _SOLVERS:
        raise SceneError(f"[numerics] solver = {solver!r}: use one of {', '.join(_SOLVERS)}")
    dtype = nt.get("dtype", "float64")
    if dtype not in ("float64", "float32"):
        raise SceneError(f"[numerics] dtype = {dtype!r}: use 'float64' or 'float32'")
    rtol = get_float(nt, "[numerics]", "rtol", 1e-11, lo=0.0, lo_incl=False, hi=0.1)
    atol = get_float(nt, "[numerics]", "atol", 1e-13, lo=0.0, lo_incl=False, hi=0.1)

    if dtype == "float32" and rtol < FLOAT32_MIN_RTOL:
        raise SceneError(
            f"[numerics] rtol = {rtol!r}: float32 needs rtol >= {FLOAT32_MIN_RTOL:g} (measured: "
            "at rtol 1e-5 the float32 solve exhausts its step budget); raise rtol or use "
            "dtype = 'float64'"
        )

    ot = tables["output"]
    check_keys(ot, "[output]", ("q", "q_curve", "tolerance"))
    q_raw = ot.get("q", [0.01, 0.1, 1.0, 10.0, 100.0])
    if not isinstance(q_raw, list) or not q_raw:
        raise SceneError(f"[output] q = {q_raw!r}: give a non-empty list, e.g. q = [0.1, 1.0]")
    q = tuple(float_in(v, "[output] q", lo=0.0, lo_incl=False, units="1/d0") for v in q_raw)
    qc = ot.get("q_curve", [1e-3, 1e3, 400])
    if not isinstance(qc, list) or len(qc) != 3:
        raise SceneError(f"[output] q_curve = {qc!r}: give [q_min, q_max, points]")
    qmin = float_in(qc[0], "[output] q_curve[0]", lo=0.0, lo_incl=False, units="1/d0")
    qmax = float_in(qc[1], "[output] q_curve[1]", lo=qmin, lo_incl=False, units="1/d0")
    npts = as_int(qc[2], "[output] q_curve[2]", lo=2, hi=100_000)
    tol = get_float(ot, "[output]", "tolerance", 1e-5, lo=0.0, lo_incl=False, hi=1.0)
    return ContinuumScene(
        name=name,
        description=desc,
        params=tuple(sorted(params.items())),
        points_per_wavelength=ppw,
        bc=bc,
        solver=solver,
        rtol=rtol,
        atol=atol,
        dtype=dtype,
        q=q,
        q_curve=(qmin, qmax, npts),
        tolerance=tol,
    )


def continuum_scene_to_toml(scene: ContinuumScene) -> str:
    """TOML text that :func:`jaxnodule.loads_scene` turns back into ``scene``."""

    def f(x):
        return repr(float(x))

    lines = [
        "[scene]",
        'model = "continuum"',
        f"name = {toml_string(scene.name)}",
        f"description = {toml_string(scene.description)}",
        "",
        "[parameters]",
        *(f"{k} = {f(v)}" for k, v in scene.params),
        "",
        "[numerics]",
        f"points_per_wavelength = {scene.points_per_wavelength}",
        f'bc = "{scene.bc}"',
        f'solver = "{scene.solver}"',
        f"rtol = {f(scene.rtol)}",
        f"atol = {f(scene.atol)}",
        f'dtype = "{scene.dtype}"',
        "",
        "[output]",
        f"q = [{', '.join(f(v) for v in scene.q)}]",
        f"q_curve = [{f(scene.q_curve[0])}, {f(scene.q_curve[1])}, {int(scene.q_curve[2])}]",
        f"tolerance = {f(scene.tolerance)}",
    ]
    return "\n".join(lines) + "\n"
