"""Multi-hypothesis particle search for grasps (GlassLoc IV-E, Algorithm 1 lines 3-6).

Each of K iterations scores the particles (classifier confidence), resamples them in proportion to the
normalised scores (systematic resampling) and diffuses them with zero-mean Gaussian noise: translation with
covariance ``sigma_t2 * I`` (paper: 1e-4 m^2), rotation by a random rotation vector with covariance
``sigma_r2 * I`` (paper: 0.03 rad^2) composed on the right (in the grasp frame). Particles that leave the
workspace (box, table, approach bounds: ``Workspace.valid``) score 0, so resampling drops them, and are never
returned; with the approach-azimuth constraint on, a diffusion step that would leave it is rejected (the
particle keeps its pose, and its score: it is not scored again). After the last diffusion the particles are
scored once more (the paper returns C; we need its scores to rank it), pooled with the best particles seen during
the search, and reduced by non-maximum suppression on pose distance. A parallel-jaw grasp turned by pi about its
approach axis is the same grasp, so the angular distance takes the smaller of the two.

Convergence criterion (the paper runs "until the convergence criterion" and states none): with
``converge_patience`` = p > 0 the search stops after the scoring of iteration k >= p when the mean of the best
``max_grasps`` scores seen so far has risen by no more than ``converge_eps`` since iteration k - p; those
particles are then the final set. ``iterations`` stays the cap; p = 0 runs all of them (the paper's fixed count).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from scipy.spatial.transform import Rotation

from glassloc_ros.grasp.errors import GraspInputError
from glassloc_ros.grasp.gripper import GripperGeometry, check_poses
from glassloc_ros.grasp.sampling import Workspace

Scorer = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class SearchConfig:
    """Particle-search parameters (paper defaults)."""

    particles: int = 100
    iterations: int = 100
    sigma_t2: float = 1e-4
    sigma_r2: float = 0.03
    keep_best_seen: bool = True
    nms_translation_m: float = 0.02
    nms_angle_rad: float = 0.5
    min_score: float = 0.5
    max_grasps: int = 10
    converge_patience: int = 0
    converge_eps: float = 1e-3

    def __post_init__(self) -> None:
        if self.particles < 1 or self.iterations < 0:
            raise GraspInputError(f"need particles >= 1 and iterations >= 0, got {self.particles}, {self.iterations}")
        if self.converge_patience < 0 or not (np.isfinite(self.converge_eps) and self.converge_eps >= 0):
            raise GraspInputError(
                f"need converge_patience >= 0 and a finite converge_eps >= 0, got {self.converge_patience}, "
                f"{self.converge_eps}"
            )
        if not (self.sigma_t2 >= 0 and self.sigma_r2 >= 0):
            raise GraspInputError("diffusion covariances must be >= 0")
        if self.max_grasps < 1:
            raise GraspInputError(f"max_grasps must be >= 1, got {self.max_grasps}")


class SearchStatus(Enum):
    OK = "ok"
    NO_CANDIDATES = "no_candidates"
    NO_GRASP = "no_grasp"


@dataclass
class SearchResult:
    """Ranked grasps (best first) and the search trace."""

    status: SearchStatus
    reason: str
    poses: np.ndarray  # (M, 4, 4) world frame
    scores: np.ndarray  # (M,)
    final_particles: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    final_scores: np.ndarray = field(default_factory=lambda: np.zeros(0))
    mean_score_history: list[float] = field(default_factory=list)
    max_score_history: list[float] = field(default_factory=list)
    evaluations: int = 0
    iterations_run: int = 0  # diffusion steps taken (= config.iterations unless the search converged earlier)
    converged: bool = False  # stopped by the convergence criterion
    scored: int = 0  # poses the scorer evaluated: ``evaluations`` less invalid ones and unmoved (cached) particles


def systematic_resample(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Low-variance resampling: (N,) non-negative weights -> (N,) indices (uniform if all weights are 0)."""
    w = np.asarray(weights, dtype=np.float64)
    n = len(w)
    total = w.sum()
    if not np.isfinite(total) or total <= 0:
        return rng.integers(0, n, size=n)
    cdf = np.cumsum(w / total)
    cdf[-1] = 1.0
    u = (rng.random() + np.arange(n)) / n
    return np.searchsorted(cdf, u, side="left")


def diffuse(T: np.ndarray, sigma_t2: float, sigma_r2: float, rng: np.random.Generator) -> np.ndarray:
    """Add N(0, sigma_t2 I) to translations and right-compose exp([N(0, sigma_r2 I)]) on rotations."""
    out = T.copy()
    out[:, :3, 3] += rng.normal(0.0, np.sqrt(sigma_t2), size=(len(T), 3))
    dR = Rotation.from_rotvec(rng.normal(0.0, np.sqrt(sigma_r2), size=(len(T), 3))).as_matrix()
    out[:, :3, :3] = T[:, :3, :3] @ dR
    return out


