"""The ROS-free pick sequence (glassloc_ros.pick) with small real stage operations: no ROS, no threads needed."""

from __future__ import annotations

import itertools
import threading
from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest

from glassloc_ros.pick import Feedback, Outcome, PickError, PickGoalError, Stage, run_pick, validate_goal


class FakeCell:
    """A tiny world: the arm moves between named viewpoints, a capture records where the arm is, the volume is
    the mean of the captured arrays, detection ranks fixed grasps and execution accepts some of them.

    ``fail`` maps an operation name to the message it fails with; ``refuse`` lists grasp ids refused in planning;
    ``crash`` lists grasp ids whose execution fails after moving; ``cancel_in`` names the operation that sets the
    pick's cancel event while it runs (as a task planner's cancel request arriving then would)."""

    def __init__(self, *, fail: dict[str, str] | None = None, refuse=(), crash=(), cancel_in: str = "",
                 grasps: Sequence[int] = (7, 3, 5)) -> None:  # fmt: skip
        self.fail = fail or {}
        self.refuse, self.crash, self.cancel_in = set(refuse), set(crash), cancel_in
        self.grasps = list(grasps)
        self.at = "home"
        self.calls: list[tuple[str, Any]] = []
        self.cancel_seen: list[bool] = []
        self.rng = np.random.default_rng(1234)

    def _enter(self, op: str, arg: Any, cancel: threading.Event) -> str | None:
        self.calls.append((op, arg))
        if self.cancel_in == op:
            cancel.set()
            self.cancel_seen.append(cancel.is_set())  # the operation sees the event (it would stop its motion)
            return "stopped"
        return self.fail.get(op)

    def move_to_viewpoint(self, name: str, cancel: threading.Event) -> Outcome:
        if (why := self._enter("move", name, cancel)) is not None:
            return Outcome(False, why)
        self.at = name
        return Outcome(True, f"reached {name}")

    def capture(self, label: str, cancel: threading.Event) -> Outcome:
        if (why := self._enter("capture", label, cancel)) is not None:
            return Outcome(False, why)
        assert label == self.at  # captured where the arm is
        return Outcome(True, "captured", value=(label, self.rng.random((2, 2))))

    def build_volume(self, captures: Sequence[Any], cancel: threading.Event) -> Outcome:
        if (why := self._enter("build", [c[0] for c in captures], cancel)) is not None:
            return Outcome(False, why)
        return Outcome(True, "built", value=np.mean([c[1] for c in captures], axis=0))

    def detect(self, max_grasps: int, cancel: threading.Event) -> Outcome:
        if (why := self._enter("detect", max_grasps, cancel)) is not None:
            return Outcome(False, why)
        return Outcome(True, f"{len(self.grasps)} grasps", value=self.grasps[:max_grasps])

    def execute(self, grasp: int, cancel: threading.Event) -> Outcome:
        if (why := self._enter("execute", grasp, cancel)) is not None:
            return Outcome(False, why)
        if grasp in self.refuse:
            return Outcome(False, f"grasp {grasp} unreachable", rejected=True)
        if grasp in self.crash:
            return Outcome(False, "gripper closed on nothing")
        return Outcome(True, f"placed with grasp {grasp}")


def run(cell: FakeCell, viewpoints=("left", "right"), **kw):
    lines: list[Feedback] = []
    cancel = threading.Event()
    res = run_pick(cell, viewpoints, cancel=cancel, feedback=lines.append, **kw)
    return res, lines


def check_progress(lines: list[Feedback]) -> None:
    p = [f.progress for f in lines]
    assert all(0.0 <= x <= 1.0 for x in p)
    assert all(b >= a for a, b in itertools.pairwise(p)), p  # never decreases


def test_success_visits_viewpoints_in_order_and_builds_from_these_captures():
    cell = FakeCell()
    res, lines = run(cell, max_attempts=2)
    assert res.success and res.error is PickError.NONE, res.message
    assert res.grasp == 7 and res.attempts == 1 and "grasp 1 of 2" in res.message
    assert cell.calls == [
        ("move", "left"), ("capture", "left"), ("move", "right"), ("capture", "right"),
        ("build", ["left", "right"]), ("detect", 2), ("execute", 7),
    ]  # fmt: skip
    np.testing.assert_allclose(res.volume, np.mean([c[1] for c in res.captures], axis=0))
    stages = [f.stage for f in lines if f.detail.endswith("started")]
    assert stages == [Stage.MOVING_TO_VIEWPOINT, Stage.CAPTURING] * 2 + [
        Stage.BUILDING_VOLUME, Stage.DETECTING, Stage.EXECUTING,
    ]  # fmt: skip
    check_progress(lines)
    assert lines[0].progress == 0.0 and lines[-1].progress == 1.0
    assert lines[1].detail == "left: ok: reached left"


