"""Mitsuba 3 scene assembly from a SceneSpec: dielectric glassware, textured table, tray, lights.

The llvm variant (``llvm_ad_rgb``) is used when libLLVM loads, otherwise ``scalar_rgb``. Every shape is kept
separate (``optimize=False``) so ground-truth ray casting can tell objects apart.
"""

from __future__ import annotations

import functools
import os
import warnings
from dataclasses import dataclass

import numpy as np

from glassloc_sim.glassware import Table, Tray, make_object, table_texture
from glassloc_sim.scenes.spec import SceneSpec

ID_NONE = 0
ID_TABLE = -1
ID_TRAY = -2

#: Integrator choices: "glass" (default; shadow rays through glass, no caustics, see render/integrator.py) or
#: "path" (Mitsuba's stock path tracer: caustics included but speckled).
INTEGRATORS = ("glass", "path")
DEFAULT_INTEGRATOR = "glass"


def effective_integrator(integrator: str = DEFAULT_INTEGRATOR) -> str:
    """The integrator actually used for ``integrator``: "glass" falls back to "path" on ``scalar_rgb``.

    Why: the Python ``glass`` integrator is traced into one kernel by the llvm variant but would be called from
    Python once per sample by the scalar one (orders of magnitude slower; not timed here). A warning says so.
    """
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
    if integrator == "glass" and select_variant().startswith("scalar"):
        warnings.warn("Mitsuba scalar variant: the 'glass' integrator would be very slow; using 'path'", stacklevel=2)
        return "path"
    return integrator


def integrator_dict(integrator: str = DEFAULT_INTEGRATOR, *, max_depth: int = 16) -> dict:
    """Mitsuba integrator dict for ``integrator`` in :data:`INTEGRATORS` (no Russian roulette: deterministic depth).

    See :func:`effective_integrator` for the scalar-variant fallback.
    """
    integrator = effective_integrator(integrator)
    if integrator == "path":
        return {"type": "path", "max_depth": int(max_depth), "rr_depth": int(max_depth)}
    from glassloc_sim.render.integrator import register_glass_integrator

    return {"type": register_glass_integrator(), "max_depth": int(max_depth)}


@functools.cache
def select_variant(preferred: str = "") -> str:
    """Pick and set the Mitsuba variant: $GLASSLOC_MI_VARIANT, else llvm_ad_rgb if libLLVM loads, else scalar_rgb."""
    import mitsuba as mi

    wanted = preferred or os.environ.get("GLASSLOC_MI_VARIANT", "")
    for v in [wanted] if wanted else ["llvm_ad_rgb", "scalar_rgb"]:
        try:
            mi.set_variant(v)
            if v.startswith("llvm"):
                import drjit as dr

                dr.eval(mi.Float(1.0) + 1.0)  # fails here when libLLVM is missing
            return v
        except (ImportError, AttributeError, RuntimeError):
            continue
    raise RuntimeError(f"no usable Mitsuba variant among {wanted or 'llvm_ad_rgb, scalar_rgb'}")


@dataclass
class ShapeInfo:
    """What a Mitsuba shape is: ground-truth id and whether it is transparent."""

    object_id: int
    glass: bool
    name: str


def vertex_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """(V, 3) area-weighted unit vertex normals of an outward-oriented mesh."""
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-20)


def _mesh(name: str, v: np.ndarray, f: np.ndarray, *, uv: np.ndarray | None = None, smooth: bool = True):
    import drjit as dr
    import mitsuba as mi

    m = mi.Mesh(name, len(v), len(f), has_vertex_normals=smooth, has_vertex_texcoords=uv is not None)
    prm = mi.traverse(m)
    prm["vertex_positions"] = dr.ravel(mi.Point3f(np.ascontiguousarray(v.T, dtype=np.float32)))
    prm["faces"] = dr.ravel(mi.Vector3u(np.ascontiguousarray(f.T, dtype=np.uint32)))
    if smooth:
        prm["vertex_normals"] = dr.ravel(mi.Normal3f(np.ascontiguousarray(vertex_normals(v, f).T, dtype=np.float32)))
    if uv is not None:
        prm["vertex_texcoords"] = dr.ravel(mi.Point2f(np.ascontiguousarray(uv.T, dtype=np.float32)))
    prm.update()
    return m


