"""The robot's world: where ``base_link`` stands in the world (table) frame, and the fixed table-top workspace.

One source for these constants: ``config/world.yaml`` (:func:`load_world`). The simulated Fetch, the Lytro
emulator, the demo, the benchmarks and the shipped launch file take them from there; a real robot replaces the
base pose by its base-to-table calibration.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np


class WorldConfigError(ValueError):
    """``config/world.yaml`` is missing or malformed."""


@dataclass(frozen=True)
class World:
    """``base_xyz_yaw``: base_link in the world (m, rad); ``workspace_min`` / ``workspace_max``: the table-top
    box (world frame, m); ``frame_id``: the world frame's name."""

    base_xyz_yaw: tuple[float, float, float, float]
    workspace_min: tuple[float, float, float]
    workspace_max: tuple[float, float, float]
    frame_id: str = "world"

    def __post_init__(self) -> None:
        for name, n in (("base_xyz_yaw", 4), ("workspace_min", 3), ("workspace_max", 3)):
            v = getattr(self, name)
            if len(v) != n or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v):
                raise WorldConfigError(f"world {name} must be {n} finite numbers, got {list(v)}")
        if not all(a < b for a, b in zip(self.workspace_min, self.workspace_max, strict=True)):
            raise WorldConfigError(
                f"workspace_min {self.workspace_min} must lie below workspace_max {self.workspace_max}"
            )

    @property
    def T_world_base(self) -> np.ndarray:  # noqa: N802 - the project's transform naming
        """(4, 4) base_link in the world: a base on the floor, turned about z only."""
        x, y, z, yaw = self.base_xyz_yaw
        c, s = math.cos(yaw), math.sin(yaw)
        T = np.eye(4)
        T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
        T[:3, 3] = [x, y, z]
        return T

    @property
    def T_world_base_list(self) -> list[float]:  # noqa: N802
        """The base pose as the nodes' ``T_world_base`` parameter: x y z qx qy qz qw."""
        x, y, z, yaw = self.base_xyz_yaw
        return [x, y, z, 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]


def world_file() -> Path:
    """``config/world.yaml``: $GLASSLOC_ROOT/config, the source tree, or the installed share dir."""
    from glassloc_ros.arm.description import config_dir

    d = config_dir()
    if d is None or not (d / "world.yaml").is_file():
        raise WorldConfigError("config/world.yaml not found (set GLASSLOC_ROOT to the workspace)")
    return d / "world.yaml"


def load_world(path: str | os.PathLike | None = None) -> World:
    """The world of ``path`` (default :func:`world_file`)."""
    import yaml

    path = Path(path) if path is not None else world_file()
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
        w = doc["world"]
        return World(
            base_xyz_yaw=tuple(float(v) for v in w["base_xyz_yaw"]),
            workspace_min=tuple(float(v) for v in w["workspace_min"]),
            workspace_max=tuple(float(v) for v in w["workspace_max"]),
            frame_id=str(w.get("frame_id", "world")),
        )
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as err:
        if isinstance(err, WorldConfigError):
            raise
        raise WorldConfigError(f"{path}: {err!r}") from err
