"""Grasp training data from a tiny rendered scene: files, labels and features agree with direct core calls."""

import json

import numpy as np
import pytest

from glassloc_ros.grasp import FeatureConfig, FeatureExtractor, LikelihoodVolume
from glassloc_ros.grasp.labels import LabelConfig, label_grasps
from glassloc_ros.lightfield import LightFieldCamera
from glassloc_sim.grasp_data import DatasetConfig, GraspDataError, generate_dataset, load_shards, scene_surface
from glassloc_sim.grasp_data.__main__ import main as cli_main

TINY = FeatureConfig(size_m=(0.10, 0.06, 0.10), points=(16, 10, 16), image_size=24)
CAMERA = LightFieldCamera(width=32, height=32, fx=44.0, fy=44.0, cx=15.5, cy=15.5, grid=3)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("grasp_data")
    config = DatasetConfig(
        scenes=1,
        first_seed=3,
        camera=CAMERA,
        spp=2,
        voxel_size_m=0.005,
        num_depths=12,
        features=TINY,
        candidates=80,
        surface_spacing_m=0.004,
        keep_volumes=True,
    )
    lines: list[str] = []
    manifest = generate_dataset(out, config, progress=lines.append)
    return out, config, manifest, lines


def test_files_manifest_and_progress(tiny_dataset):
    out, config, manifest, lines = tiny_dataset
    assert (out / "shard_00000.npz").exists() and (out / "volume_00000.npz").exists()
    assert (out / "previews" / "scene_00000_grasps.png").stat().st_size > 0
    assert json.loads((out / "manifest.json").read_text()) == manifest
    entry = manifest["scenes"]["0"]
    assert entry["seed"] == 3 and entry["candidates"] == 80
    assert any("DLV" in m for m in lines) and any("written" in m for m in lines)
    data = load_shards(out / "shard_00000.npz")  # (the mining test adds shard_mined_00000.npz to the folder)
    assert data["features"].shape == (entry["samples"], 9, 24, 24)
    assert set(np.unique(data["labels"])) <= {0, 1} and np.all(data["scene"] == 3)
    # Resuming with the same configuration skips the shard; another configuration is refused.
    again: list[str] = []
    generate_dataset(out, config, progress=again.append)
    assert any("skipped" in m for m in again)
    with pytest.raises(GraspDataError, match="another configuration"):
        generate_dataset(out, DatasetConfig(scenes=1, camera=CAMERA, spp=3, features=TINY))


def test_labels_and_features_match_direct_calls(tiny_dataset):
    from glassloc_sim.render import scene_glass_meshes
    from glassloc_sim.scenes import random_clutter

    out, _config, _manifest, _ = tiny_dataset
    with np.load(out / "shard_00000.npz") as z:
        poses, codes, labels, feats = z["poses"], z["label_codes"], z["labels"], z["features"]
    with np.load(out / "volume_00000.npz") as v:
        volume = LikelihoodVolume(v["data"], v["T_world_grid"], float(v["voxel_size_m"]))
    assert volume.data.max() > 0  # the DLV saw something, so the feature comparison is not 0 == 0
    points, normals = scene_surface(scene_glass_meshes(random_clutter(3)), spacing_m=0.004, seed=3)
    direct, _ = label_grasps(poses, points, normals, config=LabelConfig(table_height_m=0.0))
    np.testing.assert_array_equal(direct, codes)
    np.testing.assert_array_equal(labels, (direct == 0).astype(np.int64))
    np.testing.assert_allclose(FeatureExtractor(volume, TINY).extract(poses).numpy(), feats, atol=1e-6)


def test_cli_rejects_bad_sizes(tmp_path, capsys):
    assert cli_main(["--out", str(tmp_path), "--scenes", "0"]) == 2
    assert "scenes" in capsys.readouterr().err


def test_hard_negative_mining_adds_labelled_search_results(tiny_dataset):
    from glassloc_ros.grasp import GraspClassifier
    from glassloc_sim.grasp_data.mining import SOURCE_SEARCH, mine_scene
    from glassloc_sim.render import scene_glass_meshes
    from glassloc_sim.scenes import random_clutter

    out, _config, manifest, _ = tiny_dataset
    info = mine_scene(out, 0, GraspClassifier(TINY), iterations=2, particles=10)
    with np.load(out / "shard_mined_00000.npz") as z:
        poses, codes, source = z["poses"], z["label_codes"], z["source"]
    assert info["samples"] == len(poses) >= 10 and np.all(source == SOURCE_SEARCH)
    points, normals = scene_surface(scene_glass_meshes(random_clutter(3)), spacing_m=0.004, seed=3)
    direct, _ = label_grasps(poses, points, normals, config=LabelConfig(table_height_m=0.0))
    np.testing.assert_array_equal(direct, codes)
    assert len(load_shards(out)["labels"]) == manifest["scenes"]["0"]["samples"] + len(poses)
    from glassloc_sim.grasp_data.mining import evaluate_search

    ev = evaluate_search(out, 0, GraspClassifier(TINY), iterations=1)
    assert 1 <= ev["grasps"] == len(ev["labels"]) and 0 <= ev["successes"] <= ev["grasps"]
    with pytest.raises(GraspDataError, match="features differ"):
        mine_scene(out, 0, GraspClassifier(FeatureConfig(points=(8, 8, 8), image_size=24)), iterations=1)


def test_ring_viewpoints_and_the_cue_are_recorded_for_the_trainer(tmp_path):
    """A data set rendered from the six ring viewpoints on ``fusion: nofit`` volumes: the manifest says so, the
    trainer's reading of it gives the model's dlv_options, and the volumes are the cue (values in [0, 1))."""
    from glassloc_sim.grasp_data.dataset import dlv_build_options

    assert "viewpoints" not in DatasetConfig().to_dict() and "dlv" not in DatasetConfig().to_dict()
    with pytest.raises(GraspDataError, match="viewpoints"):
        DatasetConfig(viewpoints="everywhere")
    with pytest.raises(GraspDataError, match="fusion"):
        DatasetConfig(dlv_fusion="product")
    with pytest.raises(GraspDataError, match="cost_window_px"):
        DatasetConfig(dlv_cost_window_px=2)
    config = DatasetConfig(scenes=1, first_seed=3, camera=CAMERA, spp=1, voxel_size_m=0.01, num_depths=8,
                           features=TINY, candidates=40, surface_spacing_m=0.006, keep_volumes=True, previews=False,
                           viewpoints="ring", dlv_fusion="nofit", dlv_cost_window_px=3)  # fmt: skip
    lines: list[str] = []
    manifest = generate_dataset(tmp_path, config, progress=lines.append)
    assert manifest["config"]["viewpoints"] == "ring"
    assert manifest["config"]["dlv"] == {"fusion": "nofit", "cost_window_px": 3}
    assert any("from 6 viewpoints" in line for line in lines)
    normalisation, options = dlv_build_options(json.loads((tmp_path / "manifest.json").read_text()))
    assert (options["fusion"], options["cost_window_px"], normalisation) == ("nofit", 3, "eq3")
    with np.load(tmp_path / "volume_00000.npz") as z:
        data = z["data"]
    assert data.max() < 1.0 and data.min() >= 0.0 and np.count_nonzero(data) > data.size // 2
