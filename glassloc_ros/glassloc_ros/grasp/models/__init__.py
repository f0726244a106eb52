"""Classifier checkpoints shipped with the package (``<name>.pt`` + ``<name>.json`` + ``<name>.report.md``).

- ``grasp_lenet`` (the default): the paper's chain, trained on eq. 3 DLVs from the two ``left``/``right``
  viewpoints.
- ``grasp_lenet_cue``: trained on ``fusion: nofit`` volumes ("no depth fits", 3 px cost window) from the two
  ``ring_m60``/``ring_p60`` viewpoints; the simulated graph's model (config/launch/sim_graph.yaml).
"""

from __future__ import annotations

from pathlib import Path

DEFAULT_MODEL = "grasp_lenet"


def shipped_models() -> list[str]:
    """Names of the checkpoints shipped here (each with its .pt and .json)."""
    here = Path(__file__).parent
    return sorted(p.stem for p in here.glob("*.pt") if p.with_suffix(".json").exists())


def shipped_model_path(name: str) -> Path | None:
    """The shipped checkpoint ``name`` (.pt), or None when the package carries none of that name."""
    pt = Path(__file__).with_name(f"{name}.pt")
    return pt if pt.exists() and pt.with_suffix(".json").exists() else None


def default_model_path() -> Path | None:
    """The shipped default checkpoint (.pt), or None when the package carries none."""
    return shipped_model_path(DEFAULT_MODEL)


def is_model_name(value: str) -> bool:
    """``value`` names a shipped model (no folder, no suffix) rather than giving a file path."""
    return bool(value) and "/" not in value and "\\" not in value and "." not in value


def resolve_model_path(value: str) -> Path | None:
    """The checkpoint a ``model_path`` parameter means: "" = the shipped default, a bare name = that shipped
    model (None when the package carries none of either), anything else = that file, as given."""
    if not value:
        return default_model_path()
    return shipped_model_path(value) if is_model_name(value) else Path(value)
