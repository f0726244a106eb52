"""scripts/bench_pick.py: how a demo run's summary is classified (the runs themselves are the benchmark)."""

from __future__ import annotations

import runpy
from pathlib import Path

import pytest

BENCH = runpy.run_path(str(Path(__file__).resolve().parents[2] / "scripts" / "bench_pick.py"))


@pytest.mark.parametrize(
    ("pick", "returncode", "expected"),
    [
        ({"success": True, "message": "grasp 3 of 10 executed: placed object 'wine_cup_1'"}, 0, "picked"),
        ({"success": False, "message": "the executor refused all 10 grasp(s) before moving (#1: ...)"}, 0,
         "refused_all"),
        ({"success": False, "message": "executing grasp 7 failed after the arm moved: GRIPPER_EMPTY: close: ..."}, 0,
         "closed_on_air"),
        ({"success": False, "message": "detect_grasps: no grasp above min_score"}, 0, "other_failure"),
        ({"success": True, "message": "placed"}, 1, "error"),  # a demo that exits non-zero did not finish
    ],
)  # fmt: skip
def test_outcome_of_a_run(pick, returncode, expected):
    assert BENCH["outcome_of"]({"pick": pick}, returncode) == expected


def test_a_run_without_a_summary_is_an_error():
    assert BENCH["outcome_of"](None, 0) == "error"
    assert BENCH["outcome_of"]({"outcome": "the graph did not start"}, 0) == "error"
