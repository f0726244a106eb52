"""Raw captures and calibration files as the camera stores them, and their decoding into a LightField.

The camera side (emulator) turns a light field into a raw .lfp (:func:`encode_capture`) and serves a white
image as its calibration file (:func:`encode_calibration`). The driver side calibrates the lens grid from the
white image once (:class:`LytroCalibration`) and decodes every capture with it (:meth:`LytroCalibration.decode`).

Metadata: the public ``devices.mla`` fields hold the nominal lens pitch, rotation and offset, rounded as a
factory calibration would be (1 um, 1 mrad); the decoder refines them from the white image. The private
metadata ``glassloc`` block holds the sub-aperture intrinsics (what the paper got from Bok et al.'s
calibration) and the sensor layout without the exact grid position.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from glassloc_ros.lightfield import LightField, LightFieldCamera
from glassloc_ros.lytro import decoder as dec
from glassloc_ros.lytro import lenslet
from glassloc_ros.lytro.errors import DecodeError, LfpFormatError
from glassloc_ros.lytro.lfp import RawCapture, decode_raw_capture, encode_raw_capture

PIXEL_PITCH_M = 1.4e-6
KEEP = 7
MARGIN = 4


def _public_metadata(geom: lenslet.LensletGeometry, kind: str) -> dict:
    um = PIXEL_PITCH_M * 1e6
    return {
        "type": kind,
        "image": {
            "orientation": 1,
            "rawDetails": {
                "mosaic": {"tile": "r,b:gr,gb", "upperLeftPixel": lenslet.BAYER_PATTERN[:1]},
                "pixelFormat": {
                    "black": dict.fromkeys(("r", "gr", "gb", "b"), geom.black_level),
                    "white": dict.fromkeys(("r", "gr", "gb", "b"), geom.white_level),
                    "rightShift": 0,
                },
            },
        },
        "devices": {
            "sensor": {"pixelPitch": PIXEL_PITCH_M, "pixelWidth": geom.sensor_width, "pixelHeight": geom.sensor_height},
            "mla": {
                "tiling": "hexUniformRowMajor",
                "lensPitch": geom.pitch_px * PIXEL_PITCH_M,
                "rotation": round(geom.rotation_rad, 3),
                "sensorOffset": {  # nominal position of lens (0, 0) from the sensor's top-left, metres
                    "x": round(geom.origin_x * um) * 1e-6,
                    "y": round(geom.origin_y * um) * 1e-6,
                },
            },
        },
        "camera": {"make": "Lytro, Inc.", "model": "F01"},
    }


def _private_metadata(geom: lenslet.LensletGeometry, camera: LightFieldCamera | None, **extra) -> dict:
    layout = geom.to_dict()
    for exact in ("rotation_rad", "origin_x", "origin_y"):  # the decoder must calibrate these
        layout.pop(exact)
    # The decoder keeps all views but the outer ring (9x9 -> the paper's 7x7; smaller test grids alike).
    block = {"lenslet": layout, "keep": geom.views - 2, "margin": MARGIN, **extra}
    if camera is not None:
        block["camera"] = camera.to_dict()
    return {"glassloc": block}


def encode_capture(
    lf: LightField,
    geom: lenslet.LensletGeometry,
    *,
    capture_id: str = "",
    noise_std: float = 0.0,
    rng: np.random.Generator | None = None,
    white: np.ndarray | None = None,
) -> bytes:
    """Camera side: light field -> raw lenslet image -> .lfp bytes (with metadata).

    ``lf`` is either the kept-size light field or its :func:`lenslet.extended_camera` version; the camera model
    stored for the decoder is the kept one.
    """
    cam = lf.camera
    if cam.grid == geom.views and cam.width == geom.decoded_width:
        kept = {**cam.to_dict(), "grid": geom.views - 2}
        kept.update(width=cam.width - 2 * MARGIN, height=cam.height - 2 * MARGIN)
        kept.update(cx=cam.cx - MARGIN, cy=cam.cy - MARGIN)
        cam = LightFieldCamera.from_dict(kept)
    raw = lenslet.render_raw(lf, geom, noise_std=noise_std, rng=rng, white=white)
    meta = _public_metadata(geom, "lightField")
    private = _private_metadata(geom, cam, capture_id=capture_id, stamp_ns=int(lf.stamp_ns))
    return encode_raw_capture(RawCapture(bayer=raw, metadata=meta, private=private))


def encode_calibration(geom: lenslet.LensletGeometry, *, white: np.ndarray | None = None) -> bytes:
    """Camera side: the white image (relative response quantised to 12 bits) as a calibration .lfp."""
    w = lenslet.white_image(geom) if white is None else white
    raw = lenslet.quantise(w, geom)
    return encode_raw_capture(
        RawCapture(bayer=raw, metadata=_public_metadata(geom, "whiteImage"), private=_private_metadata(geom, None))
    )


def _geometry_from(cap: RawCapture) -> tuple[lenslet.LensletGeometry, dict]:
    try:
        block = cap.private["glassloc"]
        mla = cap.metadata["devices"]["mla"]
        pitch_m = float(cap.metadata["devices"]["sensor"]["pixelPitch"])
        layout = dict(block["lenslet"])
        layout["rotation_rad"] = float(mla["rotation"])
        layout["origin_x"] = float(mla["sensorOffset"]["x"]) / pitch_m
        layout["origin_y"] = float(mla["sensorOffset"]["y"]) / pitch_m
        geom = lenslet.LensletGeometry.from_dict(layout)
    except (KeyError, TypeError, ValueError, ZeroDivisionError) as err:
        raise LfpFormatError(f"metadata lacks the lenslet layout: {err}") from err
    if cap.bayer.shape != (geom.sensor_height, geom.sensor_width):
        raise LfpFormatError(f"raw image {cap.bayer.shape} does not match the sensor in the metadata")
    return geom, block


class LytroCalibration:
    """The camera's white image, its calibrated lens grid and a ready decoder.

    Parameters
    ----------
    white_lfp : bytes
        The calibration .lfp downloaded from the camera (LOAD CALIBRATION).
    """

    def __init__(self, white_lfp: bytes) -> None:
        cap = decode_raw_capture(white_lfp)
        if cap.kind != "whiteImage":
            raise LfpFormatError(f"calibration file holds a {cap.kind!r}, not a whiteImage")
        self.nominal, block = _geometry_from(cap)
        self.keep = int(block.get("keep", KEEP))
        self.margin = int(block.get("margin", MARGIN))
        self.grid = dec.calibrate_white(
            cap.bayer,
            pitch_px=self.nominal.pitch_px,
            rotation_rad=self.nominal.rotation_rad,
            origin_hint=(self.nominal.origin_x, self.nominal.origin_y),
        )
        self.decoder = dec.LensletDecoder(cap.bayer, self.nominal, self.grid, keep=self.keep)

    def decode(
        self,
        lfp: bytes,
        *,
        camera: LightFieldCamera | None = None,
        progress: Callable[[str], None] | None = None,
    ) -> tuple[LightField, dict]:
        """Decode a raw capture into the kept, cropped sub-aperture views.

        Parameters
        ----------
        camera : LightFieldCamera, optional
            Intrinsics of the kept views; default: those stored in the capture's private metadata.

        Returns
        -------
        (LightField, timings)
            The light field (identity pose, stamp 0: the caller stamps it) and stage timings in seconds.

        Raises
        ------
        LfpFormatError, LfpIntegrityError, DecodeError
            Malformed or corrupted file, or one from a different sensor layout.
        """
        t0 = time.perf_counter()
        cap = decode_raw_capture(lfp)
        if cap.kind != "lightField":
            raise LfpFormatError(f"capture holds a {cap.kind!r}, not a lightField")
        geom, block = _geometry_from(cap)
        if (geom.sensor_width, geom.sensor_height, geom.views) != (
            self.nominal.sensor_width, self.nominal.sensor_height, self.nominal.views,
        ):  # fmt: skip
            raise DecodeError("capture and calibration come from different sensor layouts")
        if camera is None:
            if "camera" not in block:
                raise LfpFormatError("capture has no camera model; pass camera=")
            camera = LightFieldCamera.from_dict(block["camera"])
        t1 = time.perf_counter()
        views = self.decoder.decode(cap.bayer, progress=progress)
        t2 = time.perf_counter()
        kept = dec.keep_and_crop(views, keep=self.keep, margin=self.margin)
        if kept.shape[:4] != (camera.grid, camera.grid, camera.height, camera.width):
            raise DecodeError(f"decoded views {kept.shape[:4]} do not match the camera model {camera}")
        lf = LightField(
            views=np.clip(kept, 0.0, 1.0),
            camera=camera,
            capture_id=str(block.get("capture_id", "")),
            extra={"lens_grid": self.grid.to_dict()},
        )
        return lf, {"parse_s": t1 - t0, "decode_s": t2 - t1, "total_s": time.perf_counter() - t0}


def nominal_error_px(geom: lenslet.LensletGeometry, grid: dec.LensGrid) -> float:
    """Largest distance (px) between the true lens centres of ``geom`` and the calibrated ``grid`` (for tests)."""
    i, j = np.meshgrid(np.arange(geom.lens_rows), np.arange(geom.decoded_width), indexing="ij")
    tx, ty = lenslet.lens_centres(geom, i, j)
    cx, cy = grid.centres(i, j)
    return float(math.sqrt(np.max((tx - cx) ** 2 + (ty - cy) ** 2)))
