"""LeNet: size, a short deterministic training run whose loss decreases, checkpoints, and a LeNet-driven search."""

import json

import numpy as np
import pytest
import torch

from glassloc_ros.grasp import (
    CheckpointError,
    DetectionStatus,
    DetectorConfig,
    FeatureConfig,
    FeatureExtractor,
    GraspClassifier,
    GraspDetector,
    GraspInputError,
    LeNet,
    SearchConfig,
    TrainConfig,
    Workspace,
)
from glassloc_ros.grasp.classifier import DLV_OPTION_DEFAULTS, num_parameters
from glassloc_ros.grasp.sampling import sample_seeded, sample_uniform
from glassloc_ros.grasp.synthetic import make_scene, make_training_set, side_grasp_score

TINY = FeatureConfig(size_m=(0.10, 0.06, 0.10), points=(16, 10, 16), image_size=24)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_lenet_has_about_0_9m_parameters_at_paper_size():
    model = LeNet(100)
    assert 0.85e6 < num_parameters(model) < 1.0e6
    assert model(torch.zeros(2, 9, 100, 100)).shape == (2, 2)


def test_training_loss_decreases_on_labelled_synthetic_scenes():
    X, y = make_training_set(np.random.default_rng(1234), scenes=3, per_scene=60, feature_config=TINY)
    assert 0 < y.sum() < len(y)
    clf = GraspClassifier(TINY)
    history = clf.train(X, y, TrainConfig(epochs=4, batch_size=32, learning_rate=2e-3))
    assert history[-1] < history[0]
    again = GraspClassifier(TINY)
    assert again.train(X, y, TrainConfig(epochs=4, batch_size=32, learning_rate=2e-3)) == history  # seeded
    # warm start (mining rounds): continues from the trained weights, so its first epoch starts near the end
    more = clf.train(X, y, TrainConfig(epochs=1, batch_size=32, learning_rate=2e-3, warm_start=True))
    fresh = GraspClassifier(TINY).train(X, y, TrainConfig(epochs=1, batch_size=32, learning_rate=2e-3))
    assert more[0] < fresh[0] and more[0] < history[1]


def test_checkpoint_round_trip_and_errors(tmp_path):
    clf = GraspClassifier(TINY)
    x = torch.rand(5, 9, 24, 24, generator=torch.Generator().manual_seed(1234))
    path = clf.save(tmp_path / "model")
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["features"]["points"] == [16, 10, 16]
    loaded = GraspClassifier.load(path)
    np.testing.assert_allclose(loaded.scores(x), clf.scores(x), atol=1e-7)
    assert loaded.feature_config == TINY
    with pytest.raises(CheckpointError, match="cannot read"):
        GraspClassifier.load(tmp_path / "missing")
    path.write_bytes(b"corrupt")
    with pytest.raises(CheckpointError):
        GraspClassifier.load(path)
    with pytest.raises(GraspInputError, match="features must be"):
        clf.scores(torch.zeros(2, 9, 10, 10))


def test_checkpoint_records_the_dlv_normalisation(tmp_path):
    path = GraspClassifier(TINY, dlv_normalisation="ray_distribution").save(tmp_path / "rd")
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["dlv_normalisation"] == "ray_distribution"
    assert GraspClassifier.load(path).dlv_normalisation == "ray_distribution"
    del meta["dlv_normalisation"]  # checkpoints from before the field: trained on eq. 3 volumes
    path.with_suffix(".json").write_text(json.dumps(meta))
    assert GraspClassifier.load(path).dlv_normalisation == "eq3"
    meta["dlv_normalisation"] = "softmax"
    path.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="dlv_normalisation must be one of"):
        GraspClassifier.load(path)
    with pytest.raises(GraspInputError, match="dlv_normalisation"):
        GraspClassifier(TINY, dlv_normalisation="eq.3")


def test_checkpoint_records_the_dlv_options(tmp_path):
    clf = GraspClassifier(TINY, dlv_options={"ray_range": "workspace"})
    assert clf.dlv_options == {"ray_range": "workspace", "cost_window_px": 1, "fusion": "sum"}  # the rest: defaults
    path = clf.save(tmp_path / "ws")
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["dlv_options"] == clf.dlv_options
    assert GraspClassifier.load(path).dlv_options == clf.dlv_options
    del meta["dlv_options"]  # checkpoints from before the field: trained on DLVConfig's defaults
    path.with_suffix(".json").write_text(json.dumps(meta))
    assert GraspClassifier.load(path).dlv_options == DLV_OPTION_DEFAULTS
    assert clf.dlv_option_mismatches({"ray_range": "workspace", "cost_window_px": 0, "fusion": ""}) == []
    assert clf.dlv_option_mismatches({"ray_range": "viewpoint", "cost_window_px": 5, "fusion": "sum"}) == [
        "ray_range 'viewpoint' (the model's: 'workspace')",
        "cost_window_px 5 (the model's: 1)",
    ]
    for bad, match in (
        ({"ray_range": "box"}, "ray_range must be one of"),
        ({"cost_window_px": 2}, "cost_window_px must be an odd integer"),
        ({"fusion": "max"}, "fusion must be one of"),
        ({"window": 3}, "unknown DLV options"),
        (["ray_range"], "must be a mapping"),
    ):
        meta["dlv_options"] = bad
        path.with_suffix(".json").write_text(json.dumps(meta))
        with pytest.raises(CheckpointError, match=match):
            GraspClassifier.load(path)


def test_lenet_driven_search_converges_to_the_high_score_region():
    """Teach a LeNet the analytic side-grasp score of one cup, then search with the network as the scorer."""
    rng = np.random.default_rng(1234)
    scene = make_scene(rng, cups=1, voxel_size_m=0.005, noise=0.02)
    cup = scene.cups[0]
    centre = np.array([*cup.centre_xy, cup.height_m / 2])
    ws = Workspace.around(scene.volume, table_height_m=0.0)
    # Training poses: uniform, plus perturbations of good side grasps so both classes are present.
    good = sample_seeded(300, scene.volume, ws, rng=rng)
    good[:, :3, 3] = centre + rng.normal(0, 0.006, size=(len(good), 3))
    T = np.concatenate([sample_uniform(300, ws, rng=rng), good])
    y = (side_grasp_score(T, centre) > 0.5).astype(np.int64)
    X = FeatureExtractor(scene.volume, TINY).extract(T).numpy()
    clf = GraspClassifier(TINY)
    clf.train(X, y, TrainConfig(epochs=12, batch_size=32, learning_rate=2e-3))
    config = DetectorConfig(
        search=SearchConfig(particles=60, iterations=15, min_score=0.3), table_height_m=0.0, sampler="mixed"
    )
    det = GraspDetector(clf, config).detect(scene.volume)
    assert det.status is DetectionStatus.OK, det.reason
    assert np.linalg.norm(det.poses[0, :3, 3] - centre) < 0.03
    assert side_grasp_score(det.poses[:1], centre)[0] > 0.2
