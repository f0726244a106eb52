"""Grasp detection on one volume: GlassLoc Algorithm 1 steps 2-6 (sample candidates, score with the LeNet,
particle search; ``method`` "lenet", the paper's), or side grasps of the glass columns found in a glass-cue
volume (``method`` "columns", :mod:`glassloc_ros.grasp.columns`; no model)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from enum import Enum

import numpy as np
import torch

from glassloc_ros.grasp.classifier import GraspClassifier
from glassloc_ros.grasp.columns import (
    ColumnConfig,
    ColumnGraspConfig,
    GlassColumn,
    column_grasps,
    find_columns,
    inside_margin,
)
from glassloc_ros.grasp.errors import GraspInputError
from glassloc_ros.grasp.features import BACKENDS, FeatureExtractor
from glassloc_ros.grasp.gripper import GripperGeometry
from glassloc_ros.grasp.sampling import Workspace, sample_seeded, sample_uniform
from glassloc_ros.grasp.search import SearchConfig, SearchStatus, particle_search
from glassloc_ros.grasp.volume import LikelihoodVolume

SAMPLERS = ("uniform", "seeded", "mixed")
METHODS = ("lenet", "columns")


@dataclass(frozen=True)
class DetectorConfig:
    """Everything but the model. ``workspace_min/max`` None = the volume's bounds; ``table_height_m`` None = no
    table check; ``max_approach_elevation_rad`` None = any approach direction; ``approach_origin_xy`` (world xy of
    the robot base, metres) with ``max_approach_azimuth_rad``: only grasps pointing away from the robot (both None
    = off; see ``Workspace``); ``approach_clearance_m`` (0 = off): the gripper must also clear the table that far
    back along the approach (the executor's pre-grasp). ``sampler``: uniform (paper), seeded (GPG-like) or mixed
    (half each). ``feature_backend``: ``FeatureExtractor``'s (``features.BACKENDS``; "auto" = the fused numba
    kernel on CPU, grid_sample on other devices). ``method``: "lenet" (the paper's search, needs a classifier) or
    "columns" (``columns`` finds the objects, ``column_grasps`` shapes their grasps; needs ``approach_origin_xy``
    and the table). ``column_edge_margin_m`` (columns; 0 = off): a column whose centre lies nearer than this to a
    side of the workspace (xy) gets no grasps; it stays among the perceived objects (an obstacle)."""

    method: str = "lenet"
    columns: ColumnConfig = field(default_factory=ColumnConfig)
    column_grasps: ColumnGraspConfig = field(default_factory=ColumnGraspConfig)
    search: SearchConfig = field(default_factory=SearchConfig)
    gripper: GripperGeometry = field(default_factory=GripperGeometry)
    workspace_min: tuple[float, float, float] | None = None
    workspace_max: tuple[float, float, float] | None = None
    table_height_m: float | None = None
    max_approach_elevation_rad: float | None = None
    approach_origin_xy: tuple[float, float] | None = None
    max_approach_azimuth_rad: float | None = None
    approach_clearance_m: float = 0.0
    column_edge_margin_m: float = 0.0
    sampler: str = "mixed"
    seed: int = 1234
    chunk: int = 16
    feature_backend: str = "auto"

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise GraspInputError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.method == "columns" and (self.approach_origin_xy is None or self.table_height_m is None):
            raise GraspInputError("the columns method needs approach_origin_xy (the robot's base) and table_height_m")
        if not (np.isfinite(self.column_edge_margin_m) and self.column_edge_margin_m >= 0.0):
            raise GraspInputError(f"column_edge_margin_m must be >= 0, got {self.column_edge_margin_m}")
        if self.sampler not in SAMPLERS:
            raise GraspInputError(f"sampler must be one of {SAMPLERS}, got {self.sampler!r}")
        if self.feature_backend not in BACKENDS:
            raise GraspInputError(f"feature_backend must be one of {BACKENDS}, got {self.feature_backend!r}")
        if (self.workspace_min is None) != (self.workspace_max is None):
            raise GraspInputError("give both workspace_min and workspace_max, or neither")
        # The approach bounds are checked now (by Workspace, on a placeholder box), not at the first search.
        Workspace(
            (0.0, 0.0, 0.0),
            (1.0, 1.0, 1.0),
            max_approach_elevation_rad=self.max_approach_elevation_rad,
            approach_origin_xy=self.approach_origin_xy,
            max_approach_azimuth_rad=self.max_approach_azimuth_rad,
            approach_clearance_m=self.approach_clearance_m,
        )

    def workspace(self, volume: LikelihoodVolume) -> Workspace:
        """The search's ``Workspace`` for ``volume`` (its bounds unless ``workspace_min/max`` are given)."""
        approach = {
            "max_approach_elevation_rad": self.max_approach_elevation_rad,
            "approach_origin_xy": self.approach_origin_xy,
            "max_approach_azimuth_rad": self.max_approach_azimuth_rad,
            "approach_clearance_m": self.approach_clearance_m,
        }
        if self.workspace_min is None:
            return Workspace.around(volume, table_height_m=self.table_height_m, **approach)
        return Workspace(
            self.workspace_min,  # type: ignore[arg-type]
            self.workspace_max,  # type: ignore[arg-type]
            self.table_height_m,
            **approach,
        )


class DetectionStatus(Enum):
    OK = "ok"
    NO_CANDIDATES = "no_candidates"
    NO_GRASP = "no_grasp"


@dataclass
class Detection:
    status: DetectionStatus
    reason: str
    poses: np.ndarray  # (M, 4, 4) in the volume's frame
    scores: np.ndarray  # (M,)
    widths_m: np.ndarray  # (M,)
    seconds: float = 0.0
    evaluations: int = 0
    iterations: int = 0  # search iterations run (fewer than configured when the search converged)
    scored: int = 0  # poses the LeNet scored (evaluations less invalid and unmoved particles)
    objects: list[GlassColumn] = field(default_factory=list)  # what the columns method perceived (strongest first)


def initial_candidates(
    volume: LikelihoodVolume, config: DetectorConfig, workspace: Workspace, rng: np.random.Generator
) -> np.ndarray:
    """Algorithm 1 step 2: ``config.search.particles`` candidates from the chosen sampler."""
    n = config.search.particles
    n_seeded = {"uniform": 0, "seeded": n, "mixed": n // 2}[config.sampler]
    parts = []
    if n_seeded:
        parts.append(sample_seeded(n_seeded, volume, workspace, rng=rng, gripper=config.gripper))
    have = sum(len(p) for p in parts)
    parts.append(sample_uniform(n - have, workspace, rng=rng, gripper=config.gripper))
    return np.concatenate(parts)


class GraspDetector:
    """Holds the classifier (None for the columns method) and configuration; ``detect`` runs on one volume."""

    def __init__(self, classifier: GraspClassifier | None, config: DetectorConfig | None = None) -> None:
        self.config = config or DetectorConfig()
        if classifier is None and self.config.method == "lenet":
            raise GraspInputError("the lenet method needs a grasp classifier")
        self.classifier = classifier

    @property
    def device(self) -> torch.device:
        return self.classifier.device if self.classifier is not None else torch.device("cpu")

    def scorer(self, volume: LikelihoodVolume) -> Callable[[np.ndarray], np.ndarray]:
        """Pose -> features -> LeNet score, for one volume."""
        if self.classifier is None:
            raise GraspInputError("no grasp classifier")
        extractor = FeatureExtractor(
            volume,
            self.classifier.feature_config,
            device=self.classifier.device,
            chunk=self.config.chunk,
            backend=self.config.feature_backend,
        )
        return lambda T: self.classifier.scores(extractor.extract(T))

    def detect(
        self,
        volume: LikelihoodVolume,
        *,
        max_grasps: int | None = None,
        progress: Callable[[int, int, float], None] | None = None,
    ) -> Detection:
        start = time.monotonic()
        cfg = self.config
        if cfg.method == "columns":
            return self._detect_columns(volume, max_grasps or cfg.search.max_grasps, start)
        search = cfg.search
        if max_grasps:
            search = replace(search, max_grasps=int(max_grasps))
        rng = np.random.default_rng(cfg.seed)
        workspace = cfg.workspace(volume)
        init = initial_candidates(volume, cfg, workspace, rng)
        res = particle_search(
            self.scorer(volume), init, workspace, config=search, rng=rng, gripper=cfg.gripper, progress=progress
        )
        status = {
            SearchStatus.OK: DetectionStatus.OK,
            SearchStatus.NO_CANDIDATES: DetectionStatus.NO_CANDIDATES,
            SearchStatus.NO_GRASP: DetectionStatus.NO_GRASP,
        }[res.status]
        widths = np.full(len(res.poses), cfg.gripper.max_opening_m)
        return Detection(
            status,
            res.reason,
            res.poses,
            res.scores,
            widths,
            time.monotonic() - start,
            res.evaluations,
            res.iterations_run,
            res.scored,
        )

    def _detect_columns(self, volume: LikelihoodVolume, max_grasps: int, start: float) -> Detection:
        cfg = self.config
        columns = find_columns(volume, table_height_m=cfg.table_height_m, config=cfg.columns)  # type: ignore[arg-type]
        poses, owner, widths = column_grasps(
            columns,
            approach_origin_xy=cfg.approach_origin_xy,  # type: ignore[arg-type]
            table_height_m=cfg.table_height_m,  # type: ignore[arg-type]
            gripper_opening_m=cfg.gripper.max_opening_m,
            config=cfg.column_grasps,
        )
        workspace = cfg.workspace(volume)
        flat = np.array([columns[i].flat for i in owner], dtype=bool)
        valid = np.zeros(len(poses), dtype=bool)
        if len(poses):  # a flat column's grasp comes from above, down to the table by design: only its centre
            valid[~flat] = workspace.valid(poses[~flat], cfg.gripper)  # is checked, not the approach limits
            valid[flat] = workspace.contains(poses[flat, :3, 3])
        if cfg.column_edge_margin_m > 0 and len(poses):  # a footprint the box's side cuts is no object to grasp
            xy = [columns[i].xy for i in owner]
            valid &= inside_margin(xy, workspace.box_min, workspace.box_max, cfg.column_edge_margin_m)
        scores = np.array([columns[i].support for i in owner]) if len(owner) else np.zeros(0)
        ok = valid & (scores >= cfg.search.min_score)
        flat_keep = np.flatnonzero(ok & flat)[:max_grasps]  # after the upright ones, but always in the list
        keep = np.concatenate([np.flatnonzero(ok & ~flat)[: max_grasps - len(flat_keep)], flat_keep])
        seconds = time.monotonic() - start
        if not columns:
            return Detection(
                DetectionStatus.NO_CANDIDATES, "no glass column in the volume", np.zeros((0, 4, 4)), np.zeros(0),
                np.zeros(0), seconds, objects=columns,
            )  # fmt: skip
        if len(keep) == 0:
            why = f"{len(columns)} glass column(s), none of their {len(poses)} grasps inside the workspace limits"
            return Detection(
                DetectionStatus.NO_GRASP, why, np.zeros((0, 4, 4)), np.zeros(0), np.zeros(0), seconds, objects=columns
            )
        used = len(set(owner[keep].tolist()))
        why = f"{len(keep)} grasp(s) on {used} of {len(columns)} glass column(s), best support {scores[keep[0]]:.3f}"
        return Detection(
            DetectionStatus.OK, why, poses[keep], scores[keep], widths[keep], seconds, len(poses), 0, 0, columns
        )
