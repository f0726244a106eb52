"""End to end: scripts/demo_sim.py runs the whole simulated graph as processes, sends one ``pick`` goal to the
executor, and every stage of the pick answers."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(1500)]


def test_demo_runs_every_stage(tmp_path: Path, request: pytest.FixtureRequest) -> None:
    root = request.config.rootpath
    out = tmp_path / "demo"
    proc = subprocess.run(
        [sys.executable, str(root / "scripts" / "demo_sim.py"), "--out", str(out)],
        cwd=root, env=dict(os.environ), capture_output=True, text=True, timeout=1400,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-6000:] + proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    names = [s["stage"] for s in summary["stages"]]
    assert names[:7] == [
        "move_to_viewpoint:left", "capture:left", "move_to_viewpoint:right", "capture:right",
        "build_volume", "detect_grasps", "execute_grasp",
    ]  # fmt: skip
    pick = summary["pick"]  # the action's result and feedback
    assert all(n.startswith("execute_grasp:") for n in names[7:]), names  # retries
    assert len(names) - 6 <= pick["max_attempts"], (names, pick["max_attempts"])
    assert all(s["answered"] for s in summary["stages"]), summary
    assert all(s["success"] for s in summary["stages"][:6]), summary  # only the grasp itself may fail
    assert summary["outcome"].startswith(("grasp executed", "execute_grasp failed")), summary["outcome"]
    assert summary["exit_code"] == 0
    assert pick["error"] in ("NONE", "EXECUTION_FAILED") and pick["attempts"] == len(names) - 6, pick
    progress = [f["progress"] for f in pick["feedback"]]
    assert progress == sorted(progress) and progress[0] >= 0.0 and progress[-1] <= 1.0
    starts = [f["stage"] for f in pick["feedback"] if f["detail"].endswith(": started")]
    assert starts[:7] == ["moving_to_viewpoint", "capturing"] * 2 + ["building_volume", "detecting", "executing"]
    for name in ("capture_left_centre", "capture_right_centre", "dlv_mip_xy", "dlv_mip_xz", "grasps_top_down"):
        img = cv2.imread(str(out / f"{name}.png"))
        assert img is not None and img.size > 0 and img.std() > 0, name  # a real picture, not a blank
    logs = sorted(p.name for p in (out / "logs").glob("*.log"))
    assert len(logs) == 6, logs
