"""One call from light fields to a fused, optionally reflection-suppressed DLV (GlassLoc eqs. 1-6)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from scipy.optimize import linprog

from glassloc_ros.dlv.cost import (
    KERNELS,
    NORMALISATIONS,
    SHIFT_METHODS,
    CostVolume,
    is_cost_window,
    ray_difference_volume,
)
from glassloc_ros.dlv.cue import CUE_FUSIONS, cue_volume
from glassloc_ros.dlv.errors import DLVInputError, VolumeTooLargeError
from glassloc_ros.dlv.fusion import FUSIONS, ViewProjection, fuse
from glassloc_ros.dlv.grid import SPACINGS, DepthHypotheses, WorkspaceGrid
from glassloc_ros.dlv.ray_range import RANGE_MARGIN_PX, RAY_RANGES, workspace_ray_ranges
from glassloc_ros.dlv.static_edges import static_edge_mask
from glassloc_ros.dlv.suppression import SuppressionResult, squares_masks, suppress_reflections
from glassloc_ros.lightfield import LightField

#: ``DLVConfig.fusion`` values: eq. 1's ``sum``, the ``mean`` option, and the "no depth fits" cue
#: (:data:`glassloc_ros.dlv.cue.CUE_FUSIONS`), each of which yields one float volume.
BUILD_FUSIONS = FUSIONS + CUE_FUSIONS


@dataclass(frozen=True)
class DLVConfig:
    """Parameters of the DLV build (the node's ROS parameters map onto these one to one).

    ``depth_min_m``/``depth_max_m`` <= 0 mean "automatic": the range of depths of the part of the workspace that
    each viewpoint sees (the box clipped by the image frustum and ``min_auto_depth_m``; see
    :func:`hypotheses_for`), so the hypotheses cover exactly the voxels that viewpoint can contribute to.
    ``shift_method`` "chebyshev" (default) computes exact phase shifts at a few Chebyshev nodes of each view's
    shift segment and interpolates between them within ``shift_tolerance`` (an explicit bound,
    :mod:`glassloc_ros.dlv.chebyshev`); "exact" shifts every view at every depth. ``kernel`` "auto" uses the numba
    kernels on CPU and torch elsewhere; "numba" / "torch" force one.
    ``integer_shifts`` replaces the sub-pixel phase shift by whole-pixel shifts (the crude plane-sweep baseline).
    ``fusion``: "sum" is eq. 1 as written (default); "mean" divides the sum by the number of viewpoints that see
    each voxel (an option, not the paper: it removes the step at the edge of a second viewpoint's frustum);
    "nofit" (an option, not the paper) replaces the DLV by the "no depth fits" cue: per viewpoint the smallest
    cost over each pixel's hypotheses, ranked within the view, back-projected and averaged over the viewpoints
    that see each voxel (:mod:`glassloc_ros.dlv.cue`; no eq. 3 and no reflection suppression on it);
    ``cue_min_views`` (nofit only; 1 = every seen voxel) sets to 0 the voxels fewer viewpoints see: where one view
    alone sees the table, a ray through glass marks every voxel along it and no second view contradicts it.
    ``cue_static_edge_px`` (nofit only; 0 = off) leaves out of each view's cue the pixels within that many pixels
    of an outline of the fixed scene (``static_boxes`` of the build: the table top and the tray,
    :mod:`glassloc_ros.dlv.static_edges`): the occlusion edges of the tray's rim are as "unfit" as glass.
    ``normalisation``: "eq3" is eq. 3 as printed (default); "ray_distribution" makes each ray's likelihoods sum
    to 1 (an option; see :func:`glassloc_ros.dlv.cost.normalise`).
    ``cost_window_px`` (odd; 1 = none, the paper) averages each depth slice of the per-pixel cost over that square
    before eq. 3 (cost aggregation as in Jeon et al. 2015, an option; :func:`glassloc_ros.dlv.cost.aggregate`).
    Reflection suppression keeps using each pixel's own ray differences.
    ``ray_range``: "viewpoint" (default) normalises every pixel's ray over all the viewpoint's hypotheses;
    "workspace" (an option) only over the hypotheses where the ray is inside the workspace, which are all that
    fusion reads, and the cost kernel skips the others (:mod:`glassloc_ros.dlv.ray_range`; about a quarter of
    the hypotheses on the benchmark's viewpoints). It is a property of the cost volumes: re-fusing them
    (:func:`fuse_cost_volumes`) keeps it, with cost windows up to ``max(cost_window_px, 9)`` px.
    """

    num_depths: int = 100
    depth_min_m: float = 0.0
    depth_max_m: float = 0.0
    depth_spacing: str = "linear"
    min_auto_depth_m: float = 0.05
    gradient_weight: float = 0.5
    pad_px: int = 8
    suppress_reflections: bool = True
    tau: float = 1.0e-4
    saturation_level: float = 0.98
    high_likelihood_fraction: float = 0.5
    high_likelihood_quantile: float = 1.0
    device: str = "cpu"
    memory_budget_bytes: int = 4 * 2**30
    depth_chunk_bytes: int = 512 * 2**20
    voxel_chunk: int = 2_000_000
    integer_shifts: bool = False
    fusion: str = "sum"
    normalisation: str = "eq3"
    cost_window_px: int = 1
    shift_method: str = "chebyshev"
    shift_tolerance: float = 1.0e-3
    kernel: str = "auto"
    ray_range: str = "viewpoint"
    cue_min_views: int = 1
    cue_static_edge_px: int = 0

    def validate(self) -> None:
        """Raise :class:`DLVInputError` on an unusable configuration."""
        if self.num_depths < 2:
            raise DLVInputError(f"num_depths must be >= 2, got {self.num_depths}")
        if self.depth_spacing not in SPACINGS:
            raise DLVInputError(f"depth_spacing must be one of {SPACINGS}, got {self.depth_spacing!r}")
        if (self.depth_min_m > 0) != (self.depth_max_m > 0) or (
            self.depth_min_m > 0 and self.depth_max_m <= self.depth_min_m
        ):
            raise DLVInputError("set both depth_min_m < depth_max_m, or neither (<= 0 for automatic)")
        if not 0.0 <= self.gradient_weight <= 1.0:
            raise DLVInputError(f"gradient_weight must be in [0, 1], got {self.gradient_weight}")
        if self.normalisation not in NORMALISATIONS:
            raise DLVInputError(f"normalisation must be one of {NORMALISATIONS}, got {self.normalisation!r}")
        if not is_cost_window(self.cost_window_px):
            raise DLVInputError(f"cost_window_px must be an odd integer >= 1, got {self.cost_window_px}")
        if self.ray_range not in RAY_RANGES:
            raise DLVInputError(f"ray_range must be one of {RAY_RANGES}, got {self.ray_range!r}")
        if self.fusion not in BUILD_FUSIONS:
            raise DLVInputError(f"fusion must be one of {BUILD_FUSIONS}, got {self.fusion!r}")
        if isinstance(self.cue_min_views, bool) or not isinstance(self.cue_min_views, int) or self.cue_min_views < 1:
            raise DLVInputError(f"cue_min_views must be an integer >= 1, got {self.cue_min_views!r}")
        edge = self.cue_static_edge_px
        if isinstance(edge, bool) or not isinstance(edge, int) or edge < 0:
            raise DLVInputError(f"cue_static_edge_px must be an integer >= 0, got {edge!r}")
        if self.shift_method not in SHIFT_METHODS:
            raise DLVInputError(f"shift_method must be one of {SHIFT_METHODS}, got {self.shift_method!r}")
        if not (np.isfinite(self.shift_tolerance) and self.shift_tolerance > 0):
            raise DLVInputError(f"shift_tolerance must be finite and > 0, got {self.shift_tolerance}")
        if self.kernel not in KERNELS:
            raise DLVInputError(f"kernel must be one of {KERNELS}, got {self.kernel!r}")
        if self.pad_px < 1:
            raise DLVInputError(f"pad_px must be >= 1, got {self.pad_px}")
        if not (np.isfinite(self.tau) and self.tau >= 0):
            raise DLVInputError(f"tau must be finite and >= 0, got {self.tau}")
        if not 0.0 < self.high_likelihood_fraction <= 1.0:
            raise DLVInputError("high_likelihood_fraction must be in (0, 1]")
        if not 0.0 < self.high_likelihood_quantile <= 1.0:
            raise DLVInputError("high_likelihood_quantile must be in (0, 1] (1: the volume's max)")
        try:
            dev = torch.device(self.device)
        except RuntimeError as err:
            raise DLVInputError(f"bad torch device {self.device!r}: {err}") from err
        if dev.type == "cuda" and not torch.cuda.is_available():
            raise DLVInputError(f"device {self.device!r} requested but CUDA is not available")


@dataclass
class DLVResult:
    """The fused volume and what went into it.

    ``volume`` is (nx, ny, nz) float32 in C order over (x, y, z), as in ``glassloc_msgs/DepthLikelihoodVolume``;
    values are the eq. 1 sum over viewpoints of eq. 3 likelihoods (each in [0, 1)), 0 where no viewpoint sees.
    ``volume_before_suppression`` is a read-only view of ``volume`` when suppression excluded no ray.
    """

    volume: np.ndarray
    grid: WorkspaceGrid
    seen: np.ndarray
    capture_ids: list[str]
    hypotheses: list[DepthHypotheses]
    reflection_suppressed: bool
    tau: float
    volume_before_suppression: np.ndarray | None = None
    suppression: SuppressionResult | None = None
    timings_s: dict[str, float] = field(default_factory=dict)
    cost_volumes: list[CostVolume] = field(default_factory=list)


def _same_grid(a: WorkspaceGrid | None, b: WorkspaceGrid) -> bool:
    return (
        a is not None
        and a.shape == b.shape
        and a.voxel_size_m == b.voxel_size_m
        and a.frame_id == b.frame_id
        and np.array_equal(a.T_world_grid, b.T_world_grid)
    )


def estimate_memory_bytes(light_fields: Sequence[LightField], grid: WorkspaceGrid, config: DLVConfig) -> int:
    """Peak memory of a build (bytes): grid volumes plus the per-viewpoint S, Q and eq. 3 volumes."""
    vol = grid.num_voxels * (4 + 1) * (2 if config.suppress_reflections else 1)
    per_view = sum(config.num_depths * lf.camera.height * lf.camera.width * 4 * 3 for lf in light_fields)
    fusion_work = min(grid.num_voxels, config.voxel_chunk) * 64
    return int(vol + per_view + fusion_work + config.depth_chunk_bytes)


def validate_inputs(light_fields: Sequence[LightField], grid: WorkspaceGrid, config: DLVConfig) -> None:
    """Raise :class:`DLVInputError` for zero views, mixed sizes or frames, and grids over the memory budget."""
    config.validate()
    if len(light_fields) == 0:
        raise DLVInputError("no light fields to fuse (zero viewpoints)")
    for i, lf in enumerate(light_fields):
        if not isinstance(lf, LightField):
            raise DLVInputError(f"light field {i} is a {type(lf).__name__}, not a LightField")
        if not np.all(np.isfinite(lf.T_world_cam)):
            raise DLVInputError(f"light field {i} ({lf.capture_id!r}) has a non-finite pose")
        if lf.camera.grid < 2:
            raise DLVInputError(f"light field {i} has a single sub-aperture: no ray differences")
    sizes = {(lf.camera.grid, lf.camera.height, lf.camera.width) for lf in light_fields}
    if len(sizes) > 1:
        raise DLVInputError(f"light fields have mismatched view grids/sizes (grid, H, W): {sorted(sizes)}")
    frames = {lf.world_frame_id for lf in light_fields}
    if len(frames) > 1 or grid.frame_id not in frames:
        raise DLVInputError(f"light-field world frames {sorted(frames)} differ from the grid frame {grid.frame_id!r}")
    need = estimate_memory_bytes(light_fields, grid, config)
    if need > config.memory_budget_bytes:
        raise VolumeTooLargeError(
            f"grid {grid.shape} ({grid.num_voxels / 1e6:.1f} M voxels) with {len(light_fields)} viewpoints needs "
            f"about {need / 2**20:.0f} MiB, over the budget of {config.memory_budget_bytes / 2**20:.0f} MiB: "
            "use a larger voxel or a smaller workspace"
        )


def hypotheses_for(lf: LightField, grid: WorkspaceGrid, config: DLVConfig) -> DepthHypotheses:
    """Depth hypotheses of one viewpoint: fixed from the config, or spanning the depths it sees of the workspace.

    Automatic range: the smallest and largest centre-view depth of the workspace box (its voxel centres' hull)
    clipped by the image frustum (pixel centres [0, W-1] x [0, H-1]) and by ``depth >= min_auto_depth_m``: two
    linear programs (depth is linear in the point, the clipped box is a convex polyhedron). Fusion skips every
    voxel outside that region anyway, so hypotheses beyond it would be wasted; the box corners alone can lie far
    outside the view (a corner 8 cm from the camera stretched the range to 0.08 m before, and with it every
    sub-aperture's shift span, which is what the Chebyshev shifts pay for).
    """
    if config.depth_min_m > 0:
        return DepthHypotheses(config.depth_min_m, config.depth_max_m, config.num_depths, config.depth_spacing)
    cam = lf.camera
    T_cw = np.linalg.inv(lf.T_world_cam)
    # Camera coordinates of a voxel index i: pc = A @ i + b.
    A = T_cw[:3, :3] @ grid.T_world_grid[:3, :3] * grid.voxel_size_m
    b = T_cw[:3, :3] @ grid.T_world_grid[:3, 3] + T_cw[:3, 3]
    X, Y, Z = (A[r] for r in range(3))
    # u = fx X/Z + cx in [0, W-1] and v in [0, H-1], multiplied by Z > 0; Z >= min_auto_depth_m.
    rows, rhs = [], []
    axes = ((X, b[0], cam.fx, cam.cx, cam.width - 1.0), (Y, b[1], cam.fy, cam.cy, cam.height - 1.0))
    for coef, off, f, c, last in axes:
        for edge, sign in ((0.0, -1.0), (last, 1.0)):  # sign * (f X + (c - edge) Z) <= 0
            g = f * coef + (c - edge) * Z
            rows.append(sign * g)
            rhs.append(-sign * (f * off + (c - edge) * b[2]))
    rows.append(-Z)
    rhs.append(b[2] - config.min_auto_depth_m)
    bounds = [(0.0, n - 1.0) for n in grid.shape]
    span = []
    for sense in (1.0, -1.0):
        lp = linprog(sense * Z, A_ub=np.array(rows), b_ub=np.array(rhs), bounds=bounds, method="highs")
        if lp.status != 0:
            raise DLVInputError(
                f"the workspace lies behind or outside the view of viewpoint {lf.capture_id!r} (no part of it in "
                f"the image frustum beyond {config.min_auto_depth_m} m)"
            )
        span.append(float(Z @ lp.x + b[2]))
    z_min, z_max = span
    if z_max - z_min < 1e-6:  # a single visible point: give the hypotheses a width of one voxel
        z_min, z_max = max(z_min - grid.voxel_size_m, config.min_auto_depth_m / 2), z_max + grid.voxel_size_m
    return DepthHypotheses(z_min, z_max, config.num_depths, config.depth_spacing)


def build_dlv(
    light_fields: Sequence[LightField],
    grid: WorkspaceGrid,
    config: DLVConfig | None = None,
    *,
    keep_cost_volumes: bool = False,
    static_boxes: Sequence[tuple[np.ndarray, np.ndarray]] | None = None,
    progress: Callable[[str], None] | None = None,
) -> DLVResult:
    """Fuse light fields into a Depth Likelihood Volume over ``grid``.

    Parameters
    ----------
    light_fields : sequence of LightField
        One per viewpoint, poses ``T_world_cam`` in the grid's frame.
    grid : WorkspaceGrid
    config : DLVConfig, optional
    keep_cost_volumes : bool
        Return the per-viewpoint cost volumes too (for analysis; they are large).
    static_boxes : sequence of (size (3,), T_world_box (4, 4)), optional
        The fixed scene (:meth:`glassloc_ros.world.World.static_boxes`), in the grid's frame; read only by
        ``config.cue_static_edge_px``.
    progress : callable, optional
        Receives progress lines.

    Raises
    ------
    DLVInputError, VolumeTooLargeError
        Bad input (see :func:`validate_inputs`).
    """
    config = config or DLVConfig()
    validate_inputs(light_fields, grid, config)
    say = progress or (lambda _msg: None)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    costs = []
    hyps = [hypotheses_for(lf, grid, config) for lf in light_fields]
    squares: list[bool | np.ndarray] = [False] * len(light_fields)
    # T^2 only where eq. 4 can read it: the pixels that highlights reach (the cue has no eq. 4).
    if config.suppress_reflections and config.fusion not in CUE_FUSIONS:
        views = [ViewProjection(lf.camera, lf.T_world_cam, h) for lf, h in zip(light_fields, hyps, strict=True)]
        centres = [lf.centre_view for lf in light_fields]
        squares = squares_masks(views, centres, saturation_level=config.saturation_level)
    for i, (lf, hyp) in enumerate(zip(light_fields, hyps, strict=True)):
        say(f"viewpoint {i + 1}/{len(light_fields)}: depths {hyp.z_min:.3f}-{hyp.z_max:.3f} m x {hyp.count}")
        ranges = None
        if config.ray_range == "workspace":
            ranges = workspace_ray_ranges(lf.camera, lf.T_world_cam, hyp, grid)
        cv = ray_difference_volume(
            lf,
            hyp,
            gradient_weight=config.gradient_weight,
            pad=config.pad_px,
            device=config.device,
            keep_squares=squares[i],
            memory_budget_bytes=config.depth_chunk_bytes,
            progress=say,
            integer_shifts=config.integer_shifts,
            shift_method=config.shift_method,
            shift_tolerance=config.shift_tolerance,
            kernel=config.kernel,
            ray_range=ranges,
            range_margin_px=max(RANGE_MARGIN_PX, config.cost_window_px // 2),
        )
        if ranges is not None:
            cv.ray_range_grid = grid
        costs.append(cv)
    timings["cost_volumes"] = time.perf_counter() - t0
    result = fuse_cost_volumes(costs, light_fields, grid, config, static_boxes=static_boxes, progress=say)
    result.timings_s = {**timings, **result.timings_s}
    result.timings_s["total"] = time.perf_counter() - t0
    if keep_cost_volumes:
        result.cost_volumes = costs
    return result


def fuse_cost_volumes(
    costs: Sequence[CostVolume],
    light_fields: Sequence[LightField],
    grid: WorkspaceGrid,
    config: DLVConfig | None = None,
    *,
    static_boxes: Sequence[tuple[np.ndarray, np.ndarray]] | None = None,
    progress: Callable[[str], None] | None = None,
) -> DLVResult:
    """Eqs. 1 and 3-6 from per-viewpoint cost volumes already computed (``build_dlv(..., keep_cost_volumes=True)``).

    Lets one set of ray differences (the expensive part) be fused under several options (normalisation, fusion,
    suppression, a subset of viewpoints). ``config``'s cost-stage fields are not used here; suppression needs
    the cost volumes' ``Q``.
    """
    config = config or DLVConfig()
    config.validate()
    if len(costs) != len(light_fields) or not costs:
        raise DLVInputError("need one cost volume per light field, at least one")
    cue = config.fusion in CUE_FUSIONS
    if cue and config.cue_static_edge_px > 0 and not static_boxes:
        raise DLVInputError("cue_static_edge_px needs the fixed scene's boxes (static_boxes; world.yaml's table, tray)")
    if config.suppress_reflections and not cue and any(cv.Q is None for cv in costs):
        raise DLVInputError("reflection suppression needs cost volumes with Q (keep_squares=True)")
    for i, cv in enumerate(costs):
        if cv.ray_range is not None and not _same_grid(cv.ray_range_grid, grid):
            raise DLVInputError(
                f"cost volume {i} holds ray differences only inside the workspace it was built for (ray_range "
                "'workspace'; its ray_range_grid): fuse it over that grid, or build it with ray_range 'viewpoint'"
            )
    narrow = [cv for cv in costs if not cv.supports_window(config.cost_window_px)]
    if narrow:
        raise DLVInputError(
            f"cost_window_px {config.cost_window_px} is wider than the cost volumes' workspace ray ranges allow "
            f"(radius {min(cv.range_margin_px for cv in narrow)} px): build them with this window"
        )
    say = progress or (lambda _msg: None)
    timings: dict[str, float] = {}
    t1 = time.perf_counter()
    views = [
        ViewProjection(lf.camera, lf.T_world_cam, cv.hypotheses) for lf, cv in zip(light_fields, costs, strict=True)
    ]

    def result(volume: np.ndarray, seen: np.ndarray, **extra) -> DLVResult:
        return DLVResult(
            volume=volume,
            grid=grid,
            seen=seen,
            capture_ids=[lf.capture_id for lf in light_fields],
            hypotheses=[v.hypotheses for v in views],
            tau=config.tau,
            timings_s=timings,
            **extra,
        )

    if cue:  # the "no depth fits" cue instead of eqs. 1 and 3-6 (docs/studies/dlv_cue.md)
        masks = None
        if config.cue_static_edge_px > 0:
            masks = [
                static_edge_mask(lf.camera, lf.T_world_cam, static_boxes, config.cue_static_edge_px)
                for lf in light_fields
            ]
        volume, seen = cue_volume(
            costs, views, grid, window_px=config.cost_window_px, masks=masks, kernel=config.kernel
        )
        if config.cue_min_views > 1:  # a voxel one viewpoint alone sees carries that view's ray, not an object
            volume[seen < config.cue_min_views] = 0.0
        say(f"no-fit cue over {len(costs)} viewpoint(s)")
        timings["fusion"] = time.perf_counter() - t1
        return result(volume, seen, reflection_suppressed=False)
    normalised = [cv.normalised(config.normalisation, config.cost_window_px) for cv in costs]
    volume, seen = fuse(
        normalised, views, grid, voxel_chunk=config.voxel_chunk, progress=say, mode=config.fusion, kernel=config.kernel
    )
    t2 = time.perf_counter()
    timings["fusion"] = t2 - t1
    before, supp = None, None
    if config.suppress_reflections:
        supp = suppress_reflections(
            volume,
            grid,
            views,
            [cv.S for cv in costs],
            [cv.Q for cv in costs],
            [lf.centre_view for lf in light_fields],
            costs[0].num_subapertures,
            tau=config.tau,
            saturation_level=config.saturation_level,
            high_fraction=config.high_likelihood_fraction,
            high_quantile=config.high_likelihood_quantile,
            seen=seen,
            squares_regions=[cv.Q_region for cv in costs],
            ray_ranges=[cv.ray_range for cv in costs],
        )
        say(
            f"reflection suppression: {supp.candidates} saturated high-likelihood voxels, "
            f"{supp.high_variance} above tau, {supp.excluded_rays} rays excluded"
        )
        before = volume
        if supp.excluded_rays:
            for F, mask in zip(normalised, supp.excluded, strict=True):
                F[:, torch.as_tensor(mask, device=F.device)] = 0.0
            volume, seen = fuse(
                normalised, views, grid, voxel_chunk=config.voxel_chunk, mode=config.fusion, kernel=config.kernel
            )
        else:  # nothing excluded: a read-only view of the same volume, not a copy (432 MB at the paper's 1 mm)
            before = volume.view()
            before.flags.writeable = False
        timings["suppression"] = time.perf_counter() - t2
    return result(
        volume,
        seen,
        reflection_suppressed=config.suppress_reflections,
        volume_before_suppression=before,
        suppression=supp,
    )
