"""Mining over the search trajectory and re-featurising a data set on other DLVs, on one tiny rendered scene."""

import json

import numpy as np
import pytest

from glassloc_ros.grasp import FeatureConfig, FeatureExtractor, GraspClassifier, LikelihoodVolume
from glassloc_ros.grasp.labels import LabelConfig, label_grasps

grasp_data = pytest.importorskip("glassloc_sim.grasp_data")

TINY = FeatureConfig(size_m=(0.10, 0.06, 0.10), points=(16, 10, 16), image_size=24)
pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    from glassloc_ros.lightfield import LightFieldCamera

    out = tmp_path_factory.mktemp("grasp_mining")
    config = grasp_data.DatasetConfig(
        scenes=1,
        first_seed=3,
        camera=LightFieldCamera(width=32, height=32, fx=44.0, fy=44.0, cx=15.5, cy=15.5, grid=3),
        spp=2,
        voxel_size_m=0.005,
        num_depths=12,
        features=TINY,
        candidates=80,
        surface_spacing_m=0.004,
        keep_volumes=True,
    )
    grasp_data.generate_dataset(out, config)
    return out


def test_trajectory_mining_keeps_the_visited_poses_with_true_labels(tiny_dataset):
    from glassloc_sim.grasp_data.mining import mine_scene
    from glassloc_sim.render import scene_glass_meshes
    from glassloc_sim.scenes import random_clutter

    out = tiny_dataset
    clf = GraspClassifier(TINY)
    plain = mine_scene(out, 0, clf, iterations=2, particles=10, tag="plain")
    traj = mine_scene(out, 0, clf, iterations=2, particles=10, trajectory=3, tag="traj")
    assert plain["samples"] == 10 + plain["best_grasps"]
    assert traj["samples"] == 3 * 3 + plain["samples"]  # 3 poses from each of the 3 scorings, then the same end
    with np.load(out / "shard_mined_plain_00000.npz") as a, np.load(out / "shard_mined_traj_00000.npz") as b:
        np.testing.assert_array_equal(b["poses"][9:], a["poses"])  # the search itself is unchanged
        poses, codes = b["poses"], b["label_codes"]
    points, normals = grasp_data.scene_surface(scene_glass_meshes(random_clutter(3)), spacing_m=0.004, seed=3)
    direct, _ = label_grasps(poses, points, normals, config=LabelConfig(table_height_m=0.0))
    np.testing.assert_array_equal(direct, codes)
    with pytest.raises(grasp_data.GraspDataError, match="tag"):
        mine_scene(out, 0, clf, iterations=1, particles=4, tag="../x")


def test_rebuild_reproduces_the_renders_and_keeps_labels(tiny_dataset, tmp_path):
    from glassloc_ros.dlv import DLVConfig
    from glassloc_sim.grasp_data.rebuild import rebuild_dataset

    src = tiny_dataset
    same = rebuild_dataset(src, tmp_path / "eq3", DLVConfig(num_depths=12))
    with np.load(src / "volume_00000.npz") as a, np.load(tmp_path / "eq3" / "volume_00000.npz") as b:
        np.testing.assert_allclose(b["data"], a["data"], rtol=1e-5, atol=1e-7)  # same renders, same DLV
    assert same["config"]["dlv"]["normalisation"] == "eq3"
    rd = DLVConfig(num_depths=12, normalisation="ray_distribution", ray_range="workspace")
    manifest = rebuild_dataset(src, tmp_path / "rd", rd)
    assert json.loads((tmp_path / "rd" / "manifest.json").read_text()) == manifest
    assert manifest["config"]["dlv"] == {
        "normalisation": "ray_distribution", "num_depths": 12, "ray_range": "workspace", "cost_window_px": 1,
        "fusion": "sum",
    }  # fmt: skip
    with np.load(tmp_path / "rd" / "volume_00000.npz") as v:
        volume = LikelihoodVolume(v["data"], v["T_world_grid"], float(v["voxel_size_m"]))
    for name in ("shard_00000.npz", "shard_mined_traj_00000.npz"):
        with np.load(src / name) as a, np.load(tmp_path / "rd" / name) as b:
            for key in ("labels", "label_codes", "poses", "source"):
                np.testing.assert_array_equal(b[key], a[key])
            assert not np.allclose(b["features"], a["features"])
            direct = FeatureExtractor(volume, TINY).extract(b["poses"]).numpy()
            np.testing.assert_allclose(b["features"], direct, rtol=1e-5, atol=1e-6)
    with pytest.raises(grasp_data.GraspDataError, match="another folder"):
        rebuild_dataset(src, src, DLVConfig(num_depths=12))


def test_a_data_sets_dlv_options_come_from_its_manifest(tiny_dataset, tmp_path):
    """What a classifier trained on the data set records (scripts/train_grasp_classifier.py)."""
    from glassloc_ros.dlv import DLVConfig
    from glassloc_sim.grasp_data.rebuild import rebuild_dataset

    original = json.loads((tiny_dataset / "manifest.json").read_text())
    assert "dlv" not in original["config"]  # generate_dataset builds with DLVConfig's defaults
    assert grasp_data.dlv_build_options(original) == ("eq3", {"ray_range": "viewpoint", "cost_window_px": 1,
                                                              "fusion": "sum"})  # fmt: skip
    manifest = rebuild_dataset(tiny_dataset, tmp_path / "w3", DLVConfig(num_depths=12, cost_window_px=3))
    assert grasp_data.dlv_build_options(manifest) == ("eq3", {"ray_range": "viewpoint", "cost_window_px": 3,
                                                              "fusion": "sum"})  # fmt: skip
    manifest["config"]["dlv"]["fusion"] = "max"
    with pytest.raises(grasp_data.GraspDataError, match="fusion must be one of"):
        grasp_data.dlv_build_options(manifest)
