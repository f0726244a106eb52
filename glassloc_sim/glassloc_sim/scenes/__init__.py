"""Scene specs (YAML/JSON) and the random clutter generator (settled in pybullet)."""

from glassloc_sim.scenes.generate import random_clutter, settle
from glassloc_sim.scenes.spec import (
    LightingSpec,
    ObjectSpec,
    Pose,
    SceneSpec,
    SceneSpecError,
    TableSpec,
    TraySpec,
    load_scene,
    save_scene,
)

__all__ = [
    "LightingSpec",
    "ObjectSpec",
    "Pose",
    "SceneSpec",
    "SceneSpecError",
    "TableSpec",
    "TraySpec",
    "load_scene",
    "random_clutter",
    "save_scene",
    "settle",
]
