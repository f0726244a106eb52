"""Typed errors of the grasp core: bad input is an exception, an expected failure is a result status."""


class GraspInputError(ValueError):
    """An invalid volume, pose array, configuration or checkpoint was passed to the grasp core."""


class CheckpointError(GraspInputError):
    """A classifier checkpoint is missing, unreadable or does not match the feature parameters."""
