#!/usr/bin/env python3
"""Benchmark: how often the simulated pick demo picks, over repeated runs of the whole node graph.

Each run is one ``scripts/demo`` (``scripts/demo_sim.py``: its own processes, its own loopback DDS domain, one
``pick`` goal) with the options given here; its ``summary.json`` says how the pick ended. Runs differ although
every seed is fixed: the simulated arm reaches each viewpoint at a time that varies with the CPU, so the camera
poses, the DLV and the particle search differ slightly (docs/grasp.md, "The demo tries every returned grasp").
The outcome of a run:

* ``picked``: the executor placed an object on the tray (the simulator checks it);
* ``refused_all``: every grasp tried was refused before the arm moved (IK, collision, no tray release);
* ``closed_on_air``: a grasp planned, the arm moved, the gripper closed on nothing (``GRIPPER_EMPTY``);
* ``other_failure``: any other failed pick, and ``error``: a run that did not finish (its exit code, a timeout).

Writes ``OUT/pick.json`` (the ``glassloc-bench`` form: ``benchmark``, ``machine``, ``params``, ``metrics``) and
``OUT/pick.md``, and ``OUT/pick_files/outcomes.png`` (runs by outcome) with the grasp picture of the first run
that picked. About 35 s per run on this project's 2-core VM.
``.venv/bin/python scripts/bench_pick.py [--runs 20] [--attempts 10] [--max-grasps 10] [--out docs/benchmarks]``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "glassloc_ros"), str(ROOT / "glassloc_sim")]

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from glassloc_sim.bench import machine_info, markdown_table  # noqa: E402

OUTCOMES = ("picked", "refused_all", "closed_on_air", "other_failure", "error")


def outcome_of(summary: dict | None, returncode: int) -> str:
    """One of :data:`OUTCOMES` for a run's ``summary.json`` (None: the run wrote none)."""
    if summary is None or returncode != 0 or "pick" not in summary:
        return "error"
    pick = summary["pick"]
    if pick.get("success"):
        return "picked"
    message = str(pick.get("message", ""))
    if "refused all" in message:
        return "refused_all"
    if "GRIPPER_EMPTY" in message:
        return "closed_on_air"
    return "other_failure"


def outcomes_png(path: Path, counts: dict[str, int], title: str) -> None:
    """Runs by outcome as a bar chart (OpenCV: the project ships no plotting library)."""
    width, height, left, bottom, top = 760, 360, 170, 40, 50
    img = np.full((height, width, 3), 255, np.uint8)
    cv2.putText(img, title, (10, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    most = max(1, *counts.values())
    rows = len(OUTCOMES)
    pitch = (height - top - bottom) // rows
    colours = {"picked": (60, 160, 60), "error": (60, 60, 200)}
    for i, name in enumerate(OUTCOMES):
        y = top + i * pitch
        bar = int((width - left - 60) * counts[name] / most)
        cv2.rectangle(img, (left, y + 6), (left + bar, y + pitch - 6), colours.get(name, (150, 110, 60)), -1)
        cv2.putText(img, name, (10, y + pitch // 2 + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(
            img, str(counts[name]), (left + bar + 8, y + pitch // 2 + 5),
            cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA,
        )  # fmt: skip
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--attempts", type=int, default=10, help="demo --attempts (the pick goal's max_attempts)")
    p.add_argument("--max-grasps", type=int, default=10, help="demo --max-grasps (grasps the detector returns)")
    p.add_argument("--timeout", type=float, default=600.0, help="seconds per run before it counts as an error")
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "benchmarks")
    p.add_argument("--keep", type=Path, help="keep each run's demo folder under this directory")
    a = p.parse_args(argv)
    if a.runs < 1:
        p.error("--runs must be >= 1")
    files = a.out / "pick_files"
    runs: list[dict] = []
    first_pick_png: Path | None = None
    with tempfile.TemporaryDirectory(prefix="bench_pick_") as scratch:
        base = a.keep or Path(scratch)
        for i in range(a.runs):
            out = base / f"run_{i:02d}"
            # scripts/demo: setup (a no-op when up to date) and the activated environment, then demo_sim.py
            cmd = [str(ROOT / "scripts" / "demo"), "--out", str(out),
                   "--attempts", str(a.attempts), "--max-grasps", str(a.max_grasps)]  # fmt: skip
            start = time.monotonic()
            try:
                rc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=a.timeout).returncode
            except subprocess.TimeoutExpired:
                rc = 124
            wall = time.monotonic() - start
            try:
                summary = json.loads((out / "summary.json").read_text())
            except (OSError, ValueError):
                summary = None
            outcome = outcome_of(summary, rc)
            pick = (summary or {}).get("pick", {})
            runs.append({
                "run": i, "outcome": outcome, "exit_code": rc, "wall_s": round(wall, 1),
                "attempts": int(pick.get("attempts", 0)), "message": str(pick.get("message", ""))[:300],
            })  # fmt: skip
            if outcome == "picked" and first_pick_png is None and (out / "grasps_top_down.png").is_file():
                files.mkdir(parents=True, exist_ok=True)
                first_pick_png = Path(shutil.copy(out / "grasps_top_down.png", files / "first_pick_grasps.png"))
            picked = sum(r["outcome"] == "picked" for r in runs)
            print(f"[{i + 1}/{a.runs}] {outcome} ({wall:.0f} s, {runs[-1]['attempts']} attempt(s)); "
                  f"picked {picked} of {i + 1} so far", flush=True)  # fmt: skip
    counts = {name: sum(r["outcome"] == name for r in runs) for name in OUTCOMES}
    finished = [r for r in runs if r["outcome"] != "error"]
    picks = [r for r in runs if r["outcome"] == "picked"]
    result = {
        "benchmark": "pick",
        "machine": machine_info(),
        "params": {
            "runs": a.runs,
            "attempts": a.attempts,
            "max_grasps": a.max_grasps,
            "demo": "scripts/demo_sim.py",
            "scene": "config/scenes/scene_a.yaml",
            "runs_detail": runs,
            "first_pick_picture": str(first_pick_png.relative_to(a.out)) if first_pick_png else None,
        },
        "metrics": {
            "pick_success_rate": counts["picked"] / a.runs,
            **{f"runs_{name}": counts[name] for name in OUTCOMES},
            "median_run_s": statistics.median(r["wall_s"] for r in finished) if finished else float("nan"),
            "median_attempts_to_pick": statistics.median(r["attempts"] for r in picks) if picks else float("nan"),
        },
    }
    a.out.mkdir(parents=True, exist_ok=True)
    outcomes_png(files / "outcomes.png", counts, f"{counts['picked']} of {a.runs} runs picked "
                 f"({a.max_grasps} grasps, {a.attempts} attempts)")  # fmt: skip
    (a.out / "pick.json").write_text(json.dumps(result, indent=1))
    table = markdown_table(result)
    (a.out / "pick.md").write_text(table + "\n")
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
