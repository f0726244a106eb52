"""The robot's world: where ``base_link`` stands in the world (table) frame, the fixed table-top workspace, and
the fixed scene around the objects (the table top and the tray).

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

from glassloc_ros.geometry import invert_transform, tray_parts, yaw_transform

#: The table top's thickness: the fixed scene's table is a slab this thick under z = 0 (world frame).
TABLE_SLAB_M = 0.03


class WorldConfigError(ValueError):
    """``config/world.yaml`` is missing or malformed."""


@dataclass(frozen=True)
class World:
    """``base_xyz_yaw``: base_link in the world (m, rad); ``workspace_min`` / ``workspace_max``: the table-top
    box (world frame, m); ``frame_id``: the world frame's name. The fixed scene (:meth:`static_boxes`, empty
    when not given): ``table_size_xy`` (the top, centred on the origin at z = 0), ``tray_center_xyz`` (centre of
    the tray's bottom face), ``tray_size_xyz`` (outer x, y, wall height), ``tray_wall_m``, ``tray_yaw``."""

    base_xyz_yaw: tuple[float, float, float, float]
    workspace_min: tuple[float, float, float]
    workspace_max: tuple[float, float, float]
    frame_id: str = "world"
    table_size_xy: tuple[float, float] | None = None
    tray_center_xyz: tuple[float, float, float] | None = None
    tray_size_xyz: tuple[float, float, float] | None = None
    tray_wall_m: float = 0.006
    tray_yaw: float = 0.0

    def __post_init__(self) -> None:
        for name, n in (("base_xyz_yaw", 4), ("workspace_min", 3), ("workspace_max", 3)):
            v = getattr(self, name)
            if len(v) != n or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v):
                raise WorldConfigError(f"world {name} must be {n} finite numbers, got {list(v)}")
        if not all(a < b for a, b in zip(self.workspace_min, self.workspace_max, strict=True)):
            raise WorldConfigError(
                f"workspace_min {self.workspace_min} must lie below workspace_max {self.workspace_max}"
            )
        for name, n in (("table_size_xy", 2), ("tray_center_xyz", 3), ("tray_size_xyz", 3)):
            v = getattr(self, name)
            if v is not None and (len(v) != n or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v)):
                raise WorldConfigError(f"world {name} must be {n} finite numbers, got {list(v)}")
        if (self.tray_center_xyz is None) != (self.tray_size_xyz is None):
            raise WorldConfigError("give both tray_center_xyz and tray_size_xyz, or neither")
        if self.table_size_xy is not None and min(self.table_size_xy) <= 0:
            raise WorldConfigError(f"table_size_xy must be positive, got {list(self.table_size_xy)}")
        if self.tray_size_xyz is not None and not (
            0 < 2 * self.tray_wall_m < min(self.tray_size_xyz[:2]) and self.tray_size_xyz[2] >= self.tray_wall_m
        ):
            raise WorldConfigError(f"tray_size_xyz {list(self.tray_size_xyz)} must exceed twice tray_wall_m in x, y")

    @property
    def T_world_base(self) -> np.ndarray:  # noqa: N802 - the project's transform naming
        """(4, 4) base_link in the world: a base on the floor, turned about z only."""
        return yaw_transform(self.base_xyz_yaw[3], self.base_xyz_yaw[:3])

    @property
    def T_world_base_list(self) -> list[float]:  # noqa: N802
        """The base pose as the nodes' ``T_world_base`` parameter: x y z qx qy qz qw."""
        x, y, z, yaw = self.base_xyz_yaw
        return [x, y, z, 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]

    def executor_scene(self) -> dict[str, list[float] | float]:
        """The table top and the tray in ``base_link`` (through ``base_xyz_yaw``), as the arm executor's
        parameters ``table_center_xyz``, ``table_size_xyz``, ``tray_center_xyz``, ``tray_size_xyz``,
        ``tray_wall_m``, ``tray_yaw``. The executor's table box has no yaw: the base must stand at a quarter turn
        to the table; a quarter turn of the tray swaps its x and y sizes and leaves the rest in ``tray_yaw``."""
        if self.table_size_xy is None or self.tray_center_xyz is None or self.tray_size_xyz is None:
            raise WorldConfigError("world.yaml gives no table_size_xy, tray_center_xyz and tray_size_xyz")
        yaw = self.base_xyz_yaw[3]
        T_base_world = invert_transform(self.T_world_base)

        def in_base(p) -> list[float]:
            return [round(float(v), 9) for v in (T_base_world @ np.r_[p, 1.0])[:3]]

        def quarter_turns(angle: float) -> tuple[bool, float]:
            k = round(angle / (math.pi / 2))
            return k % 2 == 1, angle - k * math.pi / 2

        swap, rest = quarter_turns(-yaw)
        if abs(rest) > 1e-9:
            raise WorldConfigError(f"base yaw {yaw} rad is not a quarter turn to the table")
        tx, ty = self.table_size_xy[::-1] if swap else self.table_size_xy
        swap, tray_yaw = quarter_turns(self.tray_yaw - yaw)
        sx, sy, sz = self.tray_size_xyz
        return {
            "table_center_xyz": in_base((0.0, 0.0, -TABLE_SLAB_M / 2)),
            "table_size_xyz": [float(tx), float(ty), TABLE_SLAB_M],
            "tray_center_xyz": in_base(self.tray_center_xyz),
            "tray_size_xyz": [float(sy), float(sx), float(sz)] if swap else [float(sx), float(sy), float(sz)],
            "tray_wall_m": float(self.tray_wall_m),
            "tray_yaw": round(tray_yaw, 12),
        }

    def static_boxes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The fixed scene as boxes (size (3,), T_world_box (4, 4) at the box centre): a ``TABLE_SLAB_M`` slab under
        the table top, then the tray's floor and four walls (:func:`glassloc_ros.geometry.tray_parts`)."""
        out = []
        if self.table_size_xy is not None:
            T = np.eye(4)
            T[2, 3] = -TABLE_SLAB_M / 2
            out.append((np.array([*self.table_size_xy, TABLE_SLAB_M]), T))
        if self.tray_center_xyz is not None and self.tray_size_xyz is not None:
            T_tray = yaw_transform(self.tray_yaw, self.tray_center_xyz)
            for size, centre in tray_parts(self.tray_size_xyz, self.tray_wall_m):
                T = T_tray.copy()
                T[:3, 3] = (T_tray @ np.r_[centre, 1.0])[:3]
                out.append((size, T))
        return out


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
            table_size_xy=_floats(w.get("table_size_xy")),
            tray_center_xyz=_floats(w.get("tray_center_xyz")),
            tray_size_xyz=_floats(w.get("tray_size_xyz")),
            tray_wall_m=float(w.get("tray_wall_m", World.tray_wall_m)),
            tray_yaw=float(w.get("tray_yaw", World.tray_yaw)),
        )
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as err:
        if isinstance(err, WorldConfigError):
            raise
        raise WorldConfigError(f"{path}: {err!r}") from err


def _floats(v) -> tuple[float, ...] | None:
    return None if v is None else tuple(float(x) for x in v)