@pytest.mark.parametrize(
    ("op", "code", "words"),
    [
        ("move", PickError.CAPTURE_FAILED, "moving to viewpoint 'left' failed: boom"),
        ("capture", PickError.CAPTURE_FAILED, "capture at 'left' failed: boom"),
        ("build", PickError.VOLUME_FAILED, "building the volume failed: boom"),
        ("detect", PickError.NO_GRASP, "grasp detection failed: boom"),
        ("execute", PickError.EXECUTION_FAILED, "executing grasp 1 failed after the arm moved: boom"),
    ],
)
def test_each_failure_has_its_code_and_stops(op, code, words):
    cell = FakeCell(fail={op: "boom"})
    res, lines = run(cell, max_attempts=3)
    assert not res.success and res.error is code
    assert res.message == words
    assert cell.calls[-1][0] == op  # nothing ran after the failing stage
    assert lines[-1].detail.endswith("failed: boom")
    check_progress(lines)
    assert lines[-1].progress < 1.0


def test_no_grasp_when_the_detector_finds_none():
    res, _ = run(FakeCell(grasps=()))
    assert res.error is PickError.NO_GRASP and "no grasp" in res.message


def test_planning_rejections_move_on_to_the_next_grasp():
    cell = FakeCell(refuse={7, 3})
    res, lines = run(cell, max_attempts=3)
    assert res.success and res.grasp == 5 and res.attempts == 3, res.message
    assert [a for op, a in cell.calls if op == "execute"] == [7, 3, 5]
    assert [f.detail for f in lines if f.stage is Stage.EXECUTING][:2] == [
        "grasp 1/3: started", "grasp 1/3: failed: grasp 7 unreachable",
    ]  # fmt: skip
    check_progress(lines)


def test_all_grasps_refused_is_execution_failed_naming_each():
    cell = FakeCell(refuse={7, 3, 5})
    res, _ = run(cell, max_attempts=2)
    assert res.error is PickError.EXECUTION_FAILED and res.attempts == 2
    assert "refused all 2" in res.message and "#1: grasp 7 unreachable" in res.message and "#2: grasp 3" in res.message
    assert [a for op, a in cell.calls if op == "execute"] == [7, 3]  # max_attempts bounds the tries


def test_failure_after_the_arm_moved_stops_retrying():
    cell = FakeCell(refuse={7}, crash={3})
    res, _ = run(cell, max_attempts=3)
    assert res.error is PickError.EXECUTION_FAILED and res.attempts == 2
    assert [a for op, a in cell.calls if op == "execute"] == [7, 3]  # grasp 5 never tried
    assert res.grasp == 3 and res.executed and res.refused == 1  # a trial: the arm moved with grasp 3


def test_fewer_grasps_than_attempts():
    cell = FakeCell(refuse={7}, grasps=(7,))
    res, _ = run(cell, max_attempts=5)
    assert res.error is PickError.EXECUTION_FAILED and res.attempts == 1 and "refused all 1" in res.message


@pytest.mark.parametrize("op", ["move", "capture", "build", "detect", "execute"])
def test_cancel_during_each_stage(op):
    cell = FakeCell(cancel_in=op)
    res, lines = run(cell)
    assert res.error is PickError.CANCELED and res.message.startswith("canceled while"), res.message
    assert cell.cancel_seen == [True]  # the running operation got the event (to stop its motion / its wait)
    assert cell.calls[-1][0] == op  # nothing started after the cancel
    assert "canceled" in lines[-1].detail
    check_progress(lines)


def test_cancel_before_the_first_stage_runs_nothing():
    cell = FakeCell()
    cancel = threading.Event()
    cancel.set()
    res = run_pick(cell, ["left"], cancel=cancel)
    assert res.error is PickError.CANCELED and cell.calls == []


def test_cancel_wins_over_a_stage_success():
    """A cancel that arrives while a stage finishes successfully still ends the pick CANCELED."""

    class LateCancel(FakeCell):
        def capture(self, label, cancel):
            out = super().capture(label, cancel)
            cancel.set()
            return out

    cell = LateCancel()
    res, _ = run(cell)
    assert res.error is PickError.CANCELED and cell.calls[-1] == ("capture", "left")


def test_validate_goal():
    known, default = ["left", "right", "centre"], ["left", "right"]
    assert validate_goal([], known, default, 0) == (["left", "right"], 1)
    assert validate_goal(["centre"], known, default, 3) == (["centre"], 3)
    with pytest.raises(PickGoalError, match=r"unknown viewpoint\(s\) 'nowhere'; known: left, right, centre") as e:
        validate_goal(["left", "nowhere"], known, default, 1)
    assert e.value.code is PickError.CAPTURE_FAILED
    with pytest.raises(PickGoalError, match="no viewpoints"):
        validate_goal([], known, [], 1)
    with pytest.raises(PickGoalError, match="max_attempts") as e:
        validate_goal(["left"], known, default, -1)
    assert e.value.code is PickError.EXECUTION_FAILED
    with pytest.raises(PickGoalError, match="strings"):
        validate_goal([1], known, default, 1)


