"""Labelled grasp features from rendered clutter scenes (GlassLoc IV-D, with the simulator instead of taped glass).

Per scene (one shard each, so an interrupted run resumes where it stopped):

1. ``random_clutter(seed)``: 2-4 settled glass objects on the table;
2. two light fields from ``default_viewpoints`` (the paper's two viewpoints per pick), ``render_lightfield``;
3. the DLV over the workspace box from ``build_dlv`` (the detector's real input, not a synthetic shell);
4. grasp candidates: GPG-like candidates seeded on the *ground-truth* surfaces (the paper ran GPD on point clouds
   of the taped objects), GPG-like candidates seeded on the DLV (what the detector proposes at run time) and
   uniform ones (paper sampler), all in the workspace and clear of the table;
5. geometric labels (``glassloc_ros.grasp.labels.label_grasps``) against area-uniform samples of
   ``GroundTruth.world_meshes()``; the table is the plane z = ``table_height_m``;
6. all positives and up to ``negative_ratio`` x as many negatives (paper: ~10k positive : 15k negative), and
   their 9-channel features (``FeatureExtractor`` on the DLV).

Shard ``shard_<k>.npz``: ``features`` (N, 9, S, S) float32, ``labels`` (N,) {0, 1}, ``label_codes`` (N,)
``GraspLabel``, ``poses`` (N, 4, 4) world, ``source`` (N,) 0 = ground-truth seeded, 1 = DLV seeded, 2 = uniform,
``scene_seed``; with ``keep_volumes`` also ``volume_<k>.npz`` (the DLV). ``manifest.json`` holds the
configuration and per-scene counts; ``previews/`` PNGs of positive and negative samples and of the labelled
grasps drawn over the DLV. Not modelled: the tray and other opaque obstacles (only glass meshes and the table
are in the label check), grasp dynamics (labels are geometric, see ``labels.py``).
"""

from __future__ import annotations

import functools
import io
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from glassloc_ros.dlv import DLVConfig, DLVInputError, WorkspaceGrid, build_dlv
from glassloc_ros.fileio import atomic_write
from glassloc_ros.grasp import FeatureConfig, FeatureExtractor, GraspInputError, LikelihoodVolume, Workspace
from glassloc_ros.grasp.classifier import DLV_OPTION_DEFAULTS, check_dlv_options
from glassloc_ros.grasp.features import FAST_FEATURES
from glassloc_ros.grasp.labels import GraspLabel, LabelConfig, label_grasps, sample_mesh_surface
from glassloc_ros.grasp.pictures import feature_grid, grasps_on_volume, write_png
from glassloc_ros.grasp.sampling import sample_seeded, sample_uniform
from glassloc_ros.grasp.synthetic import shell_volume
from glassloc_ros.lightfield import LightFieldCamera
from glassloc_sim.grasp_data.viewpoints import VIEWPOINT_SETS, training_viewpoints

SOURCE_GT, SOURCE_DLV, SOURCE_UNIFORM = 0, 1, 2


class GraspDataError(ValueError):
    """Bad dataset configuration or unreadable shards."""


@functools.cache
def _world_box() -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """The table-top workspace of config/world.yaml: the box the deployed DLV is built on."""
    from glassloc_ros.world import load_world

    w = load_world()
    return tuple(w.workspace_min), tuple(w.workspace_max)


