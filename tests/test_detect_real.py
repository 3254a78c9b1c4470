"""The detector on frames made outside the project (tests/real_scenes.py: numpy and OpenCV, never the renderer).

Every condition: no spot reported as found more than 1 px from its truth; the textured panel of std 4 grey levels
within 0.15 px RMS. The plane test (identify.py) on a spot moved along its segment; the border rule; the refusal of
non-finite and oversized images (``detect``); the summary of a run that never measured its errors.
"""

from __future__ import annotations

import json
import struct
import zlib

import cv2
import numpy as np
import pytest
from real_scenes import CONDITIONS, READ_NOISE, _spot, _texture, make_frame

from ptp_drake.cli.main import main
from ptp_drake.config import load_scenario
from ptp_drake.errors import ConfigError
from ptp_drake.sensing.detect import detect, detect_blobs
from ptp_drake.sensing.identify import EpipolarModel, identify

#: Frames per condition.
N_FRAMES = 10
#: The channels tried on the colour conditions.
COLOUR_CHANNELS = ("red", "red-excess", "gray")


def _run(condition: str, channel: str | None, n: int = N_FRAMES, scenario: str = "coarse"):
    """(errors of the spots reported found (px), counts ok / missing / ambiguous) over n frames."""
    sc = load_scenario(scenario)
    model = EpipolarModel.from_scenario(sc)
    errors, counts = [], {"ok": 0, "missing": 0, "ambiguous": 0}
    for seed in range(n):
        img, px = make_frame(condition, seed, scenario)
        det = detect(img, model, sc.sensing, channel=channel if img.ndim == 3 else None)
        for i, status in enumerate(det.identification.status):
            counts[status] += 1
            if det.valid[i]:
                errors.append(float(np.linalg.norm(det.pixels[i] - px[i])))
    return np.array(errors), counts


@pytest.mark.parametrize(
    "condition, channel",
    [(c, None) for c in CONDITIONS if c not in ("rgb", "jpeg420")]
    + [(c, ch) for c in ("rgb", "jpeg420") for ch in COLOUR_CHANNELS],
)
def test_no_spot_reported_found_far_from_its_truth(condition, channel):
    """No spot reported as found more than 1 px from its truth, and at least 90 % of the spots found (measured:
    all of them on these frames, docs/sensing.md)."""
    errors, counts = _run(condition, channel)
    assert errors.size and errors.max() <= 1.0, (condition, channel, errors.max())
    assert counts["ok"] >= 0.9 * 4 * N_FRAMES, counts


def test_rms_on_a_texture_of_std_4_grey_levels():
    errors, counts = _run("texture4", None, n=20)
    assert counts["ok"] >= 0.9 * 80
    assert np.sqrt(np.mean(errors**2)) < 0.15


def _frame_with_spots(sc, pixels, seed=0):
    """A plain grey frame (level 70, read noise) with a Gaussian spot of peak 150 at each pixel (n, 2)."""
    rng = np.random.default_rng(seed)
    img = np.full((sc.intrinsics.height, sc.intrinsics.width), 70.0, np.float32)
    for c in pixels:
        _spot(img, c, 2.0, 150.0)
    img += rng.normal(0.0, READ_NOISE, img.shape).astype(np.float32)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def _true_and_moved(sc, shift_px):
    """The true pixels of a clean frame of the ideal scenario, and the same with spot 1 moved along its segment."""
    model = EpipolarModel.from_scenario(sc)
    _, px = make_frame("clean", 3, "ideal")
    a, b = model.segments()[0]
    moved = px.copy()
    moved[0] += shift_px * (b - a) / np.linalg.norm(b - a)
    return model, px, moved


