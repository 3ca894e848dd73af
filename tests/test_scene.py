"""Scene files: loading, validation errors, schedule, scan, round trip, fuzzing.

Loader only: no simulation runs here.
"""

import math
import textwrap

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxnodule import FIRE, LBFGS, Mechanisms, NewtonCG, Params
from jaxnodule.internal import (
    SUMMARIES,
    Scene,
    SceneError,
    ScheduleStep,
    expand_scan,
    list_scenes,
    load_scene,
    loads_scene,
    params_at,
    scene_to_toml,
    schedule_breakpoints,
    schedule_segments,
    sim_config,
    validate_scene,
)

BUILTINS = [
    "default",
    "paper_adhesion",
    "paper_target_force",
    "paper_time_course",
    "rock_inhibitor",
    "small",
]


def _load(text: str) -> Scene:
    return loads_scene(textwrap.dedent(text))


# --------------------------------------------------------------------------- built-ins


def test_list_scenes_names_every_builtin():
    names = [n for n, _ in list_scenes()]
    # BUILTINS are the particle scenes; "dispersion" is a continuum scene
    # (tests/test_dispersion_scene.py)
    assert names == sorted([*BUILTINS, "dispersion"])
    assert all(desc for _, desc in list_scenes())


@pytest.mark.parametrize("name", BUILTINS)
def test_builtin_loads_and_round_trips(name):
    scene = load_scene(name)
    assert scene.name == name
    assert loads_scene(scene_to_toml(scene)) == scene
    for _, sub in expand_scan(scene):
        assert sub.scan is None
        assert loads_scene(scene_to_toml(sub)) == sub


def test_default_scene_is_the_paper_default():
    s = load_scene("default")
    assert (s.n, s.box, s.seeds) == (400, 20.0, (0,))
    assert s.mechanisms == Mechanisms()
    assert s.params == Params()
    assert s.output.t_end_h == 16.0 and s.output.frame_interval_min == 10.0
    assert s.schedule == () and s.scan is None
    assert s.numerics.dtype == "float64" and s.numerics.dt_cap is None
    # leap mode with sub-steps, so that the README's first run takes about a minute: the
    # setting docs/speed_accuracy.md measured within one seed s.d. of exact mode
    assert (s.numerics.leap_tau, s.numerics.leap_substeps) == (0.2, 2)


def test_builtin_specifics():
    tc = load_scene("paper_time_course")
    assert tc.output.snapshots_h == (2.5, 7.5, 13.0, 16.0)
    assert tc.params == Params() and len(tc.output.kymograph_lines) == 1
    tf = load_scene("paper_target_force")
    assert tf.seeds == (0, 1, 2, 3)
    assert [p.params.F_star for _, p in expand_scan(tf)] == [4.0, 2.0, 1.0, 0.5]
    ad = expand_scan(load_scene("paper_adhesion"))
    assert [(p.params.alpha, p.params.beta) for _, p in ad] == [
        (0.3, 0.3),
        (0.1, 0.1),
        (0.03, 0.03),
        (0.01, 0.01),
    ]
    assert ad[0][0] == "alpha=0.3,beta=0.3"
    rock = load_scene("rock_inhibitor")
    assert rock.output.t_end_h == 240.0
    assert rock.schedule == (ScheduleStep(72.0, 168.0, (("F_star", 0.1),)),)
    small = load_scene("small")
    assert (small.n, small.box, small.output.t_end_h) == (64, 8.0, 2.0)


