"""Time-lapse movies to kymographs (jaxnodule/_io/_movie.py; issue 17, part 3).

Independent references, and the mutant each catches:

* a straight line of integer length, any width, against scikit-image's
  ``measure.profile_line`` (its own sampler, max and mean across the width): catches a
  wrong perpendicular direction or spacing, off-by-one samples, max/mean swapped;
* an image that is a linear function of (x, y), which bilinear interpolation reproduces
  exactly, so every sample's position along an L-shaped polyline is known: catches
  sampling that is not 1 px in arc length across a corner, or x and y swapped;
* a shrinking disc written as OME-TIFF and as an ImageJ hyperstack with physical units
  in the metadata: the rate from the kymograph must be the disc's 2·dR/dt in µm/h,
  written from the construction; catches a pixel size or frame interval read in the
  wrong unit (s vs min, nm vs µm) or not at all;
* channel selection and Z projection on a 2-channel T x Z hyperstack where only one
  channel holds the disc.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jaxnodule as jn
from jaxnodule.internal import cli_main

tifffile = pytest.importorskip("tifffile")
skimage_measure = pytest.importorskip("skimage.measure")

PX_UM = 1.3  # pixel size, µm
DT_MIN = 10.0  # frame interval, min
R0, V = 20.0, 0.5  # disc radius (px) and shrink speed (px per frame)
T, NY, NX = 12, 64, 72
CENTRE = (36.0, 31.0)  # (x, y) px
RATE = 2 * V * PX_UM / (DT_MIN / 60.0)  # extent shrinkage, µm/h: 7.8


def _disc_movie(seed=0):
    """(T, Y, X) a bright disc of radius R0 − V t on a dim background, 2 % noise."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:NY, 0:NX].astype(float)
    r = np.hypot(x - CENTRE[0], y - CENTRE[1])
    frames = []
    for t in range(T):
        disc = 1.0 / (1.0 + np.exp((r - (R0 - V * t)) / 0.7))
        frames.append(100 + 900 * disc + 20 * rng.standard_normal(r.shape))
    return np.asarray(frames)


LINE = f"{CENTRE[0] - 30},{CENTRE[1]},{CENTRE[0] + 30},{CENTRE[1]}"


@pytest.fixture(scope="module")
def ome_movie(tmp_path_factory):
    path = tmp_path_factory.mktemp("movies") / "disc.ome.tif"
    tifffile.imwrite(
        path,
        _disc_movie().astype(np.uint16),
        ome=True,
        metadata={
            "axes": "TYX",
            "PhysicalSizeX": PX_UM,
            "PhysicalSizeXUnit": "µm",
            "PhysicalSizeY": PX_UM,
            "TimeIncrement": DT_MIN * 60,
            "TimeIncrementUnit": "s",
        },
    )
    return path


def test_straight_line_matches_scikit_image_profile_line():
    rng = np.random.default_rng(1)
    img = rng.random((40, 50))
    src = np.array([12.0, 9.0])  # (x, y), px
    dst = src + np.array([9.0, 12.0])  # 15 px exactly (3-4-5): 16 samples in both samplers
    movie = jn.Movie(np.stack([img] * 3)[:, None], 1.0, 1.0, "TYX", "random")
    for width in (1, 4, 5):
        for projection, reduce in (("max", np.max), ("mean", np.mean)):
            ours = jn.movie_kymograph(
                movie, [src, dst], width=width, projection=projection, normalise=False
            ).data[0]
            ref = skimage_measure.profile_line(
                img, src[::-1], dst[::-1], linewidth=width, order=1, reduce_func=reduce
            )
            assert ours.shape == ref.shape == (16,)
            np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-12)


def test_polyline_samples_every_pixel_of_arc_length_across_corners():
    y, x = np.mgrid[0:30, 0:40].astype(float)
    plane = 3.0 * x + 100.0 * y  # bilinear interpolation reproduces it exactly
    movie = jn.Movie(np.stack([plane] * 3)[:, None], 0.5, 2.0, "TYX", "plane")
    pts = [(5.0, 4.0), (15.0, 4.0), (15.0, 10.0), (11.5, 10.0)]  # 10 + 6 + 3.5 px
    k = jn.movie_kymograph(movie, pts, normalise=False)
    s = np.arange(20.0)  # 0 .. 19 px of the 19.5 px polyline
    xs = np.where(s <= 10, 5 + s, np.where(s <= 16, 15.0, 15 - (s - 16)))
    ys = np.where(s <= 10, 4.0, np.where(s <= 16, 4 + (s - 10), 10.0))
    np.testing.assert_allclose(k.data[0], 3 * xs + 100 * ys, atol=1e-9)
    np.testing.assert_allclose(k.x_um, 0.5 * s)
    np.testing.assert_allclose(k.t_h, [0, 2 / 60, 4 / 60])


def test_ome_movie_units_and_the_rate_of_a_shrinking_disc(ome_movie):
    movie = jn.read_movie(ome_movie)
    assert movie.pixel_size_um == pytest.approx(PX_UM)
    assert movie.frame_interval_min == pytest.approx(DT_MIN)
    assert movie.data.shape == (T, 1, NY, NX)
    kymo = jn.movie_kymograph(movie, LINE, width=3)
    res = jn.contraction_rate(kymo)
    assert res.n_aggregates == 1
    # the disc's diameter shrinks by 2 V px per frame; sub-pixel edges, 2 % noise
    assert res.rate_um_per_h == pytest.approx(RATE, rel=0.03), res.rate_um_per_h


