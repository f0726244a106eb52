"""Hard-negative mining: run the particle search with a trained classifier on a data set's saved DLVs, label what
it finds against the ground truth, and add those samples as extra shards (``shard_mined_<k>.npz``).

A classifier trained only on sampled candidates gives false positives away from objects, and the search, which
maximises the score, converges on exactly those (docs/grasp.md). Adding the search's own final particles and
best grasps with their true labels is the usual remedy (as in bootstrapped detectors). ``trajectory`` > 0 also
keeps that many poses of every iteration's particles (the whole search path, not only where it ended), and
``tag`` names the shards of one mining round (``shard_mined_<tag>_<k>.npz``) so that rounds add up. Needs a data
set written with ``keep_volumes``.

    python -m glassloc_sim.grasp_data.mining --data DIR --model MODEL.pt --scenes 0 12 --iterations 30
    python -m glassloc_sim.grasp_data.mining --data DIR --model MODEL.pt --scenes 0 12 --trajectory 10 --tag r1
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from glassloc_ros.fileio import atomic_write
from glassloc_ros.grasp import FeatureExtractor, GraspClassifier, LikelihoodVolume, SearchConfig, Workspace
from glassloc_ros.grasp.detector import DetectorConfig, initial_candidates
from glassloc_ros.grasp.labels import GraspLabel, LabelConfig, label_grasps
from glassloc_ros.grasp.search import particle_search
from glassloc_sim.grasp_data.dataset import GraspDataError, scene_surface

SOURCE_SEARCH = 3


def _search_and_label(
    data_dir: Path,
    k: int,
    classifier: GraspClassifier,
    *,
    iterations: int,
    particles: int,
    trajectory: int = 0,
    search_seed: int = 10_000,
    max_approach_elevation_rad: float | None = None,
) -> tuple[np.ndarray, np.ndarray, int, FeatureExtractor, int, float]:
    """Particle search on scene ``k``'s saved DLV (mixed sampler, table check), then ground-truth labels of
    ``trajectory`` poses drawn from each scored iteration (none when 0), the final particles and last the ranked
    best grasps: (poses, label codes, number of best grasps, extractor, scene seed, seconds). The search's rng is
    ``search_seed + scene seed``."""
    from glassloc_sim.render import scene_glass_meshes
    from glassloc_sim.scenes import random_clutter

    manifest = json.loads((data_dir / "manifest.json").read_text())
    cfg = manifest["config"]
    entry = manifest["scenes"].get(str(k))
    vol_path = data_dir / f"volume_{k:05d}.npz"
    if entry is None or not vol_path.exists():
        raise GraspDataError(f"scene {k} has no shard or no saved volume in {data_dir} (generate with keep_volumes)")
    if classifier.feature_config.to_dict() != cfg["features"]:
        raise GraspDataError("the classifier's features differ from the data set's")
    data_dir = Path(data_dir)
    with np.load(vol_path) as v:
        volume = LikelihoodVolume(v["data"], v["T_world_grid"], float(v["voxel_size_m"]))
    seed = int(entry["seed"])
    ws = Workspace(
        tuple(cfg["box_min"]),
        tuple(cfg["box_max"]),
        float(cfg["table_height_m"]),
        max_approach_elevation_rad=max_approach_elevation_rad,
    )
    det_cfg = DetectorConfig(search=SearchConfig(particles=particles, iterations=iterations, min_score=0.0))
    rng = np.random.default_rng(search_seed + seed)
    extractor = FeatureExtractor(volume, classifier.feature_config, chunk=128)
    path: list[np.ndarray] = []  # the poses of every scoring (the particles the search actually visited)

    def scorer(T: np.ndarray) -> np.ndarray:
        path.append(T)
        return classifier.scores(extractor.extract(T))

    t0 = time.perf_counter()
    res = particle_search(scorer, initial_candidates(volume, det_cfg, ws, rng), ws, config=det_cfg.search, rng=rng)
    parts = [res.final_particles, res.poses]
    if trajectory > 0:
        pick = np.random.default_rng(seed)  # its own stream: the search above is unchanged by ``trajectory``
        parts.insert(0, np.concatenate([p[pick.choice(len(p), min(trajectory, len(p)), replace=False)] for p in path]))
    T = np.concatenate(parts)
    points, normals = scene_surface(
        scene_glass_meshes(random_clutter(seed)), spacing_m=float(cfg["surface_spacing_m"]), seed=seed
    )
    codes, _ = label_grasps(T, points, normals, config=LabelConfig(table_height_m=float(cfg["table_height_m"])))
    return T, codes, len(res.poses), extractor, seed, time.perf_counter() - t0


def evaluate_search(
    data_dir: Path,
    k: int,
    classifier: GraspClassifier,
    *,
    iterations: int = 100,
    max_approach_elevation_rad: float | None = None,
    search_seed: int = 10_000,
) -> dict:
    """Ground-truth labels of the ranked grasps a full search returns on scene ``k`` (nothing is written)."""
    T, codes, n_best, _, seed, seconds = _search_and_label(
        Path(data_dir),
        k,
        classifier,
        iterations=iterations,
        particles=100,
        max_approach_elevation_rad=max_approach_elevation_rad,
        search_seed=search_seed,
    )
    best = codes[len(T) - n_best :]
    return {
        "scene_seed": seed,
        "grasps": n_best,
        "successes": int(np.sum(best == GraspLabel.SUCCESS)),
        "labels": [GraspLabel(int(c)).name for c in best],
        "final_particle_success_rate": float(np.mean(codes[: len(T) - n_best] == GraspLabel.SUCCESS)),
        "seconds": seconds,
    }


def mine_scene(
    data_dir: Path,
    k: int,
    classifier: GraspClassifier,
    *,
    iterations: int,
    particles: int = 100,
    trajectory: int = 0,
    tag: str = "",
    search_seed: int = 10_000,
    max_approach_elevation_rad: float | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Search scene ``k``'s saved DLV, label (trajectory samples +) final particles + best grasps, write
    ``shard_mined_<k>.npz`` (``shard_mined_<tag>_<k>.npz`` with a tag)."""
    if tag and not tag.isidentifier():
        raise GraspDataError(f"tag must be letters, digits and underscores, got {tag!r}")
    T, codes, n_best, extractor, seed, seconds = _search_and_label(
        Path(data_dir),
        k,
        classifier,
        iterations=iterations,
        particles=particles,
        trajectory=trajectory,
        search_seed=search_seed,
        max_approach_elevation_rad=max_approach_elevation_rad,
    )
    y = (codes == GraspLabel.SUCCESS).astype(np.int64)
    feats = extractor.extract(T).cpu().numpy()
    buf = io.BytesIO()
    np.savez(
        buf,
        features=feats,
        labels=y,
        label_codes=codes,
        poses=T,
        source=np.full(len(T), SOURCE_SEARCH),
        scene_seed=np.int64(seed),
    )
    name = f"shard_mined_{tag}_{k:05d}.npz" if tag else f"shard_mined_{k:05d}.npz"
    atomic_write(Path(data_dir) / name, buf.getvalue())
    out = {"samples": len(y), "positives": int(y.sum()), "best_grasps": n_best, "seconds": seconds}
    if progress:
        progress(f"scene {k}: mined {len(y)} samples ({int(y.sum())} positive) in {out['seconds']:.0f} s")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m glassloc_sim.grasp_data.mining", description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True)
    p.add_argument("--model", required=True, help="classifier checkpoint (.pt + .json)")
    p.add_argument("--scenes", type=int, nargs=2, required=True, metavar=("FIRST", "LAST"), help="inclusive range")
    p.add_argument("--iterations", type=int, default=30)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--trajectory", type=int, default=0, help="poses kept from every iteration (mining only)")
    p.add_argument("--tag", default="", help="mining round name: shard_mined_<tag>_<k>.npz")
    p.add_argument("--search-seed", type=int, default=10_000, help="search rng = this + scene seed")
    p.add_argument(
        "--max-approach-elevation", type=float, default=None, help="radians from horizontal (default: any approach)"
    )
    p.add_argument("--evaluate", action="store_true", help="only report ground-truth labels of the best grasps")
    a = p.parse_args(argv)
    if a.threads > 0:
        torch.set_num_threads(a.threads)
    try:
        clf = GraspClassifier.load(a.model)
        results = {}
        for k in range(a.scenes[0], a.scenes[1] + 1):
            if a.evaluate:
                results[k] = evaluate_search(
                    Path(a.data),
                    k,
                    clf,
                    iterations=a.iterations,
                    max_approach_elevation_rad=a.max_approach_elevation,
                    search_seed=a.search_seed,
                )
                print(f"scene {k}: {json.dumps(results[k])}", flush=True)
            else:
                mine_scene(
                    Path(a.data),
                    k,
                    clf,
                    iterations=a.iterations,
                    trajectory=a.trajectory,
                    tag=a.tag,
                    search_seed=a.search_seed,
                    max_approach_elevation_rad=a.max_approach_elevation,
                    progress=lambda m: print(m, flush=True),
                )
        if a.evaluate:
            n = sum(r["grasps"] for r in results.values())
            ok = sum(r["successes"] for r in results.values())
            print(f"{ok}/{n} returned grasps are geometric successes over {len(results)} scenes")
    except (GraspDataError, ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