def _transform(T: np.ndarray, v: np.ndarray) -> np.ndarray:
    return v @ T[:3, :3].T + T[:3, 3]


def scene_dict(
    spec: SceneSpec, *, include_glass: bool = True, max_depth: int = 16, integrator: str = DEFAULT_INTEGRATOR
) -> tuple[dict, list[ShapeInfo]]:
    """Mitsuba scene dictionary for ``spec`` and the ShapeInfo of every shape in insertion order."""
    import mitsuba as mi

    select_variant()
    d: dict = {"type": "scene", "integrator": integrator_dict(integrator, max_depth=max_depth)}
    infos: list[ShapeInfo] = []
    lt = spec.lighting
    if lt.environment > 0:
        d["sky"] = {"type": "constant", "radiance": {"type": "rgb", "value": [lt.environment] * 3}}
    if lt.area_light_radiance > 0:
        T = np.eye(4)
        T[:3, :3] = np.diag([1.0, -1.0, -1.0]) * (lt.area_light_size / 2) * np.array([1, 1, 1])
        T[:3, 3] = lt.area_light_position
        d["lamp"] = {
            "type": "rectangle",
            "to_world": mi.ScalarTransform4f(T.tolist()),
            "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [lt.area_light_radiance] * 3}},
            "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.0] * 3}},
        }
        infos.append(ShapeInfo(ID_NONE, False, "lamp"))
    tab = spec.table
    Tt = tab.pose.matrix()
    table = Table(size_xy=tuple(tab.size_xy), height=tab.height)
    v, f, uv = table.mesh_top()
    top = _mesh("table_top", _transform(Tt, v), f, uv=uv, smooth=False)
    tex = table_texture(tab.texture_resolution, seed=tab.texture_seed, kind=tab.texture)
    top.set_bsdf(
        mi.load_dict({"type": "diffuse", "reflectance": {"type": "bitmap", "bitmap": mi.Bitmap(tex), "raw": True}})
    )
    d["table_top"] = top
    infos.append(ShapeInfo(ID_TABLE, False, "table_top"))
    v, f = table.mesh_body()
    body = _mesh("table_body", _transform(Tt, v), f, smooth=False)
    body.set_bsdf(mi.load_dict({"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.3, 0.25, 0.2]}}))
    d["table_body"] = body
    infos.append(ShapeInfo(ID_TABLE, False, "table_body"))
    if spec.tray.enabled:
        Tr = Tt @ spec.tray.pose.matrix()
        for k, (v, f) in enumerate(Tray(size=tuple(spec.tray.size)).meshes()):
            m = _mesh(f"tray_{k}", _transform(Tr, v + np.array([0.0, 0.0, 1e-4])), f, smooth=False)
            m.set_bsdf(mi.load_dict({"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.15, 0.2, 0.3]}}))
            d[f"tray_{k}"] = m
            infos.append(ShapeInfo(ID_TRAY, False, f"tray_{k}"))
    if include_glass:
        for o in spec.objects:
            obj = make_object(o.name)
            m = _mesh(f"obj_{o.id}", _transform(o.pose.matrix(), obj.vertices), obj.faces)
            m.set_bsdf(mi.load_dict({"type": "dielectric", "int_ior": float(obj.ior), "ext_ior": 1.0}))
            d[f"obj_{o.id}"] = m
            infos.append(ShapeInfo(o.id, True, f"obj_{o.id}"))
    return d, infos


def load_scene_mitsuba(
    spec: SceneSpec, *, include_glass: bool = True, max_depth: int = 16, integrator: str = DEFAULT_INTEGRATOR
):
    """Build the Mitsuba scene; returns (scene, {registry id of shape: ShapeInfo})."""
    import drjit as dr
    import mitsuba as mi

    d, infos = scene_dict(spec, include_glass=include_glass, max_depth=max_depth, integrator=integrator)
    scene = mi.load_dict(d, optimize=False)
    by_name = {i.name: i for i in infos}
    table = {}
    for sh in scene.shapes():
        info = by_name.get(sh.id())
        if info is None:
            continue
        key = _shape_key(sh)
        table[key] = info
    del dr
    return scene, table


def _shape_key(shape) -> int:
    import drjit as dr
    import mitsuba as mi

    if mi.variant().startswith("scalar"):
        return id(shape)
    return int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(shape))[0])