def test_imagej_hyperstack_channel_and_z_projection(tmp_path):
    disc = _disc_movie(seed=2)
    noise = np.random.default_rng(3).normal(300, 20, disc.shape)
    # T, Z, C, Y, X: the disc is in channel 1 and in Z slice 1 only
    stack = np.empty((T, 2, 2) + disc.shape[1:])
    stack[:, :, 0] = noise[:, None]
    stack[:, 0, 1] = noise
    stack[:, 1, 1] = disc
    path = tmp_path / "hyper.tif"
    px, dt_s = 0.65, 300.0
    tifffile.imwrite(
        path,
        stack.astype(np.uint16),
        imagej=True,
        resolution=(1 / px, 1 / px),
        metadata={"axes": "TZCYX", "unit": "um", "finterval": dt_s},
    )
    with pytest.raises(jn.KymographError, match="Z slices; project Z"):
        jn.read_movie(path)
    movie = jn.read_movie(path, z_project="max")
    assert movie.pixel_size_um == pytest.approx(px)
    assert movie.frame_interval_min == pytest.approx(dt_s / 60)
    with pytest.raises(jn.KymographError, match="2 channels; choose one"):
        jn.movie_kymograph(movie, LINE)
    res = jn.contraction_rate(jn.movie_kymograph(movie, LINE, channel=1, width=3))
    assert res.rate_um_per_h == pytest.approx(2 * V * px / (dt_s / 3600), rel=0.03)


def test_cli_kymograph_then_rate_equals_rate_on_the_movie(ome_movie, tmp_path, capsys):
    out = tmp_path / "k.tif"
    assert (
        cli_main(["kymograph", str(ome_movie), "--line", LINE, "--width", "3", "--out", str(out)])
        == 0
    )
    capsys.readouterr()
    assert cli_main(["rate", str(out), "--json"]) == 0
    two_step = json.loads(capsys.readouterr().out)
    assert cli_main(["rate", str(ome_movie), "--line", LINE, "--width", "3", "--json"]) == 0
    one_step = json.loads(capsys.readouterr().out)
    # the raw image is 16-bit: the two agree to its quantisation
    assert two_step["rate_um_per_h"] == pytest.approx(one_step["rate_um_per_h"], rel=1e-3)
    assert one_step["rate_um_per_h"] == pytest.approx(RATE, rel=0.03)


def test_bad_movies_and_lines_name_the_fix(tmp_path):
    plain = tmp_path / "plain.tif"
    tifffile.imwrite(plain, _disc_movie().astype(np.uint16))  # no physical units
    movie = jn.read_movie(plain)
    assert movie.pixel_size_um is None
    with pytest.raises(jn.KymographError, match="--pixel-size"):
        jn.movie_kymograph(movie, LINE)
    movie = jn.read_movie(plain, pixel_size_um=PX_UM, frame_interval_min=DT_MIN)
    with pytest.raises(jn.KymographError, match="leave the 72 x 64 px frame"):
        jn.movie_kymograph(movie, "0,0,80,0")
    with pytest.raises(jn.KymographError, match="even number"):
        jn.movie_kymograph(movie, "1,2,3")
    with pytest.raises(jn.KymographError, match="width"):
        jn.movie_kymograph(movie, LINE, width=0)
    rgb = tmp_path / "rgb.tif"
    tifffile.imwrite(rgb, np.zeros((4, 16, 16, 3), np.uint8), photometric="rgb")
    with pytest.raises(jn.KymographError, match="RGB"):
        jn.read_movie(rgb)
    short = tmp_path / "short.tif"
    tifffile.imwrite(short, np.zeros((2, 16, 16), np.uint16))
    with pytest.raises(jn.KymographError, match="at least 3"):
        jn.read_movie(short)
    with pytest.raises(jn.KymographError, match="does not exist"):
        jn.read_movie(tmp_path / "missing.tif")


def test_a_single_image_is_not_a_movie(tmp_path):
    path = tmp_path / "one.tif"
    tifffile.imwrite(path, np.zeros((16, 16), np.uint16))
    with pytest.raises(jn.KymographError, match="single 2D image, not a movie"):
        jn.read_movie(path)


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    head=st.sampled_from([b"II*\x00", b"MM\x00*", b"II+\x00", b""]), body=st.binary(max_size=400)
)
def test_fuzz_random_bytes_raise_only_kymograph_error(tmp_path, head, body):
    path = tmp_path / "fuzz.tif"
    path.write_bytes(head + body)
    try:
        jn.read_movie(path, pixel_size_um=1.0, frame_interval_min=1.0)
    except jn.KymographError:
        pass


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    shape=st.tuples(st.integers(1, 5), st.integers(1, 3), st.integers(1, 9), st.integers(1, 9)),
    line=st.lists(st.one_of(st.floats(-3, 12), st.just(float("nan"))), min_size=0, max_size=7),
    width=st.integers(-1, 4),
    data=st.data(),
)
def test_fuzz_small_movies_and_lines_raise_only_kymograph_error(tmp_path, shape, line, width, data):
    arr = data.draw(st.sampled_from(["random", "constant"]))
    movie = np.random.default_rng(0).random(shape) if arr == "random" else np.ones(shape)
    path = tmp_path / "m.tif"
    tifffile.imwrite(
        path, (movie * 1000).astype(np.uint16), photometric="minisblack", metadata={"axes": "TCYX"}
    )
    try:
        m = jn.read_movie(path, pixel_size_um=1.0, frame_interval_min=1.0)
        k = jn.movie_kymograph(
            m,
            np.asarray(line).reshape(-1, 2) if len(line) % 2 == 0 else line,
            width=width,
            channel=0,
        )
        assert np.all(np.isfinite(k.data))
    except jn.KymographError:
        pass
