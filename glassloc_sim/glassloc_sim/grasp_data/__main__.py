"""CLI: ``python -m glassloc_sim.grasp_data --out DIR [--scenes N] ...`` writes labelled grasp-feature shards.

Example (about 30 s per scene on 2 cores at the defaults)::

    python -m glassloc_sim.grasp_data --out /tmp/grasp_data --scenes 20
"""

from __future__ import annotations

import argparse
import sys
import time

from glassloc_ros.grasp import FeatureConfig
from glassloc_ros.lightfield import LightFieldCamera
from glassloc_sim.grasp_data.dataset import DatasetConfig, GraspDataError, generate_dataset


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m glassloc_sim.grasp_data", description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="output folder (shards, manifest.json, previews/)")
    p.add_argument("--scenes", type=int, default=4)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--width", type=int, default=128, help="sub-aperture view width = height (px)")
    p.add_argument("--grid", type=int, default=7, help="sub-apertures per side")
    p.add_argument("--spp", type=int, default=8)
    p.add_argument("--voxel", type=float, default=0.002, help="DLV voxel size (m)")
    p.add_argument("--num-depths", type=int, default=100)
    p.add_argument("--candidates", type=int, default=3000, help="grasp candidates per scene")
    p.add_argument("--surface-spacing", type=float, default=0.003, help="label surface-sample spacing (m)")
    p.add_argument("--points", type=int, nargs=3, default=[50, 30, 50], help="cuboid sampling points (x y z)")
    p.add_argument("--image-size", type=int, default=50)
    p.add_argument("--keep-volumes", action="store_true", help="also write each scene's DLV")
    p.add_argument("--no-previews", action="store_true")
    p.add_argument("--device", default="cpu", help="torch device for the DLV and the features")
    p.add_argument("--restart", action="store_true", help="ignore existing shards")
    p.add_argument(
        "--viewpoints",
        default="default",
        help="capture viewpoints: default (two, 20 deg apart) | ring (six ring_*) | wide (ring_m60, ring_p60) | "
        "three (ring_m60, ring_m12, ring_p60)",
    )
    p.add_argument("--fusion", default="sum", help="DLVConfig.fusion of the volumes: sum | mean | nofit (the cue)")
    p.add_argument("--cost-window-px", type=int, default=1, help="DLVConfig.cost_window_px of the volumes")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    try:
        config = DatasetConfig(
            scenes=a.scenes,
            first_seed=a.first_seed,
            camera=LightFieldCamera.scaled(a.width, a.grid),  # the default field of view at --width
            spp=a.spp,
            voxel_size_m=a.voxel,
            num_depths=a.num_depths,
            features=FeatureConfig(points=tuple(a.points), image_size=a.image_size),
            candidates=a.candidates,
            surface_spacing_m=a.surface_spacing,
            keep_volumes=a.keep_volumes,
            previews=not a.no_previews,
            viewpoints=a.viewpoints,
            dlv_fusion=a.fusion,
            dlv_cost_window_px=a.cost_window_px,
        )
        start = time.perf_counter()
        manifest = generate_dataset(
            a.out, config, progress=lambda m: print(m, flush=True), device=a.device, resume=not a.restart
        )
    except (GraspDataError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    n = sum(s["samples"] for s in manifest["scenes"].values())
    pos = sum(s["positives"] for s in manifest["scenes"].values())
    took = time.perf_counter() - start
    print(f"{len(manifest['scenes'])} scenes, {n} samples ({pos} positive) in {a.out} ({took:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
