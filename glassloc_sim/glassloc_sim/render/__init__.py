"""Mitsuba 3 light-field renderer with exact ray-cast ground truth, pictures and the glassloc-render CLI."""

from glassloc_sim.render.ground_truth import GroundTruth, cast_ground_truth, gt_path_for, scene_glass_meshes
from glassloc_sim.render.lightfield import RenderError, render_lightfield, render_views, view_seed
from glassloc_sim.render.mitsuba_scene import (
    DEFAULT_INTEGRATOR,
    ID_NONE,
    ID_TABLE,
    ID_TRAY,
    INTEGRATORS,
    load_scene_mitsuba,
    select_variant,
)

__all__ = [
    "DEFAULT_INTEGRATOR",
    "ID_NONE",
    "ID_TABLE",
    "ID_TRAY",
    "INTEGRATORS",
    "GroundTruth",
    "RenderError",
    "cast_ground_truth",
    "gt_path_for",
    "load_scene_mitsuba",
    "render_lightfield",
    "render_views",
    "scene_glass_meshes",
    "select_variant",
    "view_seed",
]
