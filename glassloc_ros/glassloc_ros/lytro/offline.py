"""Captures on disk -> posed light fields, without the camera or a ROS graph.

The driver saves every download as ``<id>.lfp`` (before decoding), the camera's white image as
``calibration.lfp`` and, once it knows the pose, a sidecar ``<id>.json`` (trigger time, frames, ``T_world_cam``).
This module decodes such a folder again: :func:`load_capture` gives the :class:`LightField` the driver published
(same views, pose, stamp and ids), and :func:`convert_captures` writes them as ``.npz`` light fields, the files
``lightfield_player`` serves, so saved captures can be replayed into the graph or rebuilt with other DLV
options later:

    python -m glassloc_ros.lytro.offline CAPTURE_DIR OUT_DIR
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from glassloc_ros.lightfield import LightField, LightFieldCamera
from glassloc_ros.lytro.capture import LytroCalibration
from glassloc_ros.lytro.driver import CAPTURE_SIDECAR_FORMAT
from glassloc_ros.lytro.errors import LytroError


class CaptureFileError(LytroError, ValueError):
    """A capture folder cannot be decoded: missing or malformed sidecar, calibration or .lfp, or no pose."""


def read_sidecar(path: str | Path) -> dict:
    """The sidecar ``<id>.json`` written by the driver; CaptureFileError if it is not one."""
    path = Path(path)
    try:
        meta = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise CaptureFileError(f"cannot read capture sidecar {path}: {err}") from err
    if not isinstance(meta, dict) or meta.get("format") != CAPTURE_SIDECAR_FORMAT:
        raise CaptureFileError(f"{path} is not a capture sidecar (format {CAPTURE_SIDECAR_FORMAT!r})")
    return meta


def load_calibration(capture_dir: str | Path) -> LytroCalibration:
    """The lens-grid calibration of a capture folder (its ``calibration.lfp``; the fit takes seconds)."""
    path = Path(capture_dir) / "calibration.lfp"
    try:
        return LytroCalibration(path.read_bytes())
    except OSError as err:
        raise CaptureFileError(f"cannot read the calibration {path}: {err}") from err


def load_capture(
    sidecar: str | Path,
    *,
    calibration: LytroCalibration | None = None,
    camera: LightFieldCamera | None = None,
) -> LightField:
    """Decode one capture (``<id>.json`` + ``<id>.lfp``) into the posed light field the driver published.

    ``calibration`` defaults to the folder's ``calibration.lfp`` (pass it to decode several captures);
    ``camera`` as in :meth:`LytroCalibration.decode`. CaptureFileError when the capture has no pose (the sidecar
    says why) or a file is missing; LfpFormatError / DecodeError from the decoder for a damaged file.
    """
    sidecar = Path(sidecar)
    meta = read_sidecar(sidecar)
    if meta.get("T_world_cam") is None:
        raise CaptureFileError(f"{sidecar}: the capture has no camera pose ({meta.get('pose_error') or 'unknown'})")
    lfp = sidecar.with_name(str(meta["lfp"]))
    try:
        data = lfp.read_bytes()
    except OSError as err:
        raise CaptureFileError(f"cannot read the capture {lfp}: {err}") from err
    calibration = calibration or load_calibration(sidecar.parent)
    lf, _ = calibration.decode(data, camera=camera)
    lf.T_world_cam = np.asarray(meta["T_world_cam"], dtype=np.float64)
    lf.stamp_ns = int(meta["trigger_stamp_ns"])
    lf.frame_id = str(meta["frame_id"])
    lf.world_frame_id = str(meta["world_frame_id"])
    lf.capture_id = str(meta["capture_id"])
    lf.lfp_path = str(lfp)
    lf.extra = {**lf.extra, "label": str(meta.get("label", ""))}
    return lf


def convert_captures(
    capture_dir: str | Path,
    out_dir: str | Path,
    *,
    progress: Callable[[str], None] | None = None,
) -> tuple[list[Path], list[str]]:
    """Write every posed capture of ``capture_dir`` as ``out_dir/<id>.npz``, in trigger order.

    Returns (the files written, one line per capture skipped and why): a capture without a pose, or one that does
    not decode, is reported and the others are still converted.
    """
    say = progress or (lambda _m: None)
    sidecars = []
    for path in sorted(Path(capture_dir).glob("*.json")):
        try:
            sidecars.append((int(read_sidecar(path)["trigger_stamp_ns"]), path))
        except (CaptureFileError, KeyError, ValueError, TypeError) as err:
            say(f"skipping {path.name}: {err}")
    if not sidecars:
        raise CaptureFileError(f"no capture sidecars (<id>.json) in {capture_dir}")
    calibration = load_calibration(capture_dir)
    written, skipped = [], []
    for i, (_, path) in enumerate(sorted(sidecars)):
        try:
            lf = load_capture(path, calibration=calibration)
        except (LytroError, ValueError, KeyError) as err:
            skipped.append(f"{path.name}: {err}")
            say(f"[{i + 1}/{len(sidecars)}] skipped {path.name}: {err}")
            continue
        written.append(lf.save(Path(out_dir) / f"{path.stem}.npz"))
        say(f"[{i + 1}/{len(sidecars)}] {path.stem} -> {written[-1]}")
    return written, skipped


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m glassloc_ros.lytro.offline", description=__doc__.splitlines()[0])
    p.add_argument("capture_dir", help="the driver's save_dir: <id>.lfp + <id>.json + calibration.lfp")
    p.add_argument("out_dir", help="where the .npz light fields go (lightfield_player's directory)")
    a = p.parse_args(argv)
    try:
        written, skipped = convert_captures(a.capture_dir, a.out_dir, progress=lambda m: print(m, flush=True))
    except (LytroError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"{len(written)} light field(s) written to {a.out_dir}; {len(skipped)} capture(s) skipped")
    return 0 if written else 2


if __name__ == "__main__":
    sys.exit(main())
