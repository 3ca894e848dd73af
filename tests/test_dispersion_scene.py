"""The built-in ``dispersion`` scene: the continuum check as a scene file.

The claim checked: growth rates measured from diffrax simulations of single Fourier modes
equal the exact rates of the discretised system (semi-discrete dispersion relation) to
the solver tolerance, and approach the analytic s±(q) as O((q dx)²).
"""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

# the TOML writer of the scene fuzz tests; imported here, not inside a @given test (an
# import of test_scene there would define @given tests inside one: nested_given)
from test_scene import _doc  # noqa: E402

import continuum
from jaxnodule.internal import (
    ContinuumScene,
    SceneError,
    list_scenes,
    load_scene,
    loads_scene,
    run_main,
    scene_to_toml,
)

REDUCED = """
[scene]
model = "continuum"
name = "dispersion_small"

[parameters]
E = 10.0
C = 0.8333333333333334
alpha = 10.0
rho0 = 1.0
F_star = 2.0

[numerics]
points_per_wavelength = 16

[output]
q = [0.05, 1.0, 20.0]
tolerance = 1e-6
"""


def test_builtin_dispersion_scene_is_listed_and_round_trips():
    assert "dispersion" in [n for n, _ in list_scenes()]
    s = load_scene("dispersion")
    assert isinstance(s, ContinuumScene)
    assert loads_scene(scene_to_toml(s)) == s
    # it measures both regimes: q² growth (q ≪ sqrt(C̃α̃/Ẽ) ≈ 0.9) and the plateau
    assert min(s.q) <= 0.01 and max(s.q) >= 100.0
    p = s.maxwell_params()
    assert float(continuum.growth_rate_plateau(p)) == pytest.approx(1 / 6, rel=1e-12)


def test_reduced_dispersion_scene_from_the_cli(tmp_path):
    path = tmp_path / "d.toml"
    path.write_text(REDUCED)
    rc = run_main([str(path), "--out", str(tmp_path / "out"), "--quiet"])
    assert rc == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert (tmp_path / "out" / "dispersion.png").stat().st_size > 1000
    assert summary["passed"] is True
    assert summary["max_rel_error_semi_discrete"] < 1e-6
    q = np.asarray(summary["q"])
    dx = 2 * np.pi / (q * 16)
    # the analytic rates differ from the grid's by the 3-point Laplacian's O((q dx)²/12)
    err_c = np.asarray(summary["rel_error_continuous"])
    assert np.all(err_c < 0.2 * (q * dx) ** 2), err_c
    assert np.all(err_c > 0.01 * (q * dx) ** 2 / 12), err_c
    sp = np.asarray(summary["s_plus_numeric"])
    # small q: s+ ≈ a q²/C̃ with a = C̃σ*'ρ0/α̃ = 1/6, i.e. s+ ≈ q²/5, up to the grid's
    # −(q dx)²/12 = −1.3 % and the −Ẽq²/(α̃C̃) = −0.3 % corrections at q = 0.05
    assert sp[0] == pytest.approx(0.2 * q[0] ** 2 * (1 - 0.0128 - 0.003), rel=2e-3)
    # large q: the plateau C̃σ*'ρ0/Ẽ = 1/6 (semi-discrete q_h² = (4/dx²)sin²(π/16))
    assert sp[-1] == pytest.approx(1 / 6, rel=5e-3)


def test_a_failing_check_returns_nonzero(tmp_path):
    # a tolerance below the solver's rtol cannot be met: the run reports FAILED and exit 1
    path = tmp_path / "d.toml"
    path.write_text(REDUCED.replace("tolerance = 1e-6", "tolerance = 1e-15"))
    rc = run_main([str(path), "--out", str(tmp_path / "out"), "--quiet"])
    assert rc == 1
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["passed"] is False