def test_a_spot_off_the_plane_of_the_three_others_is_not_reported():
    """Spot 1 moved 15 px along its epipolar segment (so still on it): the four no longer lie on one plane (the
    ideal scenario's model is exact, tolerance 3 px): every laser ambiguous, the reason said; with the true spot
    also in the image, the true one is taken."""
    sc = load_scenario("ideal")
    model, px, moved = _true_and_moved(sc, 15.0)
    np.testing.assert_allclose(model.plane_residuals(px), 0.0, atol=1e-6)
    assert model.plane_residuals(moved).max() > 3.0
    det = detect(_frame_with_spots(sc, moved), model, sc.sensing)
    assert not det.valid.any() and det.identification.status == ["ambiguous"] * 4
    assert "no set of four candidates lies on one plane" in det.identification.message()
    det = detect(_frame_with_spots(sc, np.vstack([px, moved[:1]])), model, sc.sensing)
    assert det.all_valid
    np.testing.assert_allclose(det.pixels, px, atol=0.3)
    # without the plane test the moved spot alone is taken
    alone = identify(moved, model, sc.sensing.epipolar_tolerance_px)
    assert alone.all_valid and np.linalg.norm(alone.pixels[0] - px[0]) > 14.0


def test_a_spot_centre_1_5_px_from_the_border_is_measured():
    """The border rule the docs state: a spot whose centre is 1.5 px from the image's edge (v = 1.0: the edge is at
    v = -0.5) is measured, to 0.1 px; one 1.3 px from it (v = 0.8) is not."""
    sc = load_scenario("ideal")
    for v, found in ((1.0, True), (0.8, False)):
        img = _frame_with_spots(sc, [(300.3, v)])
        b = detect_blobs(img)
        assert len(b) == int(found)
        if found:
            np.testing.assert_allclose(b.centroids[0], (300.3, v), atol=0.1)


def test_a_non_finite_image_is_refused():
    sc = load_scenario("ideal")
    img = np.full((sc.intrinsics.height, sc.intrinsics.width), 0.3, np.float32)
    img[10, 20] = np.nan
    with pytest.raises(ConfigError, match=r"1 non-finite pixel.*row 10, column 20"):
        detect(img, EpipolarModel.from_scenario(sc), sc.sensing)


def _png_header(path, width, height):
    """A PNG whose IHDR declares width x height (8-bit grey) and whose data is one tiny IDAT: never decodable."""

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\x00" * 16)))
    return path


