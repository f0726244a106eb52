"""The core LightField type and its on-disk format (one ``.npz`` holding the views and a JSON header)."""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from glassloc_ros.fileio import atomic_write
from glassloc_ros.geometry import check_transform
from glassloc_ros.lightfield.camera import LightFieldCamera

FORMAT_VERSION = 1


class LightFieldFormatError(ValueError):
    """A light-field file or message is malformed (wrong shapes, missing keys, bad pose)."""


def _check_pose(T: np.ndarray, what: str = "T_world_cam") -> np.ndarray:
    return check_transform(T, what, error=LightFieldFormatError, atol=1e-5)


@dataclass
class LightField:
    """One plenoptic capture: sub-aperture views, camera model and the centre-view pose.

    Attributes
    ----------
    views : (grid, grid, H, W, 3) float32
        Linear RGB in [0, 1]; ``views[s, t]`` is row s, column t of the sub-aperture grid.
    camera : LightFieldCamera
        Intrinsics of the views as stored.
    T_world_cam : (4, 4) float64
        Pose of the centre-view optical frame in ``world_frame_id`` (metres).
    stamp_ns : int
        Trigger time (nanoseconds since the epoch, or sim time).
    """

    views: np.ndarray
    camera: LightFieldCamera
    T_world_cam: np.ndarray = field(default_factory=lambda: np.eye(4))
    stamp_ns: int = 0
    frame_id: str = "lf_camera_optical"
    world_frame_id: str = "world"
    capture_id: str = ""
    lfp_path: str = ""
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        v = np.asarray(self.views)
        g, h, w = self.camera.grid, self.camera.height, self.camera.width
        if v.shape != (g, g, h, w, 3):
            raise LightFieldFormatError(
                f"views must have shape (grid, grid, H, W, 3) = {(g, g, h, w, 3)} for this camera, got {v.shape}"
            )
        if not np.issubdtype(v.dtype, np.floating):
            raise LightFieldFormatError(f"views must be floating point in [0, 1], got dtype {v.dtype}")
        self.views = np.ascontiguousarray(v, dtype=np.float32)
        if not np.all(np.isfinite(self.views)):
            raise LightFieldFormatError("views contain NaN or infinite values")
        self.T_world_cam = _check_pose(self.T_world_cam)

    @property
    def centre_view(self) -> np.ndarray:
        """(H, W, 3) float32 centre sub-aperture image."""
        c = self.camera.centre
        return self.views[c, c]

    def metadata(self) -> dict:
        """JSON-serialisable header: everything but the pixel arrays."""
        return {
            "format_version": FORMAT_VERSION,
            "camera": self.camera.to_dict(),
            "T_world_cam": self.T_world_cam.tolist(),
            "stamp_ns": int(self.stamp_ns),
            "frame_id": self.frame_id,
            "world_frame_id": self.world_frame_id,
            "capture_id": self.capture_id,
            "lfp_path": self.lfp_path,
            "extra": self.extra,
        }

    def save(self, path: str | os.PathLike) -> Path:
        """Write atomically to ``path`` (``.npz``): a reader never sees a half-written file."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(".npz")
        meta = np.frombuffer(json.dumps(self.metadata()).encode(), dtype=np.uint8)
        atomic_write(path, lambda f: np.savez(f, views=self.views, meta_json=meta))
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> LightField:
        """Read a file written by :meth:`save`; malformed files raise :class:`LightFieldFormatError`."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                views = data["views"]
                meta = json.loads(bytes(data["meta_json"]).decode())
        except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as err:
            raise LightFieldFormatError(f"cannot read light field {path}: {err}") from err
        if meta.get("format_version") != FORMAT_VERSION:
            raise LightFieldFormatError(f"{path}: unsupported format_version {meta.get('format_version')}")
        try:
            return cls(
                views=views,
                camera=LightFieldCamera.from_dict(meta["camera"]),
                T_world_cam=np.asarray(meta["T_world_cam"], dtype=np.float64),
                stamp_ns=int(meta["stamp_ns"]),
                frame_id=meta["frame_id"],
                world_frame_id=meta["world_frame_id"],
                capture_id=meta["capture_id"],
                lfp_path=meta.get("lfp_path", ""),
                extra=meta.get("extra", {}),
            )
        except (KeyError, TypeError) as err:
            raise LightFieldFormatError(f"{path}: bad metadata: {err}") from err
