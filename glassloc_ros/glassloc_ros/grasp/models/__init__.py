"""Classifier checkpoints shipped with the package (``<name>.pt`` + ``<name>.json`` + ``<name>.report.md``)."""

from __future__ import annotations

from pathlib import Path

DEFAULT_MODEL = "grasp_lenet"


def default_model_path() -> Path | None:
    """The shipped default checkpoint (.pt), or None when the package carries none."""
    pt = Path(__file__).with_name(f"{DEFAULT_MODEL}.pt")
    return pt if pt.exists() and pt.with_suffix(".json").exists() else None
