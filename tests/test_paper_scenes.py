"""The built-in paper scenes run from the CLI and show the paper's trends (reduced size).

Reduced size: N = 100 in L = 10 d0 (the paper's density), 2 seeds, leap mode τ = 0.5
(docs/speed_accuracy.md: within the seed-to-seed spread of exact mode) so that each
scan costs seconds. Claims are asserted as differences of seed means larger than twice
their standard error (an ordering that holds by chance with probability < 3 %), or, where
the effect is large, as plain orderings of the means; the full-size numbers come from the
documented commands (docs/scenes.md).
"""

import json

import numpy as np
import pytest

from jaxnodule.internal import run_main as run_main

SMALL = ["--n", "100", "--box", "10", "--seeds", "0,1", "--leap-tau", "0.5", "--quiet"]
# four seeds where two left the outcome to chance (issue 19): with the kinetic geometry's
# trajectories (same distribution, other sample paths) both seed-0/1 checks below failed
SMALL4 = [*SMALL[:4], "--seeds", "0,1,2,3", *SMALL[6:]]


def _run(scene, tmp_path, *extra, args=SMALL):
    out = tmp_path / scene
    assert run_main([scene, *args, *extra, "--out", str(out)]) == 0
    return json.loads((out / "summary.json").read_text()), out


def _diff_z(a, b, n=2):
    """(mean_a − mean_b) / s.e. of the difference, from [mean, sd] pairs of n seeds each."""
    (ma, sa), (mb, sb) = a, b
    return (ma - mb) / max(np.sqrt((sa**2 + sb**2) / n), 1e-12)


@pytest.mark.slow
def test_paper_target_force_patterns_faster_for_larger_target_tension(tmp_path):
    s, out = _run("paper_target_force", tmp_path, "--t-end", "5")
    lab = s["labels"]
    S_end = {k: v["S_end"] for k, v in lab.items()}
    # Fig. param a: S grows faster the larger F*/F0
    assert _diff_z(S_end["F_star=4"], S_end["F_star=1"]) > 2, S_end
    assert _diff_z(S_end["F_star=2"], S_end["F_star=0.5"]) > 2, S_end
    means = [S_end[f"F_star={f}"][0] for f in ("4", "2", "1", "0.5")]
    assert means == sorted(means, reverse=True), means
    for name in ("S_t.png", "morphology_equal_S.png"):
        assert (out / name).stat().st_size > 5_000


@pytest.mark.slow
def test_paper_adhesion_smaller_alpha_gives_smaller_closer_clusters_at_equal_s(tmp_path):
    """Fig. adhAdj compares the α values at the same stage (S ≈ 3.5), not the same time:
    smaller α gives smaller clusters at a shorter spacing. At paper size (N = 400, L = 20:
    19 % of the cells in the fixed band, where the reduced N = 100 layers fixed 36-56 %),
    α = 0.3 against 0.01, four seeds, leap 0.5, 24 h, compared at the scene's equal-S level
    (80 % of the lowest maximum S of any run). Measured (24 h, level S = 2.40, reached at
    3.8 ± 0.1 and 15.0 ± 1.1 h; mean ± sd over seeds): mean cluster size 11.2 ± 1.2
    against 8.2 ± 0.8 cells (z = 4.1), characteristic spacing 8.6 ± 1.8 against
    4.4 ± 0.6 d0 (z = 4.4); to 30 h, 13.0 against 9.0 and 8.5 against 4.3. The old check, at a
    fixed 6 h in a 10 d0 box, compared α = 0.01 layers that had not patterned yet with
    patterned α = 0.3 ones: the speed of patterning, not its scale."""
    from jaxnodule.internal import _scene_dir

    text = _scene_dir().joinpath("paper_adhesion.toml").read_text(encoding="utf-8")
    assert "alpha = [0.3, 0.1, 0.03, 0.01]" in text
    toml = tmp_path / "paper_adhesion.toml"
    toml.write_text(text.replace("alpha = [0.3, 0.1, 0.03, 0.01]", "alpha = [0.3, 0.01]"))
    out = tmp_path / "adh"
    args = ["--seeds", "0,1,2,3", "--leap-tau", "0.5", "--quiet", "--t-end", "24"]
    assert run_main([str(toml), *args, "--out", str(out)]) == 0
    eq = json.loads((out / "summary.json").read_text())["equal_S"]
    hi, lo = eq["alpha=0.3,beta=0.3"], eq["alpha=0.01,beta=0.01"]
    assert hi["S_level"] > 2.0  # both patterned (the initial layer has S ≈ 0.8)
    assert hi["t_h"][0] < lo["t_h"][0]  # the same stage, reached at different times
    size = _diff_z(hi["cluster_mean_size"], lo["cluster_mean_size"], 4)
    spacing = _diff_z(hi["characteristic_spacing"], lo["characteristic_spacing"], 4)
    assert size > 2 and spacing > 2, (size, spacing, hi, lo)
    assert (out / "morphology_equal_S.png").stat().st_size > 5_000


