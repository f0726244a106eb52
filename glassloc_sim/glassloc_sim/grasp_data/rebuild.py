"""Re-featurise an existing grasp data set on DLVs built with other options (e.g. ``normalisation``).

Labels are geometric (poses against ground-truth meshes), so they do not depend on the DLV: only the renders, the
DLV and the features need to be redone, which skips the labelling that dominates data generation
(docs/grasp.md). Each scene is re-rendered exactly as ``dataset.generate_scene`` renders it (same camera, spp and
seeds), its DLV rebuilt with the new ``DLVConfig`` and every shard of the scene (``shard_<k>.npz`` and mined
``shard_mined_*<k>.npz``) written to the new folder with the same poses, labels and sources and new features.
The new ``manifest.json`` records the DLV options; ``volume_<k>.npz`` are always kept (mining needs them).

    python -m glassloc_sim.grasp_data.rebuild --data DIR --out DIR2 --normalisation ray_distribution
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from glassloc_ros.dlv import DLVConfig, WorkspaceGrid, build_dlv
from glassloc_ros.fileio import atomic_write
from glassloc_ros.grasp import FeatureConfig, FeatureExtractor, LikelihoodVolume
from glassloc_ros.lightfield import LightFieldCamera
from glassloc_sim.grasp_data.dataset import DLV_MANIFEST_OPTIONS, GraspDataError, _save_npz
from glassloc_sim.grasp_data.viewpoints import VIEWPOINT_SETS, training_viewpoints


def scene_shards(data_dir: Path, k: int) -> list[Path]:
    """Every shard of scene ``k``: the sampled one first, then mined ones (any tag)."""
    files = [data_dir / f"shard_{k:05d}.npz"]
    files += sorted(data_dir.glob(f"shard_mined_*{k:05d}.npz"))
    return [f for f in files if f.exists()]


def rebuild_scene(
    data_dir: Path,
    out_dir: Path,
    k: int,
    dlv_config: DLVConfig,
    *,
    device: str = "cpu",
    progress: Callable[[str], None] | None = None,
    viewpoints: str | None = None,
) -> dict:
    """Render scene ``k`` again, build its DLV with ``dlv_config``, write its volume and re-featurised shards."""
    from glassloc_sim.render import render_lightfield
    from glassloc_sim.scenes import random_clutter

    say = progress or (lambda _m: None)
    cfg = json.loads((data_dir / "manifest.json").read_text())["config"]
    seed = int(cfg["first_seed"]) + k
    which = viewpoints or cfg.get("viewpoints", "default")
    cam = LightFieldCamera(**cfg["camera"])
    times = {}
    t0 = time.perf_counter()
    spec = random_clutter(seed)
    lfs = [
        render_lightfield(spec, cam, T, spp=int(cfg["spp"]), seed=1000 * seed + i)[0]
        for i, T in enumerate(training_viewpoints(which))
    ]
    times["render"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    grid = WorkspaceGrid.from_box(tuple(cfg["box_min"]), tuple(cfg["box_max"]), float(cfg["voxel_size_m"]))
    dlv = build_dlv(lfs, grid, dlv_config)
    volume = LikelihoodVolume(dlv.volume, grid.T_world_grid, grid.voxel_size_m, grid.frame_id)
    times["dlv"] = time.perf_counter() - t0
    _save_npz(
        out_dir / f"volume_{k:05d}.npz",
        data=volume.data,
        T_world_grid=volume.T_world_grid,
        voxel_size_m=np.float64(volume.voxel_size_m),
    )
    t0 = time.perf_counter()
    extractor = FeatureExtractor(volume, FeatureConfig.from_dict(cfg["features"]), device=device, chunk=128)
    samples = 0
    for shard in scene_shards(data_dir, k):
        with np.load(shard) as z:
            arrays = {name: z[name] for name in z.files}
        arrays["features"] = extractor.extract(arrays["poses"]).cpu().numpy()
        samples += len(arrays["labels"])
        _save_npz(out_dir / shard.name, **arrays)
    times["features"] = time.perf_counter() - t0
    say(
        f"scene {k} (seed {seed}): render {times['render']:.0f} s, DLV {times['dlv']:.0f} s (max "
        f"{volume.data.max():.3f}), {samples} samples re-featurised in {times['features']:.0f} s"
    )
    return {"samples": samples, "seconds": times}


def rebuild_dataset(
    data_dir: str | Path,
    out_dir: str | Path,
    dlv_config: DLVConfig,
    *,
    device: str = "cpu",
    progress: Callable[[str], None] | None = None,
    viewpoints: str | None = None,
) -> dict:
    """Rebuild every scene of ``data_dir`` into ``out_dir`` (scenes whose volume exists there are skipped).

    ``viewpoints`` (:data:`.viewpoints.VIEWPOINT_SETS`): render from these instead of the data set's own (None).
    """
    data_dir, out = Path(data_dir), Path(out_dir)
    if data_dir.resolve() == out.resolve():
        raise GraspDataError("write the rebuilt data set to another folder")
    if viewpoints is not None and viewpoints not in VIEWPOINT_SETS:
        raise GraspDataError(f"viewpoints must be one of {VIEWPOINT_SETS}, got {viewpoints!r}")
    manifest = json.loads((data_dir / "manifest.json").read_text())
    if viewpoints is not None:
        manifest["config"]["viewpoints"] = viewpoints
    # what a classifier trained on it records (dataset.dlv_build_options, scripts/train_grasp_classifier.py)
    manifest["config"]["dlv"] = {name: getattr(dlv_config, name) for name in DLV_MANIFEST_OPTIONS}
    manifest["rebuilt_from"] = str(data_dir)
    say = progress or (lambda _m: None)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    scenes = sorted(int(k) for k in manifest["scenes"])
    for i, k in enumerate(scenes):
        if (out / f"volume_{k:05d}.npz").exists() and all((out / s.name).exists() for s in scene_shards(data_dir, k)):
            say(f"scene {k}: already rebuilt, skipped")
            continue
        info = rebuild_scene(data_dir, out, k, dlv_config, device=device, progress=say, viewpoints=viewpoints)
        manifest["scenes"][str(k)]["rebuild_seconds"] = info["seconds"]
        atomic_write(out / "manifest.json", json.dumps(manifest, indent=2).encode())
        eta = (time.perf_counter() - start) / (i + 1) * (len(scenes) - i - 1)
        say(f"scene {i + 1}/{len(scenes)} rebuilt; about {eta:.0f} s left")
    atomic_write(out / "manifest.json", json.dumps(manifest, indent=2).encode())
    return manifest


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m glassloc_sim.grasp_data.rebuild", description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True, help="existing data set (manifest.json + shards)")
    p.add_argument("--out", required=True, help="new folder")
    p.add_argument("--normalisation", default="ray_distribution", help="DLVConfig.normalisation")
    p.add_argument("--ray-range", default="viewpoint", help="DLVConfig.ray_range")
    p.add_argument("--cost-window-px", type=int, default=1, help="DLVConfig.cost_window_px")
    p.add_argument("--fusion", default="sum", help="DLVConfig.fusion (sum | mean | nofit: the cue)")
    p.add_argument("--viewpoints", default=None, help="render from: default | ring (default: the data set's own)")
    p.add_argument("--device", default="cpu")
    a = p.parse_args(argv)
    try:
        num_depths = int(json.loads((Path(a.data) / "manifest.json").read_text())["config"]["num_depths"])
        cfg = DLVConfig(
            num_depths=num_depths,
            normalisation=a.normalisation,
            ray_range=a.ray_range,
            cost_window_px=a.cost_window_px,
            fusion=a.fusion,
            device=a.device,
        )
        cfg.validate()
        rebuild_dataset(
            a.data, a.out, cfg, device=a.device, progress=lambda m: print(m, flush=True), viewpoints=a.viewpoints
        )
    except (GraspDataError, ValueError, OSError, KeyError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
