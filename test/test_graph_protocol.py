"""Graph test: one run of the grasp-success protocol in ``gt-grasps`` mode over the simulated graph.

The oracle's ground-truth grasps on scene D, re-set with a seeded perturbation, through the executor's
``execute_grasp`` and the pybullet Fetch, scored from the simulator's state: the short cup and the toothbrush
holder must end on the tray, each in one trial. This is the execution ceiling; when it drops, execution
(planning, the bridge, the tray releases) regressed, whatever perception does. Not scene A: a wine glass held by
its stem falls over in about one release in sixteen (docs/arm.md), and the graph's physics runs against the wall
clock, so a check on it would fail by chance.
"""

from __future__ import annotations

import pytest

from glassloc_ros.arm.description import config_dir
from glassloc_sim.protocol.runner import run_scene

pytestmark = [pytest.mark.graph, pytest.mark.timeout(900)]


def test_gt_grasps_clear_scene_d(tmp_path):
    lines: list[str] = []
    rec = run_scene(config_dir() / "scenes" / "scene_d.yaml", 0, "gt-grasps", seed=0, out_dir=tmp_path / "run",
                    progress=lines.append)  # fmt: skip
    assert not rec.error, rec.error
    assert (tmp_path / "run" / "run.json").is_file() and (tmp_path / "run" / "scene.yaml").is_file()
    assert [t.success for t in rec.trials] == [True, True], (rec.trials, lines)
    assert sorted(t.object for t in rec.trials) == ["short_cup", "toothbrush_holder"]
    assert rec.placed == 2 and rec.idle_picks == 0, lines
