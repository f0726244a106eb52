"""Lenslet forward model -> .lfp -> white-image calibration -> decoding, against an analytic light field."""

from __future__ import annotations

import numpy as np
import pytest

from glassloc_ros.lightfield import LightFieldCamera
from glassloc_ros.lytro import decoder, lenslet
from glassloc_ros.lytro.capture import LytroCalibration, encode_calibration, encode_capture, nominal_error_px
from glassloc_ros.lytro.errors import DecodeError, LfpFormatError
from glassloc_ros.lytro.quality import estimate_shift, psnr_db
from glassloc_ros.lytro.synthetic import plane_lightfield

# A small Lytro-like camera (64x64 kept views -> 720x720 raw) with sub-pixel disparities.
CAM = LightFieldCamera(width=64, height=64, fx=200.0, fy=200.0, cx=31.5, cy=31.5, baseline_m=1e-3)
DEPTH = 0.25  # disparity -0.4 px per view step
GEOM = lenslet.LensletGeometry.for_camera(CAM, rotation_rad=1.3e-3, origin_x=5.37, origin_y=5.21)


@pytest.fixture(scope="module")
def decoded():
    truth = plane_lightfield(CAM, depth_m=DEPTH)
    rendered = plane_lightfield(lenslet.extended_camera(CAM), depth_m=DEPTH)
    white = lenslet.white_image(GEOM)
    cal = LytroCalibration(encode_calibration(GEOM, white=white))
    lf, timings = cal.decode(encode_capture(rendered, GEOM, capture_id="c1", white=white))
    return truth, lf, cal, timings


def test_white_image_calibration_recovers_the_grid(decoded):
    _, _, cal, _ = decoded
    # The metadata's nominal grid (1 um, 1 mrad rounding) is off by pixels at the far corner...
    nominal = decoder.LensGrid(
        (cal.nominal.origin_x, cal.nominal.origin_y),
        tuple(cal.nominal.col_vector),
        tuple(cal.nominal.row_vector),
        0,
        0.0,
    )
    assert nominal_error_px(GEOM, nominal) > 0.15
    # ... the white-image fit is within a few hundredths of a pixel everywhere.
    assert nominal_error_px(GEOM, cal.grid) < 0.05
    assert cal.grid.rms_residual_px < 0.1


def test_decoded_views_match_rendered(decoded):
    truth, lf, _, _ = decoded
    assert lf.camera == CAM and lf.views.shape == (7, 7, 64, 64, 3)
    psnr = np.array([[psnr_db(lf.views[s, t], truth.views[s, t]) for t in range(7)] for s in range(7)])
    print("PSNR per view (dB):\n", np.round(psnr, 1))
    assert np.median(psnr) > 45.0
    assert psnr.min() > 33.0  # the corner views suffer crosstalk from the diagonal neighbour lenses


def test_decoded_views_keep_subpixel_disparities(decoded):
    truth, lf, _, _ = decoded
    D = CAM.disparity_per_step(DEPTH)[0]
    c = CAM.centre
    worst = 0.0
    for s in range(7):
        for t in range(7):
            d = estimate_shift(lf.views[s, t], lf.views[c, c])
            worst = max(worst, float(np.max(np.abs(d - [(t - c) * D, (s - c) * D]))))
            # The estimator itself is exact on the rendered views.
            dt = estimate_shift(truth.views[s, t], truth.views[c, c])
            assert np.allclose(dt, [(t - c) * D, (s - c) * D], atol=0.005)
    print("worst disparity error (px):", worst)
    assert worst < 0.1


def test_kept_size_light_field_is_extended_and_decoded():
    """The simulator renders only the kept views; the model extrapolates the ring and margins."""
    truth = plane_lightfield(CAM, depth_m=0.4)
    white = lenslet.white_image(GEOM)
    cal = LytroCalibration(encode_calibration(GEOM, white=white))
    lf, _ = cal.decode(encode_capture(truth, GEOM, white=white))
    psnr = [psnr_db(lf.views[s, t], truth.views[s, t]) for s in range(1, 6) for t in range(1, 6)]
    assert min(psnr) > 40.0


def test_bad_inputs_raise_typed_errors(decoded):
    _, _, cal, _ = decoded
    with pytest.raises(LfpFormatError):
        cal.decode(b"not an lfp")
    with pytest.raises(LfpFormatError, match="whiteImage"):
        LytroCalibration(encode_capture(plane_lightfield(CAM, depth_m=0.4), GEOM))
    with pytest.raises(DecodeError):
        decoder.calibrate_white(np.zeros((100, 100)), pitch_px=10.0)
    with pytest.raises(DecodeError):
        cal.decoder.decode(np.zeros((10, 10), np.uint16))
    other = lenslet.LensletGeometry.for_camera(LightFieldCamera(width=32, height=32, fx=100.0, fy=100.0))
    with pytest.raises(DecodeError):
        lenslet.render_raw(plane_lightfield(CAM, depth_m=0.4), other)


@pytest.mark.parametrize("views", ["kept", "all"])
def test_fast_decoder_equals_the_reference_formulation(views):
    """The planned decoder (parity planes, blocked gather, separable bicubic) computes the reference's values.

    An odd-sized sensor with noise exercises the padding of the parity planes and every lens-edge rule.
    """
    cam = LightFieldCamera(width=24, height=20, fx=80.0, fy=80.0, cx=11.5, cy=9.5, baseline_m=1e-3)
    geom = lenslet.LensletGeometry.for_camera(cam, rotation_rad=2e-3, origin_x=5.1, origin_y=5.4, sensor_width=321)
    white = lenslet.white_image(geom)
    raw = lenslet.render_raw(
        plane_lightfield(lenslet.extended_camera(cam), depth_m=0.3), geom, white=white, noise_std=0.01,
        rng=np.random.default_rng(1234),
    )  # fmt: skip
    w12 = lenslet.quantise(white, geom)
    grid = decoder.calibrate_white(w12, pitch_px=geom.pitch_px, rotation_rad=0.0, origin_hint=(5.0, 5.0))
    dec = decoder.LensletDecoder(w12, geom, grid, views=views)
    fast, ref = dec.decode(raw), dec.decode_reference(raw)
    n = 7 if views == "kept" else 9
    assert fast.shape == ref.shape == (n, n, 28, 32, 3)
    assert float(ref.max()) > 0.5  # not a trivially empty decode
    np.testing.assert_allclose(fast, ref, rtol=0, atol=2e-6)