@dataclass(frozen=True)
class DatasetConfig:
    """Sizes of the generated data set (defaults: the CI-sized light field, 2 mm DLV, fast features).

    Attributes
    ----------
    scenes, first_seed : scene k uses ``random_clutter(first_seed + k)``.
    camera, spp : light-field camera and samples per pixel of the renders.
    box_min, box_max : workspace / DLV box in the world frame (metres); the table top is z = table_height_m.
    voxel_size_m, num_depths : DLV grid and depth hypotheses.
    candidates : candidates per scene; split ``gt_fraction`` / ``dlv_fraction`` / rest uniform.
    negative_ratio : at most this many negatives per positive are kept (at least ``min_negatives``).
    surface_spacing_m : spacing of the ground-truth surface samples used for labels.
    viewpoints : capture viewpoints of the renders (:data:`.viewpoints.VIEWPOINT_SETS`: "default", the two of
        ``render.cli.default_viewpoints``; "ring", the six ring_* viewpoints of config/viewpoints.yaml; "wide",
        ring_m60 and ring_p60).
    dlv_fusion, dlv_cost_window_px : ``DLVConfig.fusion`` ("sum", eq. 1; "nofit", the "no depth fits" cue) and
        ``DLVConfig.cost_window_px`` of the volumes.
    These three are left out of :meth:`to_dict` (and so of the manifest) at their defaults, so data sets made
    before them keep their configuration; the DLV options are written as the manifest's ``config.dlv``, which the
    trainer copies into the model's ``dlv_options``.
    """

    scenes: int = 4
    first_seed: int = 0
    camera: LightFieldCamera = field(
        default_factory=lambda: LightFieldCamera(width=128, height=128, fx=176.0, fy=176.0, cx=63.5, cy=63.5)
    )
    spp: int = 8
    box_min: tuple[float, float, float] = field(default_factory=lambda: _world_box()[0])
    box_max: tuple[float, float, float] = field(default_factory=lambda: _world_box()[1])
    table_height_m: float = 0.0
    voxel_size_m: float = 0.002
    num_depths: int = 100
    features: FeatureConfig = FAST_FEATURES
    candidates: int = 3000
    gt_fraction: float = 0.7
    dlv_fraction: float = 0.15
    negative_ratio: float = 1.5
    min_negatives: int = 20
    surface_spacing_m: float = 0.003
    keep_volumes: bool = False
    previews: bool = True
    viewpoints: str = "default"
    dlv_fusion: str = "sum"
    dlv_cost_window_px: int = 1

    def __post_init__(self) -> None:
        if self.viewpoints not in VIEWPOINT_SETS:
            raise GraspDataError(f"viewpoints must be one of {VIEWPOINT_SETS}, got {self.viewpoints!r}")
        try:
            DLVConfig(fusion=self.dlv_fusion, cost_window_px=self.dlv_cost_window_px).validate()
        except DLVInputError as err:
            raise GraspDataError(f"dlv options: {err}") from err
        if self.scenes < 1 or self.candidates < 1 or self.spp < 1:
            raise GraspDataError(f"scenes, candidates and spp must be >= 1, got {self.scenes}, {self.candidates}")
        if not (self.gt_fraction >= 0 and self.dlv_fraction >= 0 and self.gt_fraction + self.dlv_fraction <= 1):
            raise GraspDataError("gt_fraction and dlv_fraction must be >= 0 and sum to <= 1")
        if not (self.voxel_size_m > 0 and self.surface_spacing_m > 0 and self.negative_ratio >= 0):
            raise GraspDataError("voxel_size_m, surface_spacing_m must be > 0 and negative_ratio >= 0")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["camera"] = {k: getattr(self.camera, k) for k in ("width", "height", "fx", "fy", "cx", "cy", "grid")}
        d["features"] = self.features.to_dict()
        if d.pop("viewpoints") != "default":
            d["viewpoints"] = self.viewpoints
        dlv = {"fusion": d.pop("dlv_fusion"), "cost_window_px": d.pop("dlv_cost_window_px")}
        dlv = {k: v for k, v in dlv.items() if v != getattr(DLVConfig(), k)}
        if dlv:
            d["dlv"] = dlv
        return json.loads(json.dumps(d))  # tuples -> lists: equal to what manifest.json reads back


@dataclass
class SceneSamples:
    """What one scene contributed (also written to its shard)."""

    scene_seed: int
    features: np.ndarray  # (N, 9, S, S) float32
    labels: np.ndarray  # (N,) int64 {0, 1}
    label_codes: np.ndarray  # (N,) GraspLabel
    poses: np.ndarray  # (N, 4, 4) world frame
    source: np.ndarray  # (N,) SOURCE_*
    volume: LikelihoodVolume
    candidates: int
    positives_found: int
    seconds: dict[str, float]