def test_set_overrides_a_parameter(tmp_path):
    path = tmp_path / "d.toml"
    path.write_text(REDUCED.replace("q = [0.05, 1.0, 20.0]", "q = [20.0]"))
    rc = run_main([str(path), "--out", str(tmp_path / "o"), "--quiet", "--set", "E=20"])
    assert rc == 0
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["params"]["E"] == 20.0
    # the plateau C̃σ*'ρ0/Ẽ halves with Ẽ
    assert s["s_plus_numeric"][0] == pytest.approx(1 / 12, rel=1e-2)


@pytest.mark.parametrize(
    "edit, match",
    [
        (("[output]", "[output]\nbogus = 1"), "unknown key 'bogus'"),
        (("[numerics]", "[numerics]\nbc = 'wall'"), "bc = 'wall'"),
        (("E = 10.0", "E = -1.0"), "E"),
        (("alpha = 10.0", "alpha = 0.0"), "alpha"),
        (("q = [0.05, 1.0, 20.0]", "q = [0.0]"), r"q = 0.0: must be > 0"),
        (("q = [0.05, 1.0, 20.0]", "q = []"), "non-empty list"),
        (("points_per_wavelength = 16", "points_per_wavelength = 4"), r"\[8, 4096\]"),
        (("points_per_wavelength = 16", "points_per_wavelength = 15\nbc = 'noflux'"), "even"),
        (('model = "continuum"', 'model = "lattice"'), "model = .lattice.*'particle'"),
        (("[parameters]", "[size]\nn = 3\n[parameters]"), r"unknown table \[size\]"),
        (("F_star = 2.0", "F_star = nan"), "finite"),
        (("F_star = 2.0", "F_star = true"), "must be a number"),
    ],
)
def test_invalid_continuum_scenes_name_the_key(edit, match):
    old, new = edit
    assert old in REDUCED
    with pytest.raises(SceneError, match=match):
        loads_scene(REDUCED.replace(old, new))


def test_particle_options_are_refused_for_the_continuum_scene():
    with pytest.raises(SceneError, match="--t-end.*do not apply"):
        run_main(["dispersion", "--t-end", "2", "--quiet"])


_LEAF = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**6), 10**6),
    st.booleans(),
    st.text(max_size=8),
    st.lists(st.floats(-1e3, 1e3), max_size=4),
)


@settings(max_examples=150, deadline=None)
@given(
    st.sampled_from(["parameters", "numerics", "output", "scene"]),
    st.sampled_from(
        ["E", "alpha", "D_rho", "q", "q_curve", "tolerance", "rtol", "dtype", "bc", "name", "x"]
    ),
    _LEAF,
)
def test_fuzz_continuum_scene_raises_only_scene_errors(table, key, value):
    import tomllib

    doc = tomllib.loads(REDUCED)
    doc.setdefault(table, {})[key] = value
    try:
        scene = loads_scene(_doc(doc))
    except SceneError:
        return
    assert isinstance(scene, ContinuumScene)
    assert loads_scene(scene_to_toml(scene)) == scene
    assert all(math.isfinite(q) and q > 0 for q in scene.q)


def test_float32_dispersion_error_is_measured(tmp_path):
    """float32 runs at rtol 1e-4; its error against the semi-discrete rates is bounded."""
    rc = run_main([_reduced(tmp_path), "--float32", "--quiet", "--out", str(tmp_path / "o")])
    assert rc == 0
    out = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert out["dtype"] == "float32" and out["rtol"] == 1e-4
    assert np.all(np.isfinite(out["s_plus_numeric"]))
    # measured 1.1e-3 (docs/scenes.md); float64 at rtol 1e-11 gives < 1e-8
    assert out["max_rel_error_semi_discrete"] < 5e-3


def test_float32_with_a_tight_rtol_is_refused():
    with pytest.raises(SceneError, match="float32 needs rtol >= 0.0001"):
        loads_scene(REDUCED.replace("[numerics]", "[numerics]\ndtype = 'float32'"))


def _reduced(tmp_path):
    path = tmp_path / "d.toml"
    path.write_text(REDUCED)
    return str(path)
