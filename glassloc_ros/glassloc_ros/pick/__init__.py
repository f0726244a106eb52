"""The ``pick`` task without ROS: the stage sequence the arm executor's ``pick`` action runs (docs/arm.md)."""

from glassloc_ros.pick.sequence import (
    Feedback,
    Outcome,
    PickError,
    PickGoalError,
    PickResult,
    Stage,
    StageOps,
    run_pick,
    validate_goal,
)

__all__ = [
    "Feedback",
    "Outcome",
    "PickError",
    "PickGoalError",
    "PickResult",
    "Stage",
    "StageOps",
    "run_pick",
    "validate_goal",
]