def scene_surface(meshes, *, spacing_m: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Area-uniform (P, 3) points and outward normals on glass meshes (world frame).

    ``meshes``: ``GroundTruth.world_meshes()`` or ``render.scene_glass_meshes(spec)`` (id, name, vertices, faces).
    Deterministic for ``seed``: the labels of a shard can be recomputed from its poses.
    """
    rng = np.random.default_rng(seed)
    pts, nrm = [], []
    for _id, _name, vertices, faces in meshes:
        p, n = sample_mesh_surface(vertices, faces, spacing_m=spacing_m, rng=rng)
        pts.append(p)
        nrm.append(n)
    if not pts:
        raise GraspDataError("the scene has no glass objects")
    return np.concatenate(pts), np.concatenate(nrm)


def _save_npz(path: Path, **arrays) -> Path:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return atomic_write(path, buf.getvalue())


def generate_scene(
    k: int, config: DatasetConfig, *, progress: Callable[[str], None] | None = None, device: str = "cpu"
) -> SceneSamples:
    """Render, build the DLV, sample, label and featurise scene ``k`` (seed ``first_seed + k``)."""
    from glassloc_sim.render import render_lightfield
    from glassloc_sim.scenes import random_clutter

    say = progress or (lambda _m: None)
    seed = config.first_seed + k
    times: dict[str, float] = {}
    t0 = time.perf_counter()
    spec = random_clutter(seed)
    times["scene"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    light_fields, gt = [], None
    for i, T_world_cam in enumerate(training_viewpoints(config.viewpoints)):
        lf, g = render_lightfield(spec, config.camera, T_world_cam, spp=config.spp, seed=1000 * seed + i)
        light_fields.append(lf)
        gt = gt or g
    times["render"] = time.perf_counter() - t0
    say(
        f"scene {k} (seed {seed}): {len(spec.objects)} objects rendered from {len(light_fields)} viewpoints in "
        f"{times['render']:.1f} s"
    )
    t0 = time.perf_counter()
    grid = WorkspaceGrid.from_box(config.box_min, config.box_max, config.voxel_size_m)
    dlv_config = DLVConfig(
        num_depths=config.num_depths, device=device, fusion=config.dlv_fusion, cost_window_px=config.dlv_cost_window_px
    )
    dlv = build_dlv(light_fields, grid, dlv_config)
    volume = LikelihoodVolume(dlv.volume, grid.T_world_grid, grid.voxel_size_m, grid.frame_id)
    times["dlv"] = time.perf_counter() - t0
    say(f"scene {k}: DLV {volume.shape} in {times['dlv']:.1f} s (max {volume.data.max():.3f})")

    t0 = time.perf_counter()
    points, normals = scene_surface(gt.world_meshes(), spacing_m=config.surface_spacing_m, seed=seed)
    rng = np.random.default_rng(seed)
    ws = Workspace(config.box_min, config.box_max, config.table_height_m)
    lo, hi = np.array(config.box_min), np.array(config.box_max)
    shell = shell_volume(points, lo, hi, config.voxel_size_m, noise=0.0, rng=rng)
    n_gt = round(config.candidates * config.gt_fraction)
    n_dlv = round(config.candidates * config.dlv_fraction)
    parts = [
        sample_seeded(n_gt, shell, ws, rng=rng),
        sample_seeded(n_dlv, volume, ws, rng=rng) if volume.data.max() > 0 else np.zeros((0, 4, 4)),
    ]
    parts.append(sample_uniform(config.candidates - len(parts[0]) - len(parts[1]), ws, rng=rng))
    T = np.concatenate(parts)
    source = np.concatenate(
        [np.full(len(p), k) for p, k in zip(parts, (SOURCE_GT, SOURCE_DLV, SOURCE_UNIFORM), strict=True)]
    )
    codes, _ = label_grasps(T, points, normals, config=LabelConfig(table_height_m=config.table_height_m))
    y = (codes == GraspLabel.SUCCESS).astype(np.int64)
    pos, neg = np.flatnonzero(y == 1), np.flatnonzero(y == 0)
    n_neg = min(len(neg), max(int(config.negative_ratio * len(pos)), config.min_negatives))
    sel = np.sort(np.concatenate([pos, rng.choice(neg, size=n_neg, replace=False)]))
    times["label"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    feats = FeatureExtractor(volume, config.features, device=device, chunk=128).extract(T[sel]).cpu().numpy()
    times["features"] = time.perf_counter() - t0
    say(f"scene {k}: {len(T)} candidates, {len(pos)} positive; kept {len(pos)} + {n_neg} negative")
    return SceneSamples(seed, feats, y[sel], codes[sel], T[sel], source[sel], volume, len(T), len(pos), times)


def _previews(out: Path, k: int, s: SceneSamples) -> None:
    prev = out / "previews"
    for label, name in ((1, "positive"), (0, "negative")):
        idx = np.flatnonzero(s.labels == label)
        if len(idx):
            write_png(prev / f"scene_{k:05d}_{name}.png", feature_grid(s.features[idx[0]]))
    write_png(
        prev / f"scene_{k:05d}_grasps.png",
        grasps_on_volume(s.volume, s.poses, s.labels.astype(np.float64)),  # green = positive, red = negative
    )


def generate_dataset(
    out_dir: str | Path,
    config: DatasetConfig,
    *,
    progress: Callable[[str], None] | None = None,
    device: str = "cpu",
    resume: bool = True,
) -> dict:
    """Write one shard per scene into ``out_dir`` (existing shards are kept when ``resume``) and a manifest."""
    out = Path(out_dir)
    say = progress or (lambda _m: None)
    manifest_path = out / "manifest.json"
    manifest = {"config": config.to_dict(), "scenes": {}}
    if resume and manifest_path.exists():
        old = json.loads(manifest_path.read_text())
        if old.get("config") != manifest["config"]:
            raise GraspDataError(f"{out} holds a data set of another configuration; use a new folder")
        manifest = old
    start = time.perf_counter()
    for k in range(config.scenes):
        shard = out / f"shard_{k:05d}.npz"
        if resume and shard.exists() and str(k) in manifest["scenes"]:
            say(f"scene {k + 1}/{config.scenes}: shard exists, skipped")
            continue
        s = generate_scene(k, config, progress=say, device=device)
        _save_npz(
            shard,
            features=s.features,
            labels=s.labels,
            label_codes=s.label_codes,
            poses=s.poses,
            source=s.source,
            scene_seed=np.int64(s.scene_seed),
        )
        if config.keep_volumes:
            _save_npz(
                out / f"volume_{k:05d}.npz",
                data=s.volume.data,
                T_world_grid=s.volume.T_world_grid,
                voxel_size_m=np.float64(s.volume.voxel_size_m),
            )
        if config.previews:
            _previews(out, k, s)
        manifest["scenes"][str(k)] = {
            "seed": s.scene_seed,
            "candidates": s.candidates,
            "positives_found": s.positives_found,
            "samples": len(s.labels),
            "positives": int(s.labels.sum()),
            "seconds": s.seconds,
        }
        atomic_write(manifest_path, json.dumps(manifest, indent=2).encode())
        done = k + 1
        eta = (time.perf_counter() - start) / done * (config.scenes - done)
        say(f"scene {done}/{config.scenes} written ({len(s.labels)} samples); about {eta:.0f} s left")
    atomic_write(manifest_path, json.dumps(manifest, indent=2).encode())
    return manifest


#: The ``DLVConfig`` options recorded under the manifest's config "dlv" by :mod:`.rebuild`.
DLV_MANIFEST_OPTIONS = ("normalisation", "num_depths", "ray_range", "cost_window_px", "fusion")


def dlv_build_options(manifest: dict) -> tuple[str, dict[str, str | int]]:
    """(normalisation, the other :data:`DLV_OPTION_DEFAULTS`) of the DLVs a data set's features come from.

    A classifier trained on the data set records them, so the detector can tell volumes built otherwise. A
    manifest without a "dlv" record (``generate_dataset``'s) was built with ``DLVConfig``'s defaults.
    """
    dlv = manifest.get("config", {}).get("dlv", {})
    try:
        options = check_dlv_options({k: v for k, v in dlv.items() if k in DLV_OPTION_DEFAULTS})
    except GraspInputError as err:
        raise GraspDataError(f"manifest: {err}") from err
    return str(dlv.get("normalisation", DLVConfig().normalisation)), options


def load_shards(paths: list[str | Path] | str | Path) -> dict[str, np.ndarray]:
    """Concatenate shards (a folder, or a list of shard files); adds ``scene`` = the shard's scene seed per row."""
    if isinstance(paths, str | Path) and Path(paths).is_dir():
        files = sorted(Path(paths).glob("shard_*.npz"))
    else:
        files = [Path(p) for p in ([paths] if isinstance(paths, str | Path) else paths)]
    if not files:
        raise GraspDataError(f"no shard_*.npz files in {paths}")
    keys = ("features", "labels", "label_codes", "poses", "source")
    parts: dict[str, list[np.ndarray]] = {k: [] for k in (*keys, "scene")}
    for f in files:
        try:
            with np.load(f) as z:
                for k in keys:
                    parts[k].append(z[k])
                parts["scene"].append(np.full(len(z["labels"]), int(z["scene_seed"])))
        except (OSError, KeyError, ValueError) as err:
            raise GraspDataError(f"cannot read shard {f}: {err}") from err
    return {k: np.concatenate(v) for k, v in parts.items()}