def grasp_distance(Ta: np.ndarray, Tb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translation (m) and symmetric rotation angle (rad) between (4, 4) ``Ta`` and (M, 4, 4) ``Tb``."""
    dt = np.linalg.norm(Tb[:, :3, 3] - Ta[:3, 3], axis=1)
    rel = np.einsum("ji,njk->nik", Ta[:3, :3], Tb[:, :3, :3])
    tr = np.trace(rel, axis1=1, axis2=2)
    tr_flip = rel[:, 0, 0] - rel[:, 1, 1] - rel[:, 2, 2]  # trace of rel @ Rx(pi)
    ang = np.arccos(np.clip((np.maximum(tr, tr_flip) - 1) / 2, -1.0, 1.0))
    return dt, ang


def non_maximum_suppression(
    T: np.ndarray, scores: np.ndarray, *, translation_m: float, angle_rad: float, max_keep: int
) -> np.ndarray:
    """Indices of grasps kept greedily by descending score, dropping any within both thresholds of a kept one."""
    order = np.argsort(-scores, kind="stable")
    keep: list[int] = []
    for i in order:
        if len(keep) >= max_keep:
            break
        if keep:
            dt, ang = grasp_distance(T[i], T[keep])
            if np.any((dt < translation_m) & (ang < angle_rad)):
                continue
        keep.append(int(i))
    return np.array(keep, dtype=np.int64)


def particle_search(
    scorer: Scorer,
    initial: np.ndarray,
    workspace: Workspace,
    *,
    config: SearchConfig | None = None,
    rng: np.random.Generator,
    gripper: GripperGeometry | None = None,
    progress: Callable[[int, int, float], None] | None = None,
) -> SearchResult:
    """Run the search from ``initial`` (M, 4, 4) candidate poses; deterministic given ``rng``'s seed.

    ``scorer`` maps (N, 4, 4) world grasp poses to (N,) scores in [0, 1]. If M differs from
    ``config.particles`` the initial set is resampled uniformly to that size.
    """
    config = config or SearchConfig()
    gripper = gripper or GripperGeometry()
    init = check_poses(initial) if len(np.asarray(initial)) else np.zeros((0, 4, 4))
    if len(init) == 0:
        return SearchResult(SearchStatus.NO_CANDIDATES, "no valid grasp candidates in the workspace", init, np.zeros(0))
    n = config.particles
    C = init[rng.choice(len(init), size=n, replace=len(init) < n)] if len(init) != n else init.copy()

    scored = 0

    def score(T: np.ndarray, known: np.ndarray, known_s: np.ndarray) -> np.ndarray:
        # ``known``: particles that kept their parent's pose; their parent's score is reused (the scorer is a
        # function of the pose), so only moved, valid particles reach the scorer.
        nonlocal scored
        s = np.where(known, known_s, 0.0)
        ok = workspace.valid(T, gripper) & ~known
        if np.any(ok):
            s[ok] = np.clip(np.asarray(scorer(T[ok]), dtype=np.float64), 0.0, 1.0)
            scored += int(ok.sum())
        return s

    best_T = np.zeros((0, 4, 4))
    best_s = np.zeros(0)
    mean_hist, max_hist = [], []
    evals = 0
    top_hist: list[float] = []  # mean of the best max_grasps scores seen, after each scoring
    seen_s = np.zeros(0)
    converged = False
    known, known_s = np.zeros(n, dtype=bool), np.zeros(n)
    for k in range(config.iterations + 1):
        s = score(C, known, known_s)
        evals += len(C)
        mean_hist.append(float(s.mean()))
        max_hist.append(float(s.max()))
        if config.keep_best_seen:
            pool_T = np.concatenate([best_T, C])
            pool_s = np.concatenate([best_s, s])
            top = np.argsort(-pool_s, kind="stable")[:n]
            best_T, best_s = pool_T[top], pool_s[top]
        if progress is not None:
            progress(k, config.iterations, float(s.max()))
        if k == config.iterations:
            break
        p = config.converge_patience
        if p > 0:
            seen_s = np.sort(np.concatenate([seen_s, s]))[::-1][: config.max_grasps]
            top_hist.append(float(seen_s.mean()))
            if k >= p and top_hist[k] - top_hist[k - p] <= config.converge_eps:
                converged = True
                break
        picked = systematic_resample(s, rng)
        parents = C[picked]
        C = diffuse(parents, config.sigma_t2, config.sigma_r2, rng)
        known = np.zeros(n, dtype=bool)
        if workspace.approach_origin_xy is not None:
            # A move that turns a particle's approach back towards the robot is rejected (it keeps its parent's
            # pose): the diffusion does not walk out of the azimuth constraint (other bounds: score 0, see above).
            back = ~workspace.approach_azimuth_ok(C) & workspace.approach_azimuth_ok(parents)
            C[back] = parents[back]
            known = back
        known_s = s[picked]
    final_T, final_s = C, s
    pool_T = np.concatenate([best_T, final_T]) if config.keep_best_seen else final_T
    pool_s = np.concatenate([best_s, final_s]) if config.keep_best_seen else final_s
    # Only grasps inside the workspace constraints are returned: with min_score 0 an invalid particle (scored 0)
    # would otherwise pass the threshold.
    inside = workspace.valid(pool_T, gripper)
    good = (pool_s >= config.min_score) & inside
    result = SearchResult(
        SearchStatus.OK,
        "",
        np.zeros((0, 4, 4)),
        np.zeros(0),
        final_T,
        final_s,
        mean_hist,
        max_hist,
        evals,
        k,
        converged,
        scored,
    )
    if not np.any(good):
        result.status = SearchStatus.NO_GRASP
        if not np.any(inside):
            result.reason = f"no grasp inside the workspace constraints after {evals} evaluations"
        else:
            best = float(pool_s[inside].max())
            result.reason = f"no grasp scored >= {config.min_score} (best {best:.3f}) after {evals} evaluations"
        return result
    keep = non_maximum_suppression(
        pool_T[good],
        pool_s[good],
        translation_m=config.nms_translation_m,
        angle_rad=config.nms_angle_rad,
        max_keep=config.max_grasps,
    )
    result.poses, result.scores = pool_T[good][keep], pool_s[good][keep]
    result.reason = f"{len(keep)} grasp(s), best score {result.scores[0]:.3f}, {evals} evaluations"
    if converged:
        result.reason += f" (converged after {k} iterations)"
    return result