def test_load_scene_from_path_and_unknown_name(tmp_path):
    path = tmp_path / "my_run.toml"
    path.write_text("[size]\nn = 64\nbox = 8.0\n")
    s = load_scene(path)
    assert s.name == "my_run" and s.n == 64
    assert load_scene(str(path)) == s
    with pytest.raises(SceneError, match="did you mean 'small'"):
        load_scene("smal")
    with pytest.raises(SceneError, match="does not exist"):
        load_scene(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[parameters]\nF_star = -1\n")
    with pytest.raises(SceneError, match=r"bad\.toml: \[parameters\] F_star"):
        load_scene(bad)


# --------------------------------------------------------------------------- parsing


def test_values_parsed():
    s = _load(
        """
        [scene]
        name = "t1"
        description = "a test"
        seeds = [3, 5]
        [size]
        density = 1.0
        box = 10
        [mechanisms]
        noise = false
        [parameters]
        F_star = 1       # int accepted for a float
        alpha = 0.05
        [numerics]
        dtype = "float32"
        solver = "lbfgs"
        dt_cap = 0.1
        leap_tau = 0.5
        [output]
        frame_interval_min = 30
        t_end_h = 4
        snapshots_h = [0.5, 4]
        summaries = ["S", "clusters"]
        [[output.kymograph_lines]]
        origin = [1, 5]
        direction = [1, 0]
        length = 8
        """
    )
    assert (s.name, s.description, s.seeds, s.n, s.box) == ("t1", "a test", (3, 5), 100, 10.0)
    assert s.mechanisms == Mechanisms(noise=False)
    assert s.params == Params(F_star=1.0, alpha=0.05)
    assert isinstance(s.params.F_star, float)
    num = s.numerics
    assert (num.dtype, num.solver, num.tol, num.max_iter) == ("float32", "lbfgs", 1e-3, 2000)
    assert (num.dt_cap, num.leap_tau) == (0.1, 0.5)
    assert s.output.snapshots_h == (0.5, 4.0)
    assert s.output.summaries == ("S", "clusters")
    k = s.output.kymograph_lines[0]
    assert tuple(k) == ((1.0, 5.0), (1.0, 0.0), 8.0, 1.0, 1.0)


def test_size_from_n_and_density():
    s = _load("[size]\nn = 100\ndensity = 0.25\n")
    assert s.box == 20.0
    assert loads_scene("") == Scene()


def test_sim_config():
    s = _load(
        """
        [numerics]
        tol = 1e-6
        max_iter = 50
        dt_cap = 0.25
        [output]
        frame_interval_min = 30
        """
    )
    c = sim_config(s)
    assert c.solver == NewtonCG(tol=1e-6, max_iter=50)
    assert c.dt_cap == 0.25 and c.save_every == 3.0 and c.box == 20.0
    assert c.grid_cell == 3.0
    assert sim_config(load_scene("default")).dt_cap is None
    assert sim_config(load_scene("default")).save_every == 1.0
    assert isinstance(sim_config(_load('[numerics]\nsolver = "fire"')).solver, FIRE)
    assert isinstance(sim_config(_load('[numerics]\nsolver = "lbfgs"')).solver, LBFGS)
    # a scanned d_max beyond 2 d0 widens the neighbour grid to 1.5 d_max
    assert sim_config(_load("[scan]\nd_max = [2.0, 3.0]")).grid_cell == 4.5


# --------------------------------------------------------------------------- schedule


SCHEDULED = """
[output]
t_end_h = 240
[[schedule.step]]
start_h = 120
end_h = 200
alpha = 0.2
[[schedule.step]]
start_h = 72
end_h = 120
F_star = 0.5
"""


def test_params_at_applies_schedule():
    s = loads_scene(SCHEDULED)
    assert [st.t_start_h for st in s.schedule] == [72.0, 120.0]  # sorted
    assert params_at(s, 0.0) == Params()
    assert params_at(s, 71.9) == Params()
    assert params_at(s, 72.0).F_star == 0.5
    assert params_at(s, 119.9) == Params(F_star=0.5)
    assert params_at(s, 120.0) == Params(alpha=0.2)  # F_star restored, alpha lowered
    assert params_at(s, 200.0) == Params()
    assert schedule_breakpoints(s) == [72.0, 120.0, 200.0]
    seg = schedule_segments(s)
    assert [(a, b) for a, b, _ in seg] == [(0, 72), (72, 120), (120, 200), (200, 240)]
    assert seg[1][2].F_star == 0.5


def test_breakpoints_skip_no_change_and_outside():
    s = _load(
        """
        [output]
        t_end_h = 10
        [[schedule.step]]
        start_h = 0
        end_h = 2
        F_star = 1.0
        [[schedule.step]]
        start_h = 2
        end_h = 4
        F_star = 1.0
        [[schedule.step]]
        start_h = 8
        end_h = 20
        F_star = 3.0
        """
    )
    assert schedule_breakpoints(s) == [4.0, 8.0]
    assert params_at(s, 0.0).F_star == 1.0


# --------------------------------------------------------------------------- errors


ERRORS = [
    ("[sizes]\nn = 3\n", r"unknown table \[sizes\]; did you mean 'size'"),
    ("name = 'x'\n", r"unknown top-level key 'name'"),
    (
        "[mechanisms]\nbendng = true\n",
        r"unknown key 'bendng' in \[mechanisms\]; did you mean 'bending'",
    ),
    (
        "[parameters]\nFstar = 1.0\n",
        r"unknown key 'Fstar' in \[parameters\]; did you mean 'F_star'",
    ),
    ("[mechanisms]\nnoise = 1\n", r"\[mechanisms\] noise = 1: must be a boolean"),
    ("[size]\nn = 400.0\nbox = 20\n", r"\[size\] n = 400.0: must be an integer"),
    ("[size]\nn = true\nbox = 20\n", r"\[size\] n = true: must be an integer"),
    ("[parameters]\nF_star = true\n", r"\[parameters\] F_star = true: must be a number"),
    ("[parameters]\nF_star = '2'\n", r"\[parameters\] F_star = \"2\": must be a number"),
    ("[parameters]\nF_star = nan\n", r"\[parameters\] F_star = nan: must be finite"),
    ("[parameters]\nk = inf\n", r"\[parameters\] k = inf: must be finite"),
    ("[parameters]\nF_star = -1.0\n", r"\[parameters\] F_star = -1.0: must be > 0 \(units: .*F0\)"),
    ("[parameters]\nd_min = 3.0\n", r"\[parameters\].*d_min.*smaller than d_max"),
    ("[size]\nn = 1000\nbox = 20\n", r"\[size\] n = 1000.*RSA jamming.*N_max = 435"),
    ("[size]\nn = 400\n", r"\[size\] gives n: give exactly two"),
    ("[size]\nn = 400\nbox = 20\ndensity = 1\n", r"exactly two"),
    ("[size]\nn = 2\nbox = 20\n", r"\[size\] n = 2: must be an integer in \[3,"),
    ("[size]\nn = 3\nbox = 2\n", r"\[size\] box = 2.0.*2 \* fixed_band"),
    ("[scene]\nseeds = 0\n", r"\[scene\] seeds = 0: must be an array"),
    ("[scene]\nseeds = [1, 1]\n", r"\[scene\] seeds.*repeated"),
    ("[scene]\nseeds = [-1]\n", r"\[scene\] seeds = -1"),
    ("[scene]\nname = 'a b'\n", r"\[scene\] name = \"a b\""),
    ("[numerics]\nsolver = 'newtn'\n", r"\[numerics\] solver = \"newtn\".*did you mean 'newton'"),
    ("[numerics]\ndtype = 'float32'\ntol = 1e-8\n", r"\[numerics\] tol = 1e-08: too small"),
    ("[numerics]\ndt_cap = 'off'\n", r"\[numerics\] dt_cap = \"off\""),
    ("[numerics]\ndt_cap = 0\n", r"\[numerics\] dt_cap = 0: must be > 0"),
    ("[numerics]\nleap_tau = -1\n", r"\[numerics\] leap_tau = -1: must be >= 0"),
    ("[output]\nframe_interval_min = 0\n", r"\[output\] frame_interval_min = 0: must be > 0"),
    ("[output]\nsnapshots_h = [20]\n", r"\[output\] snapshots_h\[0\] = 20.0: must lie in"),
    ("[output]\nsnapshots_h = [1.01]\n", r"snapshots_h\[0\].*multiple of frame_interval_min"),
    ("[output]\nsnapshots_h = [2, 1]\n", r"snapshots_h.*strictly increasing"),
    ("[output]\nsummaries = ['s']\n", r"\[output\] summaries\[0\] = \"s\".*did you mean 'S'"),
    (
        "[[output.kymograph_lines]]\norigin = [1, 1]\ndirection = [1, 0]\nlength = 30\n",
        r"\[\[output.kymograph_lines\]\] #1: the end point .* outside the box",
    ),
    (
        "[[output.kymograph_lines]]\norigin = [1, 1]\ndirection = [0, 0]\nlength = 3\n",
        r"kymograph_lines\]\] #1 direction.*non-zero",
    ),
    (
        "[[output.kymograph_lines]]\norigin = [1, 1]\ndirection = [1, 0]\n"
        "length = 3\nbin_width = 4\n",
        r"kymograph_lines\]\] #1 bin_width = 4.0: must be <= length",
    ),
    (
        "[[schedule.step]]\nstart_h = 1\nend_h = 2\nFstar = 1\n",
        r"unknown key 'Fstar' in \[\[schedule.step\]\] #1; did you mean 'F_star'",
    ),
    (
        "[[schedule.step]]\nstart_h = 2\nend_h = 1\nF_star = 1\n",
        r"#1 end_h = 1.0: must be > start_h",
    ),
    ("[[schedule.step]]\nstart_h = 1\nend_h = 2\n", r"#1: no parameter overrides"),
    ("[[schedule.step]]\nstart_h = 1\nend_h = 2\nd_min = 0.5\n", r"#1 d_min: cannot be scheduled"),
    ("[[schedule.step]]\nstart_h = 1\nend_h = 2\nF_star = -2\n", r"#1 F_star = -2: must be > 0"),
    (
        "[[schedule.step]]\nstart_h = 20\nend_h = 30\nF_star = 1\n",
        r"#1 start_h = 20.0.*never apply",
    ),
    ("[[schedule.step]]\nstart_h = 1.01\nend_h = 2\nF_star = 1\n", r"#1 start_h.*multiple"),
    (
        "[[schedule.step]]\nstart_h = 1\nend_h = 5\nF_star = 1\n"
        "[[schedule.step]]\nstart_h = 4\nend_h = 6\nalpha = 0.2\n",
        r"#1 \(1.0-5.0 h\) and #2 \(4.0-6.0 h\) overlap",
    ),
    (
        "[schedule.step]\nstart_h = 1\nend_h = 2\nF_star = 1\n",
        r"\[schedule\] step.*\[\[schedule.step\]\]",
    ),
    (
        "[[schedule.step]]\nstart_h = 1\nend_h = 2\nd_max = 0.5\n",
        r"\[\[schedule.step\]\] #1 \(1.0-2.0 h\).*d_min.*smaller than d_max",
    ),
    ("[scan]\nF_star = 2.0\n", r"\[scan\] F_star = 2.0: must be a non-empty array"),
    ("[scan]\nF_star = []\n", r"\[scan\] F_star = \[\]: must be a non-empty array"),
    ("[scan]\nF_star = [1, -1]\n", r"\[scan\] F_star\[1\] = -1: must be > 0"),
    ("[scan]\nF_star = [1, 2]\nalpha = [0.1]\n", r"\[scan\]: the value lists have different"),
    ("[scan]\nFstar = [1, 2]\n", r"unknown key 'Fstar' in \[scan\]; did you mean 'F_star'"),
    ("[scan]\ntied = ['beta']\n", r"\[scan\]: scans no parameter"),
    ("[scan]\nalpha = [0.1]\ntied = ['alpha']\n", r"\[scan\] tied\[0\] = \"alpha\": is already"),
    ("[scan]\nalpha = [0.1]\ntied = ['bta']\n", r"\[scan\] tied\[0\] = \"bta\".*'beta'"),
    ("[scan]\nalpha = [0.1]\nk = [1]\ntied = ['beta']\n", r"\[scan\] tied.*exactly one"),
    ("[scan]\nF_star = [1, 1]\n", r"\[scan\] F_star.*must not repeat"),
    ("[scan]\nd_min = [0.8, 1.2]\n", r"N_max = .*\(at \[scan\] d_min=1.2\)|at \[scan\] d_min=1.2"),
    ("[scan]\nd_max = [2, 0.5]\n", r"\[scan\] d_max=0.5: .*smaller than d_max"),
    ("[parameters\n", r"invalid TOML"),
    ("scene = 3\n", r"\[scene\] must be a table"),
]


@pytest.mark.parametrize(("text", "match"), ERRORS)
def test_errors_name_the_key(text, match):
    with pytest.raises(SceneError, match=match):
        loads_scene(text)


def test_validate_scene_catches_python_built_scene():
    bad = Scene(params=Params(F_star=-1.0))
    with pytest.raises(SceneError, match=r"\[parameters\] F_star = -1.0"):
        validate_scene(bad)
    ok = Scene(params=Params(F_star=1))
    assert validate_scene(ok) == ok


# --------------------------------------------------------------------------- round trip


def test_round_trip_rich_scene():
    s = _load(
        """
        [scene]
        name = "rich"
        description = "quotes \\" backslash \\\\ tab\\t newline\\n unicode µm"
        seeds = [0, 7]
        [size]
        n = 50
        box = 9.5
        [mechanisms]
        bending = false
        [parameters]
        F_star = 0.1
        D = 0.0
        [numerics]
        solver = "fire"
        dt_cap = 0.3
        [output]
        t_end_h = 12
        frame_interval_min = 15
        snapshots_h = [0.25, 12]
        summaries = []
        [[output.kymograph_lines]]
        origin = [1, 1]
        direction = [1, 1]
        length = 5
        band_width = 0.5
        bin_width = 0.25
        [[schedule.step]]
        start_h = 1
        end_h = 3
        F_star = 0.3
        C = 0.5
        [scan]
        alpha = [0.3, 0.01]
        k = [5, 20]
        """
    )
    text = scene_to_toml(s)
    assert loads_scene(text) == s
    assert s.output.summaries == () and len(expand_scan(s)) == 2
    assert expand_scan(s)[1][0] == "k=20,alpha=0.01"


# --------------------------------------------------------------------------- fuzzing


def _val(v) -> str:
    """Tiny independent TOML value writer (inline tables for dicts)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return (
            "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        )
    if isinstance(v, str):
        return (
            '"' + "".join(c if c.isalnum() or c in " _.-" else f"\\u{ord(c):04X}" for c in v) + '"'
        )
    if isinstance(v, list):
        return "[" + ", ".join(_val(x) for x in v) + "]"
    return "{" + ", ".join(f"{_val(str(k))} = {_val(x)}" for k, x in v.items()) + "}"


def _doc(d: dict) -> str:
    return "\n".join(f"{_val(str(k))} = {_val(v)}" for k, v in d.items()) + "\n"


_KEYS = sorted(
    {
        *("scene", "size", "mechanisms", "parameters", "numerics", "schedule", "output", "scan"),
        *("name", "description", "seeds", "n", "box", "density", "step", "start_h", "end_h"),
        *("dtype", "solver", "tol", "max_iter", "dt_cap", "leap_tau", "tied", "s_bin"),
        *("frame_interval_min", "t_end_h", "snapshots_h", "summaries", "kymograph_lines"),
        *(
            "origin",
            "direction",
            "length",
            "band_width",
            "bin_width",
            "cell_capacity",
            "per_sector",
            "skin",
        ),
        *Mechanisms._fields,
        *Params._fields,
    }
)
_SCALARS = st.one_of(
    st.booleans(),
    st.integers(-5, 500),
    st.integers(),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(0, 30),
    st.sampled_from(["newton", "fire", "float32", "S", "beta", "none", "x", ""]),
    st.text(max_size=8),
)
_KEY = st.one_of(st.sampled_from(_KEYS), st.text(min_size=1, max_size=6))
_VALUES = st.recursive(
    _SCALARS,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(_KEY, inner, max_size=4)),
    max_leaves=12,
)


def _accept_or_scene_error(text: str) -> None:
    try:
        scene = loads_scene(text)
    except SceneError:
        return
    assert loads_scene(scene_to_toml(scene)) == scene


@settings(max_examples=100, deadline=None)
@given(st.text(max_size=200))
def test_fuzz_random_text(text):
    _accept_or_scene_error(text)


@settings(max_examples=100, deadline=None)
@given(
    st.dictionaries(
        st.sampled_from(
            ["scene", "size", "mechanisms", "parameters", "numerics", "schedule", "output", "scan"]
        ),
        st.dictionaries(_KEY, _VALUES, max_size=5),
        max_size=4,
    )
)
def test_fuzz_random_tables(doc):
    _accept_or_scene_error(_doc(doc))


def _tree(scene_name: str) -> dict:
    import tomllib

    return tomllib.loads(scene_to_toml(load_scene(scene_name)))


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(["small", "rock_inhibitor", "paper_adhesion"]), st.data())
def test_fuzz_mutated_builtin(name, data):
    """Replace one leaf (or add one key) of a valid scene by a random value."""
    doc = _tree(name)
    node = doc
    while True:
        keys = list(node) if isinstance(node, dict) else list(range(len(node)))
        if not keys:
            break
        key = data.draw(st.sampled_from(keys))
        child = node[key]
        if not isinstance(child, (dict, list)) or data.draw(st.booleans()):
            if isinstance(node, dict) and data.draw(st.booleans()):
                key = data.draw(_KEY)
            node[key] = data.draw(_VALUES)
            break
        node = child
    _accept_or_scene_error(_doc(doc))


def test_fuzz_serializer_is_valid_toml():
    import tomllib

    doc = {"a": {"b": [1, 2.5, 'x\n"y', {"c": True}], "µ": -0.0}, "z": []}
    assert tomllib.loads(_doc(doc)) == doc


def test_summaries_constant():
    assert {"S", "n_links", "clusters", "tension_histogram"} <= set(SUMMARIES)


def test_packing_limit_boundary():
    assert _load("[size]\nn = 435\nbox = 20\n").n == 435
    with pytest.raises(SceneError, match="N_max = 435"):
        _load("[size]\nn = 436\nbox = 20\n")