@pytest.mark.slow
def test_paper_time_course_snapshots_show_holes_opening(tmp_path):
    out = tmp_path / "tc.npz"
    args = ["paper_time_course", "--n", "100", "--box", "10", "--leap-tau", "0.5", "--quiet"]
    assert run_main([*args, "--out", str(out)]) == 0
    s = json.loads((tmp_path / "tc_summary.json").read_text())
    snaps = s["snapshots"]
    assert [p["t_h"] for p in snaps] == [2.5, 7.5, 13.0, 16.0]
    S = [p["S"][0] for p in snaps]
    holes = [p["hole_fraction"][0] for p in snaps]
    # Fig. model_dev: S rises and cell-free area grows from 2.5 h to the late frames
    assert S[2] > S[0] + 0.5 and S[3] > S[0] + 0.5, S
    assert holes[3] > holes[0], holes
    assert (tmp_path / "tc_time_course.png").stat().st_size > 10_000


ROCK_SMALL = """
[scene]
name = "rock_inhibitor"
description = "reduced Y27632 experiment: F* 2 -> 0.1 F0 from 8 h to 20 h"
seeds = [0, 1]
[size]
n = 100
box = 10.0
[numerics]
leap_tau = 0.5
[output]
frame_interval_min = 30.0
t_end_h = 24.0
[[schedule.step]]
start_h = 8.0
end_h = 20.0
F_star = 0.1
"""


@pytest.mark.slow
def test_rock_inhibitor_arrests_compaction_until_wash_out(tmp_path):
    scene = tmp_path / "rock.toml"
    scene.write_text(ROCK_SMALL)
    out = tmp_path / "rock"
    assert run_main([str(scene), "--quiet", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    e = s["labels"][""]
    t, S = np.asarray(e["t_h"]), np.asarray(e["S_mean"])

    def at(h):
        return S[np.argmin(np.abs(t - h))]

    # compaction nearly stops while F* is low, and resumes once it is restored
    during = (at(20) - at(10)) / 10  # per hour, after the elastic response to the drop
    after = (at(24) - at(20)) / 4
    assert after > during + 0.03, (during, after)
    assert "spread" in s and len(s["spread"]["run"]["mean_rg"]) == len(s["spread"]["run"]["t_h"])
    assert (out / "nodule_spread.png").stat().st_size > 5_000

    # Lateral spreading while F* is low (Fig. dev_ROCK), in every seed: the cells re-cover
    # the substrate (cell-free fraction falls within 4 h of the drop) and the densest piles
    # thin (90th percentile of the local density falls); after the wash-out the holes
    # open again. Measured (seeds 0, 1): cell-free 0.362 -> 0.320 and 0.348 -> 0.272 from
    # 8 to 12 h, then 0.320 -> 0.442 and 0.285 -> 0.452 from 20 to 24 h; rho90 2.14 ->
    # 1.84 and 1.93 -> 1.74. The bounds are about half the smallest measured change.
    sp = s["spread"]["run"]
    th = np.asarray(sp["t_h"])
    holes, rho90 = np.asarray(sp["hole_fraction_per_seed"]), np.asarray(sp["rho90_per_seed"])
    assert holes.shape == rho90.shape == (2, th.size)

    def col(a, h):
        return a[:, np.argmin(np.abs(th - h))]

    assert np.all(col(holes, 12) < col(holes, 8) - 0.02), holes
    assert np.all(col(rho90, 12) < 0.95 * col(rho90, 8)), rho90
    assert np.all(col(holes, 24) > col(holes, 20) + 0.05), holes


@pytest.mark.slow
def test_paper_target_force_low_force_layers_keep_sparse_interiors_at_equal_s(tmp_path):
    """Fig. Ftgt at equal S: for F* < F0 part of the layer stays far (> 2 d0) from every
    cell-free area ("the particle density remains low far from such boundaries"), while
    for F* > F0 nearly every cell sits in a strand or nodule next to a hole. Measured at
    N = 400 (docs/scenes.md): interior fraction 0.24 against 0.02 at S = 3.85; here
    (N = 100, seeds 0 and 1, 60 h, certified geometry) measured 0.62 against 0.31 at
    S = 1.7. Now four seeds and 90 h: with seeds 0-3 at 60 h one F* = 0.5 layer had not
    patterned (the common level 0.8 x min max S was 0.92, below the 1.5 required)."""
    from jaxnodule.internal import _scene_dir

    text = _scene_dir().joinpath("paper_target_force.toml").read_text(encoding="utf-8")
    assert "F_star = [4.0, 2.0, 1.0, 0.5]" in text
    toml = tmp_path / "paper_target_force.toml"
    toml.write_text(text.replace("F_star = [4.0, 2.0, 1.0, 0.5]", "F_star = [4.0, 0.5]"))
    out = tmp_path / "tf"
    # F* = 0.5 needs ~50 h to pattern at this size (S = 2 at 28-54 h over seeds 0-3), with
    # a wide spread between seeds
    assert run_main([str(toml), *SMALL4, "--t-end", "90", "--out", str(out)]) == 0
    eq = json.loads((out / "summary.json").read_text())["equal_S"]
    hi, lo = eq["F_star=4"], eq["F_star=0.5"]
    assert lo["S_level"] > 1.5  # both are patterned, not the initial layer (S ≈ 0.8)
    assert lo["interior_fraction"][0] - hi["interior_fraction"][0] > 0.15, (lo, hi)
    assert _diff_z(lo["interior_fraction"], hi["interior_fraction"], 4) > 2, (lo, hi)
