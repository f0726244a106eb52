"""Exact per-view ground truth by casting one ray through every pixel centre (no pixel averaging)."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from glassloc_ros.fileio import atomic_write
from glassloc_ros.lightfield import LightFieldCamera
from glassloc_sim.glassware import make_object
from glassloc_sim.render.mitsuba_scene import ID_NONE, ShapeInfo
from glassloc_sim.scenes.spec import SceneSpec

GT_FORMAT_VERSION = 1
MAX_INTERFACES = 32


class GroundTruthFormatError(ValueError):
    """A ground-truth file is malformed."""


@dataclass
class GroundTruth:
    """Per-view ground truth of a rendered light field, all (grid, grid, H, W), pixel centres of each view.

    Attributes
    ----------
    depth : float32, metres along the view's optical axis to the first surface (glass counts); inf for none.
    glass_mask : bool, the first surface is glass.
    object_id : int16, id of the first surface: objects >= 1 (spec ids), 0 nothing, -1 table, -2 tray.
    depth_opaque : float32, depth of the first opaque surface along the same straight (unrefracted) ray.
    glass_interfaces : uint8, glass surfaces crossed by the straight ray before the first opaque surface.
    scene : dict, the scene spec (world meshes are rebuilt from it by :meth:`world_meshes`).
    T_world_cam : (4, 4) float64, camera : LightFieldCamera.
    """

    depth: np.ndarray
    glass_mask: np.ndarray
    object_id: np.ndarray
    depth_opaque: np.ndarray
    glass_interfaces: np.ndarray
    camera: LightFieldCamera
    T_world_cam: np.ndarray
    scene: dict = field(default_factory=dict)

    def world_meshes(self) -> list[tuple[int, str, np.ndarray, np.ndarray]]:
        """(id, name, (V, 3) world vertices, (F, 3) faces) of every glass object, for labelling 3D points."""
        return scene_glass_meshes(SceneSpec.from_dict(self.scene))

    def save(self, path: str | os.PathLike) -> Path:
        """Atomic write to ``path`` (``.npz``)."""
        path = Path(path)
        meta = {
            "format_version": GT_FORMAT_VERSION,
            "camera": self.camera.to_dict(),
            "T_world_cam": np.asarray(self.T_world_cam).tolist(),
            "scene": self.scene,
            "object_id_codes": {"none": 0, "table": -1, "tray": -2, "objects": ">= 1 (scene spec ids)"},
        }
        arrays = {
            "depth": self.depth,
            "glass_mask": self.glass_mask,
            "object_id": self.object_id,
            "depth_opaque": self.depth_opaque,
            "glass_interfaces": self.glass_interfaces,
            "meta_json": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
        }
        atomic_write(path, lambda f: np.savez_compressed(f, **arrays))
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> GroundTruth:
        try:
            with np.load(path, allow_pickle=False) as d:
                meta = json.loads(bytes(d["meta_json"]).decode())
                arrays = {k: d[k] for k in ("depth", "glass_mask", "object_id", "depth_opaque", "glass_interfaces")}
        except (OSError, KeyError, ValueError, EOFError) as err:
            raise GroundTruthFormatError(f"cannot read ground truth {path}: {err}") from err
        if meta.get("format_version") != GT_FORMAT_VERSION:
            raise GroundTruthFormatError(f"{path}: unsupported format_version {meta.get('format_version')}")
        return cls(
            **arrays,
            camera=LightFieldCamera.from_dict(meta["camera"]),
            T_world_cam=np.asarray(meta["T_world_cam"]),
            scene=meta["scene"],
        )


def gt_path_for(lightfield_path: str | os.PathLike) -> Path:
    """Sibling ground-truth path of a light-field file: ``x.npz`` -> ``x.gt.npz``."""
    p = Path(lightfield_path)
    return p.with_name(p.stem + ".gt.npz")


def glass_world_mesh(obj_id: int, name: str, T_world_obj: np.ndarray) -> tuple[int, str, np.ndarray, np.ndarray]:
    """The glassware ``name`` placed at ``T_world_obj``: (id, name, world vertices (V, 3), faces (F, 3))."""
    obj = make_object(name)
    return obj_id, name, obj.vertices @ T_world_obj[:3, :3].T + T_world_obj[:3, 3], obj.faces


def scene_glass_meshes(spec: SceneSpec) -> list[tuple[int, str, np.ndarray, np.ndarray]]:
    """World-frame meshes of the glass objects of ``spec``: (id, name, vertices (V, 3), faces (F, 3))."""
    return [glass_world_mesh(o.id, o.name, o.pose.matrix()) for o in spec.objects]


def cast_ground_truth(
    scene, shapes: dict[int, ShapeInfo], spec: SceneSpec, camera: LightFieldCamera, T_world_cam: np.ndarray
) -> GroundTruth:
    """Cast one ray per pixel centre of every view through the Mitsuba ``scene`` (llvm variant required)."""
    import drjit as dr
    import mitsuba as mi

    if mi.variant().startswith("scalar"):
        raise RuntimeError("ground-truth ray casting needs a vectorised Mitsuba variant (llvm_ad_rgb)")
    g, H, W = camera.grid, camera.height, camera.width
    R, p0 = T_world_cam[:3, :3], T_world_cam[:3, 3]
    origins, dirs = [], []
    for s in range(g):
        for t in range(g):
            o, d = camera.pixel_rays(s, t)
            origins.append(np.broadcast_to(R @ o + p0, (H * W, 3)))
            dirs.append(d.reshape(-1, 3))
    o_w = np.concatenate(origins)
    d_cam = np.concatenate(dirs)
    norm = np.linalg.norm(d_cam, axis=1)
    d_w = (d_cam / norm[:, None]) @ R.T  # unit world directions; depth = distance / |d_cam| (d_cam has z = 1)
    n = len(o_w)
    keys = np.array(sorted(shapes), dtype=np.int64)
    ids_lut = np.array([shapes[k].object_id for k in keys], dtype=np.int16)
    glass_lut = np.array([shapes[k].glass for k in keys], dtype=bool)

    def classify(si_shape, valid):
        key = np.asarray(dr.reinterpret_array(mi.UInt32, si_shape), dtype=np.int64)
        pos = np.clip(np.searchsorted(keys, key), 0, len(keys) - 1)
        known = valid & (keys[pos] == key)
        return np.where(known, ids_lut[pos], ID_NONE), np.where(known, glass_lut[pos], False), known

    depth = np.full(n, np.inf)
    depth_opaque = np.full(n, np.inf)
    obj_id = np.zeros(n, dtype=np.int16)
    first_glass = np.zeros(n, dtype=bool)
    n_glass = np.zeros(n, dtype=np.uint8)
    travelled = np.zeros(n)
    active = np.ones(n, dtype=bool)
    org = o_w.copy()
    for k in range(MAX_INTERFACES):
        idx = np.nonzero(active)[0]
        if len(idx) == 0:
            break
        ray = mi.Ray3f(mi.Point3f(org[idx].T.astype(np.float32)), mi.Vector3f(d_w[idx].T.astype(np.float32)))
        si = scene.ray_intersect(ray)
        valid = np.asarray(si.is_valid(), dtype=bool)
        t_hit = np.asarray(si.t, dtype=np.float64)
        oid, glass, known = classify(si.shape, valid)
        hit = valid & known
        dist = travelled[idx] + np.where(hit, t_hit, 0.0)
        if k == 0:
            depth[idx[hit]] = dist[hit] / norm[idx[hit]]
            obj_id[idx[hit]] = oid[hit]
            first_glass[idx[hit]] = glass[hit]
        opaque = hit & ~glass
        depth_opaque[idx[opaque]] = dist[opaque] / norm[idx[opaque]]
        through = hit & glass
        n_glass[idx[through]] += 1
        # Continue straight through glass from just past the hit point (double precision bookkeeping).
        step = t_hit[through] + 1e-5
        travelled[idx[through]] += step
        org[idx[through]] = o_w[idx[through]] + d_w[idx[through]] * travelled[idx[through], None]
        active[idx[~through]] = False
    shape = (g, g, H, W)
    return GroundTruth(
        depth=depth.reshape(shape).astype(np.float32),
        glass_mask=first_glass.reshape(shape),
        object_id=obj_id.reshape(shape),
        depth_opaque=depth_opaque.reshape(shape).astype(np.float32),
        glass_interfaces=n_glass.reshape(shape),
        camera=camera,
        T_world_cam=np.asarray(T_world_cam, dtype=np.float64),
        scene=_plain_spec(spec),
    )


def _plain_spec(spec: SceneSpec) -> dict:
    from glassloc_sim.scenes.spec import _plain

    return _plain(spec.to_dict())
