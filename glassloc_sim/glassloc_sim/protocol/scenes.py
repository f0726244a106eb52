"""A scene set up again, as a person would: every object moved a little and turned about the vertical.

The paper runs each fixed scene ten times; between runs a person puts the objects back. Here each run takes the
scene spec and moves each object by at most ``max_shift_m`` on the table and turns it by at most
``max_yaw_deg`` about the vertical (uniform, seeded per scene and run); the simulator then lets it settle.
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from glassloc_sim.scenes.spec import ObjectSpec, Pose, SceneSpec, load_scene


def run_seed(seed: int, scene_name: str, run: int) -> int:
    """A seed for (benchmark seed, scene, run) that does not depend on the order scenes are run in."""
    return int(zlib.crc32(f"{seed}:{scene_name}:{run}".encode())) & 0x7FFFFFFF


def perturb(spec: SceneSpec, rng: np.random.Generator, *, max_shift_m: float = 0.01, max_yaw_deg: float = 10.0):
    """``spec`` with every object shifted (a uniform point in a disc of ``max_shift_m``) and turned (uniform in
    +-``max_yaw_deg`` about the world vertical, about the object's own origin)."""
    objects = []
    for o in spec.objects:
        T = o.pose.matrix()
        r = max_shift_m * math.sqrt(rng.uniform())
        a = rng.uniform(0.0, 2 * math.pi)
        yaw = math.radians(rng.uniform(-max_yaw_deg, max_yaw_deg))
        R = Rotation.from_euler("z", yaw).as_matrix()
        T2 = T.copy()
        T2[:3, :3] = R @ T[:3, :3]
        T2[0, 3] += r * math.cos(a)
        T2[1, 3] += r * math.sin(a)
        objects.append(ObjectSpec(o.name, Pose.from_matrix(T2), o.id))
    return dataclasses.replace(spec, objects=objects)


def scene_files(paths: list[str | Path]) -> list[Path]:
    """Scene-spec files from files and folders (a folder gives its *.yaml, *.yml and *.json, sorted); each is
    loaded once here so a bad spec fails before anything runs."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted([*p.glob("*.yaml"), *p.glob("*.yml"), *p.glob("*.json")])
            if not found:
                raise FileNotFoundError(f"{p}: no scene specs (*.yaml, *.yml, *.json)")
            out += found
        elif p.is_file():
            out.append(p)
        else:
            raise FileNotFoundError(f"{p}: no such scene spec or folder")
    for f in out:
        load_scene(f)
    return out
