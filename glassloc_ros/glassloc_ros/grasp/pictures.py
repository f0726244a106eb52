"""PNG pictures a person can open: the 9 feature channels of a grasp, and grasps drawn over the DLV."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from glassloc_ros.grasp.features import CHANNEL_NAMES
from glassloc_ros.grasp.gripper import GripperGeometry, box_corners
from glassloc_ros.grasp.volume import LikelihoodVolume


def _to_u8(img: np.ndarray, hi: float | None = None) -> np.ndarray:
    hi = float(img.max()) if hi is None else hi
    return np.clip(img / max(hi, 1e-9) * 255.0, 0, 255).astype(np.uint8)


def feature_grid(features: np.ndarray, *, zoom: int = 2) -> np.ndarray:
    """(9, S, S) features -> (3 S zoom + labels, 3 S zoom) uint8 BGR grid: rows = collapsed axis x, y, z;
    columns = centre slice, mean, slice difference (each channel scaled to its own maximum)."""
    S = features.shape[-1]
    cell = S * zoom
    out = np.full((3 * (cell + 18), 3 * cell + 4, 3), 255, np.uint8)
    for ch in range(9):
        r, c = divmod(ch, 3)
        img = cv2.resize(_to_u8(features[ch]), (cell, cell), interpolation=cv2.INTER_NEAREST)
        img = cv2.applyColorMap(img, cv2.COLORMAP_VIRIDIS)
        y0, x0 = r * (cell + 18) + 16, c * (cell + 2)
        out[y0 : y0 + cell, x0 : x0 + cell] = img
        cv2.putText(out, CHANNEL_NAMES[ch], (x0 + 2, y0 - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1)
    return out


def grasps_on_volume(
    volume: LikelihoodVolume,
    poses: np.ndarray,
    scores: np.ndarray,
    *,
    gripper: GripperGeometry | None = None,
    scale: int = 4,
) -> np.ndarray:
    """Top-down maximum projection of the DLV (grid x right, grid y down; grey scaled to the volume's maximum)
    with gripper outlines coloured by score (red 0 -> green 1); the best grasp is drawn thickest. uint8 BGR."""
    gripper = gripper or GripperGeometry()
    proj = volume.data.max(axis=2).T  # rows = y, cols = x
    img = cv2.applyColorMap(_to_u8(proj), cv2.COLORMAP_BONE)  # scaled to the volume's maximum
    img = cv2.resize(img, (proj.shape[1] * scale, proj.shape[0] * scale), interpolation=cv2.INTER_NEAREST)
    corners = box_corners(gripper.boxes())  # (3, 8, 3)
    order = np.argsort(scores)
    for rank, i in enumerate(order):
        T = poses[i]
        s = float(np.clip(scores[i], 0, 1))
        colour = (0, int(255 * s), int(255 * (1 - s)))
        for box in corners:
            idx = volume.world_to_index(box @ T[:3, :3].T + T[:3, 3])
            pts = ((idx[:, :2] + 0.5) * scale).astype(np.int32)
            hull = cv2.convexHull(pts)
            cv2.polylines(img, [hull], True, colour, 3 if rank == len(order) - 1 else 1, cv2.LINE_AA)
    return img


def write_png(path: str | Path, image: np.ndarray) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), image):
        raise OSError(f"cannot write {path}")
    return path