def test_each_viewpoint_once_and_long_lists_are_cut_in_the_message():
    """A viewpoint named twice is refused (a long list of one name would never end); a message lists at most 5
    names, each at most 40 characters."""
    known, default = ["left", "right", "centre"], ["left", "right"]
    for names in (["left", "left"], ["right", "left", "right"], ["left"] * 10000):
        with pytest.raises(PickGoalError, match="named more than once") as e:
            validate_goal(names, known, default, 1)
        assert len(str(e.value)) < 200
    with pytest.raises(PickGoalError, match=r"'vp0', 'vp1', 'vp2', 'vp3', 'vp4', \.\.\. \(5000 in all\)") as e:
        validate_goal([f"vp{i}" for i in range(5000)], known, default, 1)
    with pytest.raises(PickGoalError, match="unknown viewpoint") as e:
        validate_goal(["x" * 100000], known, default, 1)
    assert len(str(e.value)) < 200


def test_bad_arguments_raise_before_anything_runs():
    cell = FakeCell()
    with pytest.raises(PickGoalError, match="no viewpoints"):
        run_pick(cell, [])
    with pytest.raises(PickGoalError, match="max_attempts"):
        run_pick(cell, ["left"], max_attempts=0)
    assert cell.calls == []

    class Wrong(FakeCell):
        def move_to_viewpoint(self, name, cancel):
            return True  # not an Outcome: a bug in the caller's operations

    with pytest.raises(TypeError, match="expected Outcome"):
        run_pick(Wrong(), ["left"])


def test_codes_match_the_action_definition():
    """The enum values are the Pick.action constants (read from the .action file, no ROS import)."""
    from pathlib import Path

    action = Path(__file__).resolve().parents[2] / "glassloc_msgs" / "action" / "Pick.action"
    consts = {}
    for line in action.read_text().splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[0] == "uint16" and "=" in parts[1]:
            k, v = parts[1].split("=")
            consts[k] = int(v)
    assert consts == {e.name: e.value for e in PickError}
    text = action.read_text()
    assert all(s.value in text for s in Stage)


def test_error_codes_mirror_the_action_interface():
    """PickError is the ROS-free copy of Pick.Result's constants: the same names and values."""
    from glassloc_msgs.action import Pick

    for e in PickError:
        assert getattr(Pick.Result, e.name) == e.value


class TimedCell(FakeCell):
    """Captures report the driver's stage seconds; the build and the detection take measurable time."""

    def capture(self, label: str, cancel: threading.Event) -> Outcome:
        out = super().capture(label, cancel)
        out.timings = {"camera_s": 2.0, "download_s": 0.25, "decode_s": 0.5}
        return out

    def build_volume(self, captures, cancel):
        import time

        time.sleep(0.05)
        return super().build_volume(captures, cancel)


def test_perception_times_add_up_and_reach_the_feedback():
    res, lines = run(TimedCell(refuse={7}), max_attempts=3)
    t = res.times
    assert t.capture_s == pytest.approx(2 * 0.75) and t.camera_s == pytest.approx(2 * 2.0)  # camera time kept apart
    assert t.volume_s >= 0.05 and t.detect_s >= 0.0
    assert t.perception_s == pytest.approx(t.capture_s + t.volume_s + t.detect_s)
    assert res.executed and res.refused == 1 and res.grasp == 3
    seen = [f.perception_s for f in lines]
    assert seen == sorted(seen) and seen[-1] == pytest.approx(t.perception_s)  # never decreases, ends at the total


def test_refusals_only_are_no_trial():
    res, _ = run(FakeCell(refuse={7, 3, 5}), max_attempts=3)
    assert res.error is PickError.EXECUTION_FAILED and not res.executed and res.refused == 3 and res.grasp is None


def test_an_execute_grasp_answer_refused_in_planning_lets_the_pick_try_the_next_grasp():
    """The executor's answer says whether the arm moved: a plan refused over a limit (LIMITS, nothing moved,
    duration_s 0) is a refusal like UNREACHABLE or COLLISION; LIMITS, TIMEOUT or GRIPPER_EMPTY after the arm
    moved end the pick (another grasp from the new state would be blind)."""
    from glassloc_msgs.srv import ExecuteGrasp
    from glassloc_ros.nodes.arm_pick import refused_before_moving

    E = ExecuteGrasp.Response
    assert refused_before_moving(E(success=False, error_code=E.LIMITS, duration_s=0.0))
    assert refused_before_moving(E(success=False, error_code=E.COLLISION, duration_s=0.0))
    assert refused_before_moving(E(success=False, error_code=E.UNREACHABLE))
    assert refused_before_moving(E(success=False, error_code=E.INVALID_REQUEST))
    assert not refused_before_moving(E(success=False, error_code=E.LIMITS, duration_s=2.5))
    assert not refused_before_moving(E(success=False, error_code=E.GRIPPER_EMPTY, duration_s=4.0))
    assert not refused_before_moving(E(success=False, error_code=E.TIMEOUT, duration_s=0.0))
    assert not refused_before_moving(E(success=True, error_code=E.NONE, duration_s=9.0))
