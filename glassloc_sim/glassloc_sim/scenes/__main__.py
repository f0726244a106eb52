"""CLI: ``python -m glassloc_sim.scenes --out DIR --seeds 500 501 ...`` writes random clutter scene specs.

Each seed gives one settled clutter scene (``random_clutter``: 2-4 of the five objects), optionally on the other
table texture and under other lighting, as a YAML spec that ``glassloc-bench protocol --scenes DIR`` and the
emulator read. Example, the protocol's unseen scenes (docs/protocol.md)::

    python -m glassloc_sim.scenes --out out/unseen --seeds 500 501 502 503 --texture noise --environment 0.9 \\
        --light-radiance 4.0 --light-position -0.3 -0.2 1.3
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from glassloc_sim.scenes.generate import random_clutter
from glassloc_sim.scenes.spec import SceneSpecError, save_scene


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m glassloc_sim.scenes", description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, type=Path, help="folder for <name>.yaml")
    p.add_argument("--seeds", required=True, type=int, nargs="+", help="one scene per seed")
    p.add_argument("--objects", type=int, default=None, help="objects per scene (default: 2-4, drawn)")
    p.add_argument("--texture", choices=("wood", "noise"), default=None, help="table texture (default: wood)")
    p.add_argument("--environment", type=float, default=None, help="environment radiance (default 0.6)")
    p.add_argument("--light-radiance", type=float, default=None, help="area light radiance (default 6.0)")
    p.add_argument("--light-position", type=float, nargs=3, default=None, help="area light centre x y z (m)")
    p.add_argument("--prefix", default="clutter", help="scene names: <prefix>_<seed>")
    a = p.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    for seed in a.seeds:
        try:
            spec = random_clutter(seed, num_objects=a.objects, name=f"{a.prefix}_{seed}")
        except SceneSpecError as err:
            print(f"error: seed {seed}: {err}", file=sys.stderr)
            return 2
        if a.texture:
            spec.table = replace(spec.table, texture=a.texture)
        light = {
            k: v
            for k, v in (
                ("environment", a.environment),
                ("area_light_radiance", a.light_radiance),
                ("area_light_position", tuple(a.light_position) if a.light_position else None),
            )
            if v is not None
        }
        if light:
            spec.lighting = replace(spec.lighting, **light)
        path = save_scene(spec, a.out / f"{spec.name}.yaml")
        print(f"{path}: {', '.join(o.name for o in spec.objects)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
