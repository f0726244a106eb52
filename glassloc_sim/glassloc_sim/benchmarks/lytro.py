"""``glassloc-bench lytro``: decode time, loopback download throughput, decoded image quality, parser fuzzing.

A textured plane at 0.30 m (analytic, so every view's sub-pixel disparity is known: -0.176 px per view step
for the default Lytro-like camera) is rendered for the decoder's full 9x9 grid of 328x328 sub-apertures, put
through the hexagonal lenslet forward model (3280x3280 12-bit Bayer, about 16 MB .lfp), served by the camera
emulator over loopback and captured with the real client, pipeline and decoder.

- ``decode_seconds_per_view``: seconds to decode one capture (one light-field viewpoint, as the paper's "2
  minutes per view"): .lfp parse + sha1 + devignetting, demosaicing, slicing, hex-to-rect resampling of the 7x7
  kept views; median of the captures. The once-per-camera white-image calibration and plan are in params, and
  so is the same raw decoded by the reference (unplanned) formulation, for a load-independent speedup.
- ``download_mb_per_s``: .lfp bytes / download seconds over loopback (1 MiB chunks), median.
- ``psnr_db_min`` / ``psnr_db_median``: decoded kept views against the rendered ones (49 views).
- ``decoded_disparity_error_px``: worst |estimated - analytic| shift of any decoded view against the decoded
  centre view (global Lucas-Kanade estimate, 6 px border).
- ``fuzz_cases`` / ``fuzz_crashes``: mutation fuzzing of the .lfp and protocol parsers.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from glassloc_ros.lightfield import LightFieldCamera
from glassloc_ros.lytro import ClientConfig, LytroCapturer, LytroClient, extended_camera
from glassloc_ros.lytro.capture import nominal_error_px
from glassloc_ros.lytro.fuzz import run_fuzz
from glassloc_ros.lytro.lenslet import LensletGeometry
from glassloc_ros.lytro.lfp import decode_raw_capture
from glassloc_ros.lytro.quality import estimate_shift, psnr_db
from glassloc_ros.lytro.synthetic import plane_lightfield
from glassloc_sim.lytro_emulator.server import LytroEmulator

DEPTH_M = 0.30


def _png(path: Path, rgb: np.ndarray) -> None:
    cv2.imwrite(str(path), cv2.cvtColor(np.clip(rgb * 255 + 0.5, 0, 255).astype(np.uint8), cv2.COLOR_RGB2BGR))


def run(*, quick: bool, out_dir: Path, progress: Callable[[str], None]) -> dict:
    size = 128 if quick else 320
    captures = 2 if quick else 3
    cam = LightFieldCamera.scaled(size)
    geom = LensletGeometry.for_camera(cam)
    progress(f"rendering the analytic light field ({cam.grid + 2}x{cam.grid + 2} views of {size + 8} px)")
    rendered = plane_lightfield(extended_camera(cam), depth_m=DEPTH_M)
    truth = plane_lightfield(cam, depth_m=DEPTH_M)
    D = float(cam.disparity_per_step(DEPTH_M)[0])

    def source(stamp_ns: int):
        return rendered

    decode_s, mbps, total_s = [], [], []
    with tempfile.TemporaryDirectory() as tmp, LytroEmulator(source, geom, chunk_limit=1 << 20) as emu:
        client = LytroClient(ClientConfig(host="127.0.0.1", port=emu.port, chunk_size=1 << 20, io_timeout_s=120))
        cap = LytroCapturer(client, tmp, progress=progress)
        t = time.perf_counter()
        cap._calibrate()
        calib_s = time.perf_counter() - t
        for k in range(captures):
            progress(f"capture {k + 1}/{captures}")
            t = time.perf_counter()
            res = cap.capture(label=f"bench{k}")
            if not res.success:
                raise RuntimeError(f"capture failed: {res.status.value}: {res.reason}")
            total_s.append(time.perf_counter() - t)
            tm = res.timings
            decode_s.append(tm["decode_total_s"])
            mbps.append(tm["download_bytes"] / 1e6 / tm["download_s"])
        lf = res.light_field
        lfp_bytes = len(res.lfp_bytes)
        grid_err = nominal_error_px(geom, cap.calibration.grid)
        # The same raw through the straightforward formulation, in the same run: the speedup does not depend
        # on how busy the shared cores are, unlike the absolute seconds.
        progress("timing the reference (unplanned) decoder on the last capture")
        raw = decode_raw_capture(res.lfp_bytes).bayer
        decoder = cap.calibration.decoder
        decoder.decode_reference(raw)  # builds its masks once
        t = time.perf_counter()
        decoder.decode_reference(raw)
        reference_s = time.perf_counter() - t
        t = time.perf_counter()
        decoder.decode(raw)
        fast_s = time.perf_counter() - t
        decoder._reference = None

    progress("measuring PSNR and disparities")
    g, c = cam.grid, cam.centre
    psnr = np.array([[psnr_db(lf.views[s, t], truth.views[s, t]) for t in range(g)] for s in range(g)])
    disp_err = np.zeros((g, g))
    for s in range(g):
        for t in range(g):
            d = estimate_shift(lf.views[s, t], lf.views[c, c])
            disp_err[s, t] = np.max(np.abs(d - [(t - c) * D, (s - c) * D]))

    out_dir.mkdir(parents=True, exist_ok=True)
    _png(out_dir / "lytro_centre_decoded.png", lf.centre_view)
    _png(out_dir / "lytro_centre_rendered.png", truth.centre_view)
    err = np.abs(lf.centre_view - truth.centre_view)
    _png(out_dir / "lytro_centre_abs_error_x10.png", np.clip(err * 10, 0, 1))
    mosaic = np.concatenate([np.concatenate(list(lf.views[s, :, ::4, ::4]), axis=1) for s in range(g)], axis=0)
    _png(out_dir / "lytro_decoded_views_grid.png", mosaic)
    progress("fuzzing the parsers")
    fz = run_fuzz(20_000 if quick else 200_000, progress=progress)

    return {
        "params": {
            "camera": cam.to_dict(),
            "sensor_px": [geom.sensor_width, geom.sensor_height],
            "lens_pitch_px": geom.pitch_px,
            "depth_m": DEPTH_M,
            "disparity_px_per_step": D,
            "captures": captures,
            "lfp_bytes": lfp_bytes,
            "calibration_and_plan_s": round(calib_s, 3),
            "calibrated_grid_max_error_px": round(grid_err, 4),
            "capture_total_s_median": round(float(np.median(total_s)), 3),
            "decode_s_per_subaperture": round(float(np.median(decode_s)) / g**2, 4),
            "decode_s_all_captures": [round(x, 3) for x in decode_s],
            "decoder_workers": cap.calibration.decoder.workers,
            "reference_decoder_s": round(reference_s, 3),
            "fast_decoder_s_same_raw": round(fast_s, 3),
            "speedup_vs_reference": round(reference_s / fast_s, 2),
            "psnr_db_per_view": np.round(psnr, 2).tolist(),
            "disparity_error_px_per_view": np.round(disp_err, 4).tolist(),
            "fuzz_max_case_ms": round(fz.max_case_s * 1000, 2),
        },
        "metrics": {
            "decode_seconds_per_view": round(float(np.median(decode_s)), 3),
            "download_mb_per_s": round(float(np.median(mbps)), 1),
            "psnr_db_min": round(float(psnr.min()), 2),
            "psnr_db_median": round(float(np.median(psnr)), 2),
            "decoded_disparity_error_px": round(float(disp_err.max()), 4),
            "fuzz_cases": fz.cases,
            "fuzz_crashes": fz.crashes,
        },
    }
