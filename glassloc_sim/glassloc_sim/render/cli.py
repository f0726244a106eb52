"""``glassloc-render``: render a scene spec from one or more viewpoints; write light fields, GT and pictures.

Example::

    glassloc-render config/scenes/scene_a.yaml --out out/scene_a --size ci
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from glassloc_ros.geometry import look_at
from glassloc_ros.lightfield import LightFieldCamera
from glassloc_sim.render.ground_truth import gt_path_for
from glassloc_sim.render.lightfield import render_lightfield
from glassloc_sim.render.mitsuba_scene import DEFAULT_INTEGRATOR, INTEGRATORS
from glassloc_sim.render.pictures import write_pictures
from glassloc_sim.scenes.spec import SceneSpecError, load_scene

SIZES = {
    # CI: 7x7 views of 128^2 (same field of view as full size), spp 8.
    "ci": (LightFieldCamera(width=128, height=128, fx=176.0, fy=176.0, cx=63.5, cy=63.5), 8),
    # Full: the Lytro-like default camera, 7x7 views of 320^2, spp 32.
    "full": (LightFieldCamera(), 32),
}


def default_viewpoints(target: np.ndarray = (0.0, 0.0, 0.03)) -> list[np.ndarray]:
    """Two capture viewpoints 0.5 m from ``target``, 45 deg down, 20 deg apart in azimuth (paper: 2 views)."""
    target = np.asarray(target, dtype=np.float64)
    out = []
    for az in (-10.0, 10.0):
        a = np.radians(az - 90.0)
        eye = 0.5 * np.array([np.cos(a) * np.cos(np.pi / 4), np.sin(a) * np.cos(np.pi / 4), np.sin(np.pi / 4)])
        out.append(look_at(target + eye, target))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="glassloc-render", description=__doc__.splitlines()[0])
    ap.add_argument("spec", type=Path, help="scene spec (.yaml/.json)")
    ap.add_argument("--out", type=Path, required=True, help="output folder")
    ap.add_argument("--size", choices=sorted(SIZES), default="ci")
    ap.add_argument("--spp", type=int, default=0, help="samples per pixel (default: 8 ci, 32 full)")
    ap.add_argument("--grid", type=int, default=0, help="sub-aperture grid (default 7)")
    ap.add_argument("--seed", type=int, default=None, help="render seed (default: the spec's seed)")
    ap.add_argument(
        "--eye-target", type=float, nargs=6, action="append", metavar=("EX", "EY", "EZ", "TX", "TY", "TZ"),
        help="a viewpoint as eye and target points (world, metres); repeatable. Default: spec viewpoints or two",
    )  # fmt: skip
    ap.add_argument("--no-glass", action="store_true", help="render with the glass objects removed")
    ap.add_argument(
        "--integrator", choices=INTEGRATORS, default=DEFAULT_INTEGRATOR,
        help="glass: shadow rays through glass, no caustics (default); path: Mitsuba's stock path tracer",
    )  # fmt: skip
    args = ap.parse_args(argv)
    try:
        spec = load_scene(args.spec)
    except SceneSpecError as err:
        print(f"glassloc-render: {err}", file=sys.stderr)
        return 2
    cam, spp = SIZES[args.size]
    if args.grid:
        cam = LightFieldCamera(**{**cam.to_dict(), "grid": args.grid})
    spp = args.spp or spp
    seed = spec.seed if args.seed is None else args.seed
    if args.eye_target:
        vps = [look_at(v[:3], v[3:]) for v in args.eye_target]
    elif spec.viewpoints:
        vps = [p.matrix() for p in spec.viewpoints]
    else:
        centre = np.mean([o.pose.position for o in spec.objects], axis=0) if spec.objects else np.zeros(3)
        vps = default_viewpoints(centre * [1, 1, 0] + [0, 0, 0.03])
    for k, T in enumerate(vps):
        t0 = time.monotonic()
        print(
            f"[{spec.name}] viewpoint {k + 1}/{len(vps)}: {cam.grid}x{cam.grid} views of "
            f"{cam.width}x{cam.height}, spp {spp}, integrator {args.integrator}"
        )
        lf, gt = render_lightfield(
            spec, cam, T, spp=spp, seed=seed + 1000 * k, include_glass=not args.no_glass,
            capture_id=f"{spec.name}_v{k}", progress=lambda m: print(f"  {m}", flush=True),
            integrator=args.integrator,
        )  # fmt: skip
        path = lf.save(args.out / f"{spec.name}_v{k}.npz")
        gt.save(gt_path_for(path))
        pics = write_pictures(lf, gt, args.out, f"{spec.name}_v{k}")
        print(f"  wrote {path}, {gt_path_for(path).name} and {len(pics)} pictures in {time.monotonic() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
