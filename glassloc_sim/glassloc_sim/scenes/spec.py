"""Scene spec format (YAML or JSON): table, tray, texture, lighting, objects with poses, seed.

World frame: z up, metres; the table top surface is the plane z = 0 of the table frame, and the table frame is
``table.pose`` in the world (identity by default, so the world origin is the centre of the table top). Object
poses are of the object frame (origin on the object's axis at its resting plane, see glassware) in the world.
Quaternions are (x, y, z, w).
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from glassloc_sim.glassware import OBJECT_NAMES

SPEC_VERSION = 1


class SceneSpecError(ValueError):
    """A scene spec is malformed (unknown object, bad pose, missing keys)."""


@dataclass
class Pose:
    """Rigid pose: position (3,) metres and unit quaternion (x, y, z, w)."""

    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quaternion_xyzw: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        p = np.asarray(self.position, dtype=np.float64)
        q = np.asarray(self.quaternion_xyzw, dtype=np.float64)
        if p.shape != (3,) or q.shape != (4,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
            raise SceneSpecError(f"pose needs finite position (3,) and quaternion (4,), got {p} {q}")
        n = np.linalg.norm(q)
        if abs(n - 1.0) > 1e-3:
            raise SceneSpecError(f"quaternion must be unit length, got norm {n:.6f}")
        self.position = tuple(float(x) for x in p)
        self.quaternion_xyzw = tuple(float(x) for x in q / n)

    def matrix(self) -> np.ndarray:
        """(4, 4) homogeneous transform."""
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat(self.quaternion_xyzw).as_matrix()
        T[:3, 3] = self.position
        return T

    @classmethod
    def from_matrix(cls, T: np.ndarray) -> Pose:
        T = np.asarray(T, dtype=np.float64)
        return cls(tuple(T[:3, 3]), tuple(Rotation.from_matrix(T[:3, :3]).as_quat()))


@dataclass
class ObjectSpec:
    """One glass object instance: ``name`` from OBJECT_NAMES, its pose, and its id in ground-truth maps (>= 1)."""

    name: str
    pose: Pose
    id: int = 0


@dataclass
class TableSpec:
    size_xy: tuple[float, float] = (1.2, 0.8)
    height: float = 0.73
    pose: Pose = field(default_factory=Pose)
    texture: str = "wood"  # "wood" or "noise"
    texture_seed: int = 0
    texture_resolution: int = 1024


@dataclass
class TraySpec:
    size: tuple[float, float, float] = (0.35, 0.25, 0.04)
    pose: Pose = field(default_factory=lambda: Pose((0.0, 0.32, 0.0)))
    enabled: bool = True


@dataclass
class LightingSpec:
    """Environment (uniform sky, radiance) plus one rectangular area light above the table."""

    environment: float = 0.6
    area_light_radiance: float = 6.0
    area_light_size: float = 0.6
    area_light_position: tuple[float, float, float] = (0.2, -0.3, 1.4)


@dataclass
class SceneSpec:
    name: str
    objects: list[ObjectSpec]
    table: TableSpec = field(default_factory=TableSpec)
    tray: TraySpec = field(default_factory=TraySpec)
    lighting: LightingSpec = field(default_factory=LightingSpec)
    seed: int = 0
    # Optional capture viewpoints (T_world_cam as poses of the centre optical frame) for the CLI.
    viewpoints: list[Pose] = field(default_factory=list)

    def __post_init__(self) -> None:
        for k, o in enumerate(self.objects):
            if o.name not in OBJECT_NAMES:
                raise SceneSpecError(f"object {k}: unknown name {o.name!r}; known: {', '.join(OBJECT_NAMES)}")
            if o.id == 0:
                o.id = k + 1
        ids = [o.id for o in self.objects]
        if len(set(ids)) != len(ids) or min(ids, default=1) < 1:
            raise SceneSpecError(f"object ids must be unique and >= 1, got {ids}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["spec_version"] = SPEC_VERSION
        return d

    @classmethod
    def from_dict(cls, d: dict) -> SceneSpec:
        try:
            if d.get("spec_version", SPEC_VERSION) != SPEC_VERSION:
                raise SceneSpecError(f"unsupported spec_version {d.get('spec_version')}")
            table = dict(d.get("table", {}))
            if "pose" in table:
                table["pose"] = _pose(table["pose"])
            tray = dict(d.get("tray", {}))
            if "pose" in tray:
                tray["pose"] = _pose(tray["pose"])
            return cls(
                name=str(d["name"]),
                objects=[ObjectSpec(o["name"], _pose(o["pose"]), int(o.get("id", 0))) for o in d["objects"]],
                table=TableSpec(**table),
                tray=TraySpec(**tray),
                lighting=LightingSpec(**d.get("lighting", {})),
                seed=int(d.get("seed", 0)),
                viewpoints=[_pose(p) for p in d.get("viewpoints", [])],
            )
        except (KeyError, TypeError) as err:
            raise SceneSpecError(f"bad scene spec: {err!r}") from err


def _pose(d: dict | Pose) -> Pose:
    if isinstance(d, Pose):
        return d
    return Pose(tuple(d["position"]), tuple(d.get("quaternion_xyzw", (0.0, 0.0, 0.0, 1.0))))


def load_scene(path: str | os.PathLike) -> SceneSpec:
    """Read a scene spec from ``.yaml``/``.yml`` or ``.json``; malformed specs raise :class:`SceneSpecError`."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise SceneSpecError(f"cannot read scene spec {path}: {err}") from err
    try:
        data = json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as err:
        raise SceneSpecError(f"{path}: not valid YAML/JSON: {err}") from err
    if not isinstance(data, dict):
        raise SceneSpecError(f"{path}: top level must be a mapping")
    return SceneSpec.from_dict(data)


def save_scene(spec: SceneSpec, path: str | os.PathLike) -> Path:
    """Write a scene spec as YAML (or JSON when the suffix is ``.json``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    d = _plain(spec.to_dict())
    text = json.dumps(d, indent=2) if path.suffix == ".json" else yaml.safe_dump(d, sort_keys=False)
    path.write_text(text)
    return path


def _plain(x):
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x