def test_detect_refuses_non_finite_and_oversized_images(tmp_path, capsys):
    """A float TIFF with one NaN or one +inf pixel: refused with its reason on one line, nothing on stdout for it,
    the other images reported, exit 2. A PNG header declaring 100000 x 100000 px: refused before any decoding."""
    img, _ = make_frame("clean", 0)
    good = tmp_path / "good.png"
    cv2.imwrite(str(good), img)
    bad = {}
    for name, value in (("nan", np.nan), ("inf", np.inf)):
        f = img.astype(np.float32) / 255.0
        f[100, 200] = value
        bad[name] = tmp_path / f"{name}.tiff"
        assert cv2.imwrite(str(bad[name]), f)
    assert (
        main(["detect", str(good), str(bad["nan"]), str(good), str(bad["inf"]), "--scenario", "coarse", "--json"]) == 2
    )
    out, err = capsys.readouterr()
    assert [json.loads(s)["image"] for s in out.splitlines()] == [str(good), str(good)]
    lines = err.splitlines()
    refused = [s for s in lines if "non-finite" in s]
    assert len(refused) == 2 and "Traceback" not in err
    assert str(bad["nan"]) in refused[0] and str(bad["inf"]) in refused[1]
    assert all("1 non-finite pixel(s) (NaN or inf), the first at row 100, column 200" in s for s in refused)
    huge = _png_header(tmp_path / "huge.png", 100000, 100000)
    assert main(["detect", str(good), str(huge), "--scenario", "coarse"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "Traceback" not in err and len(err.splitlines()) == 1
    assert "declares 100000x100000 px in its header, over the limit" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["good.png", "huge.png", "inf.tiff", "nan.tiff"]


@pytest.mark.slow
def test_a_run_that_never_measured_its_errors(tmp_path, capsys):
    """misaligned-in-image with the nominal sensor: its epipolar lines miss the spots, no frame has all four: the
    run ends with never_measured, exit 1, null error norms, empty e cells in every CSV row."""
    out = tmp_path / "run"
    args = ["simulate", "--sensing", "rendered", "--sensor", "nominal", "--scenario", "misaligned-in-image"]
    assert main([*args, "--out", str(out), "--no-plots"]) == 1
    err = capsys.readouterr().err
    assert "never_measured" in err and "last frame with all four spots" not in err
    s = json.loads((out / "summary.json").read_text())
    assert s["reason"] == "never_measured" and s["converged"] is False
    assert s["initial_error_norm"] is None and s["final_error_norm"] is None
    rows = (out / "trajectory.csv").read_text().splitlines()
    header = rows[0].split(",")
    e_cols = [i for i, h in enumerate(header) if h.startswith("e")]
    assert len(rows) > 2 and e_cols
    assert all(all(r.split(",")[i] == "" for i in e_cols) for r in rows[1:])


def test_a_spot_touching_a_dimmer_blob_is_measured_alone():
    """A spot (peak 150, sigma 2 px) touching a broad dimmer blob (peak 40, sigma 5 px, 7 px away): the two are
    one connected blob above the threshold, but the spot is measured on its own pixels (to 0.4 px, measured 0.24 px;
    the merged blob's centroid is 3.4 px off) and keeps its size (minor std within 25 % of 2 px)."""
    sc = load_scenario("ideal")
    img = _frame_with_spots(sc, [(300.4, 200.7)]).astype(np.float32)
    _spot(img, (307.4, 200.7), 5.0, 40.0)
    b = detect_blobs(np.clip(np.round(img), 0, 255).astype(np.uint8))
    assert len(b) == 1
    np.testing.assert_allclose(b.centroids[0], (300.4, 200.7), atol=0.4)
    assert abs(b.sigmas[0, 0] / 2.0 - 1.0) < 0.25


def test_laser_on_off_differencing(tmp_path, capsys):
    """A texture of std 20 grey levels, the frame with the lasers on and one with them off (fresh read noise):
    `detect --background OFF` finds the four spots in the difference, to 0.3 px (without it, on that texture,
    no spot is reported more than 1 px off either)."""
    sc = load_scenario("coarse")
    _, px = make_frame("clean", 1)
    rng = np.random.default_rng(7)
    shape = (sc.intrinsics.height, sc.intrinsics.width)
    scene = 70.0 + _texture(rng, shape, 20.0)
    spots = np.zeros(shape, np.float32)
    for c in px:
        _spot(spots, c, 2.0, 150.0)

    def frame(img):
        return np.clip(np.round(img + rng.normal(0.0, READ_NOISE, shape)), 0, 255).astype(np.uint8)

    on, off = frame(scene + spots), frame(scene)
    model = EpipolarModel.from_scenario(sc)
    plain = detect(on, model, sc.sensing)
    assert all(np.linalg.norm(plain.pixels[i] - px[i]) <= 1.0 for i in range(4) if plain.valid[i])
    det = detect(on, model, sc.sensing, background=off)
    assert det.all_valid
    np.testing.assert_allclose(det.pixels, px, atol=0.3)
    cv2.imwrite(str(tmp_path / "on.png"), on)
    cv2.imwrite(str(tmp_path / "off.png"), off)
    args = ["detect", str(tmp_path / "on.png"), "--background", str(tmp_path / "off.png"), "--scenario", "coarse"]
    assert main([*args, "--json"]) == 0
    np.testing.assert_allclose(np.array(json.loads(capsys.readouterr().out)["spots"]), det.pixels, atol=1e-9)
    with pytest.raises(ConfigError, match="background"):
        detect(on, model, sc.sensing, background=off[:100])
