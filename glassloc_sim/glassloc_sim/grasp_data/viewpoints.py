"""Capture viewpoints of the training renders, in the scene frame (table top z = 0).

``default``: ``render.cli.default_viewpoints()``, two viewpoints 20 deg apart (the paper's two per pick; every data
set before the ring). ``ring``: the six ``ring_*`` viewpoints of config/viewpoints.yaml (base_link, the arm's
capture poses) placed with the base pose of config/world.yaml, the viewpoints the "no depth fits" cue is measured best
from (docs/studies/dlv_cue.md). ``wide``: the ring's two ends, ``ring_m60`` and ``ring_p60`` (120 deg apart), the
capture viewpoints before ``three``. ``three``: the two ends and ``ring_m12``, the view nearest the ring's middle: the
simulated graph's capture viewpoints (config/launch/sim_graph.yaml), the six-view cue at half the captures.
"""

from __future__ import annotations

import numpy as np

RING = ("ring_m60", "ring_m36", "ring_m12", "ring_p12", "ring_p36", "ring_p60")
WIDE = ("ring_m60", "ring_p60")
THREE = ("ring_m60", "ring_m12", "ring_p60")
#: The sets of named viewpoints; "default" is the renderer's own pair.
NAMED_SETS = {"ring": RING, "wide": WIDE, "three": THREE}
VIEWPOINT_SETS = ("default", *NAMED_SETS)


def named_viewpoints_world(names) -> dict[str, np.ndarray]:
    """T_world_cam of named viewpoints (config/viewpoints.yaml, base_link) with the base pose of config/world.yaml
    (where the simulated Fetch stands)."""
    from glassloc_ros.arm.viewpoints import load_viewpoints
    from glassloc_ros.world import load_world

    vps = load_viewpoints()
    missing = [n for n in names if n not in vps]
    if missing:
        raise KeyError(f"viewpoints {missing} not in config/viewpoints.yaml (known: {sorted(vps)})")
    T_world_base = load_world().T_world_base
    return {n: T_world_base @ vps[n] for n in names}


def training_viewpoint_names(which: str) -> tuple[str, ...]:
    """The config/viewpoints.yaml names of the viewpoint set ``which``; none for ``default`` (the renderer's own
    pair, in the scene frame, not named poses of the arm)."""
    if which not in VIEWPOINT_SETS:
        raise ValueError(f"viewpoints must be one of {VIEWPOINT_SETS}, got {which!r}")
    return NAMED_SETS.get(which, ())


def training_viewpoints(which: str) -> list[np.ndarray]:
    """T_world_cam of the viewpoint set ``which`` (one of :data:`VIEWPOINT_SETS`)."""
    from glassloc_sim.render.cli import default_viewpoints

    names = training_viewpoint_names(which)
    return list(named_viewpoints_world(names).values()) if names else default_viewpoints()
