"""Grasp training data from the simulator (GlassLoc IV-D): rendered light fields -> DLV -> labelled features."""

from glassloc_sim.grasp_data.dataset import (
    DatasetConfig,
    GraspDataError,
    SceneSamples,
    dlv_build_options,
    generate_dataset,
    generate_scene,
    load_shards,
    scene_surface,
)

__all__ = [
    "DatasetConfig",
    "GraspDataError",
    "SceneSamples",
    "dlv_build_options",
    "generate_dataset",
    "generate_scene",
    "load_shards",
    "scene_surface",
]
