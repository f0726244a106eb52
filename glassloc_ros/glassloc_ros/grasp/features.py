"""Grasp features (GlassLoc IV-C, eqs. 7-9): the DLV inside the graspable cuboid, sliced and projected.

Interpretation choices (the paper leaves them open; all sizes are parameters):

- Cuboid axes. The paper gives L x W x H = 0.10 x 0.10 x 0.06 m at 100 x 100 x 60 points, with L "extended"
  along the approach and W, H "the volume when the fingers close". We put L along x (approach), W along z (the
  closing direction, so the whole 0.10 m opening is inside the cuboid and both finger contacts are seen) and H
  along y. Defaults over the grasp axes (x, y, z): size (0.10, 0.06, 0.10) m, points (100, 60, 100).
- Sampling points sit at cell centres, symmetric about the grasp origin; values come from trilinear
  interpolation of the eight nearest DLV voxels, 0 outside the volume (an unseen voxel is 0 in the DLV too).
- Projections. For each grasp axis a in (x, y, z), in that order, three images collapse axis a:
  I_c = the centre slice (the mean of the two middle slices when the count is even, i.e. the plane through the
  origin), I_a = the mean over the axis (eq. 8), I_d = sum of |consecutive slice differences| / n (eq. 9,
  divided by the slice count n as printed). Image rows/cols are the two remaining axes in (x, y, z) order.
  Channels: [Ic_x, Ia_x, Id_x, Ic_y, Ia_y, Id_y, Ic_z, Ia_z, Id_z].
- Resize to (S, S) (paper: 100) by bilinear interpolation with half-pixel centres and no antialiasing
  (``torch.nn.functional.interpolate(align_corners=False)``, the same as OpenCV ``INTER_LINEAR``).

Two implementations of the same values (``FeatureExtractor(backend=...)``): "numba", a fused CPU kernel that
interpolates each cuboid sample once, adds it to the nine unresized images at once and resizes them into the
output (``kernels.py``; the default on CPU), and "torch", ``grid_sample`` of the whole cuboid then the
projections (any torch device; the default on CUDA, and the reference the benchmark times the other against).
``extract_features_reference`` is a third, plain float64 numpy version, one grasp at a time, that the tests check
both against.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass

import cv2
import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812 (torch convention)

from glassloc_ros.grasp import kernels
from glassloc_ros.grasp.errors import GraspInputError
from glassloc_ros.grasp.gripper import check_poses
from glassloc_ros.grasp.volume import LikelihoodVolume

NUM_CHANNELS = 9
CHANNEL_NAMES = tuple(f"I{kind}_{axis}" for axis in "xyz" for kind in "cad")
#: ``FeatureExtractor`` implementations; "auto" = "numba" on a CPU device where numba imports, else "torch".
BACKENDS = ("auto", "numba", "torch")


@dataclass(frozen=True)
class FeatureConfig:
    """Graspable-cuboid and image parameters.

    Attributes
    ----------
    size_m : cuboid extent along the grasp axes (x = approach, y, z = closing), metres.
    points : sampling points along (x, y, z).
    image_size : side S of the square feature images.
    """

    size_m: tuple[float, float, float] = (0.10, 0.06, 0.10)
    points: tuple[int, int, int] = (100, 60, 100)
    image_size: int = 100

    def __post_init__(self) -> None:
        size = tuple(float(s) for s in self.size_m)
        pts = tuple(int(p) for p in self.points)
        if len(size) != 3 or not all(np.isfinite(s) and s > 0 for s in size):
            raise GraspInputError(f"cuboid size_m must be three positive lengths, got {self.size_m}")
        if len(pts) != 3 or min(pts) < 2:
            raise GraspInputError(f"cuboid points must be three integers >= 2, got {self.points}")
        if int(self.image_size) < 8:
            raise GraspInputError(f"image_size must be >= 8, got {self.image_size}")
        object.__setattr__(self, "size_m", size)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "image_size", int(self.image_size))

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> FeatureConfig:
        try:
            return cls(size_m=tuple(d["size_m"]), points=tuple(d["points"]), image_size=int(d["image_size"]))
        except (KeyError, TypeError) as err:
            raise GraspInputError(f"bad feature parameters {d}: {err}") from err


# The same cuboid sampled at 2 mm (the DLV builder's default voxel; sampling finer only interpolates linearly
# between voxels) with images at the native 50 x 50 resolution of the samples: ~8x fewer samples and ~4x fewer
# LeNet operations than the paper's 1 mm / 100 x 100. docs/grasp.md gives the measured feature differences.
FAST_FEATURES = FeatureConfig(points=(50, 30, 50), image_size=50)


def cuboid_axes(config: FeatureConfig) -> list[np.ndarray]:
    """Sampling coordinates (metres, grasp frame) along x, y, z: cell centres symmetric about 0."""
    return [((np.arange(n) + 0.5) / n - 0.5) * s for n, s in zip(config.points, config.size_m, strict=True)]


def cuboid_points(config: FeatureConfig) -> np.ndarray:
    """(nx, ny, nz, 3) sampling points of the cuboid in the grasp frame (metres)."""
    ax = cuboid_axes(config)
    return np.stack(np.meshgrid(*ax, indexing="ij"), axis=-1)


def _resize_groups(groups: list[torch.Tensor], size: int) -> torch.Tensor:
    """Three (B, 3, h, w) image groups (one per collapsed axis) -> (B, 9, size, size), resized bilinearly.

    The three images of one collapsed axis share a shape, so they are resized together (3 interpolate calls
    instead of 9); a resize to the same size is the identity and is skipped.
    """
    out = []
    for images in groups:
        if images.shape[-2:] != (size, size):
            images = F.interpolate(images, size=(size, size), mode="bilinear", align_corners=False)
        out.append(images)
    return torch.cat(out, dim=1)


def _project(cube: torch.Tensor, size: int) -> torch.Tensor:
    """(B, nx, ny, nz) cuboid samples -> (B, 9, size, size) feature images (see the module docstring).

    The slice differences are taken in place. Same values as the one-image-at-a-time version.
    """
    groups = []
    for dim in (1, 2, 3):
        n = cube.shape[dim]
        # centre plane: the middle slice, or the mean of the two middle slices for an even count
        centre = cube.select(dim, n // 2) if n % 2 else 0.5 * (cube.select(dim, n // 2 - 1) + cube.select(dim, n // 2))
        mean = cube.mean(dim=dim)
        diff = (cube.narrow(dim, 1, n - 1) - cube.narrow(dim, 0, n - 1)).abs_().sum(dim=dim).div_(n)
        groups.append(torch.stack([centre, mean, diff], dim=1))  # (B, 3, h, w)
    return _resize_groups(groups, size)


class FeatureExtractor:
    """Extracts the 9-channel features of many grasps in one volume, vectorised and chunked.

    ``backend`` (see :data:`BACKENDS` and the module docstring): "numba" runs the fused CPU kernel on all the
    grasps of a call at once, its threads following ``torch.get_num_threads()`` (one setting for both);
    "torch" copies the volume to ``device`` once and costs one ``grid_sample`` per ``chunk`` grasps.
    Both give the same features up to float rounding.
    """

    def __init__(
        self,
        volume: LikelihoodVolume,
        config: FeatureConfig | None = None,
        *,
        device: str | torch.device = "cpu",
        chunk: int = 16,
        backend: str = "auto",
    ) -> None:
        if chunk < 1:
            raise GraspInputError(f"chunk must be >= 1, got {chunk}")
        if backend not in BACKENDS:
            raise GraspInputError(f"feature backend must be one of {BACKENDS}, got {backend!r}")
        self.volume = volume
        self.config = config or FeatureConfig()
        self.device = torch.device(device)
        self.chunk = int(chunk)
        if backend == "auto":
            backend = "numba" if self.device.type == "cpu" and kernels.available() else "torch"
        if backend == "numba" and self.device.type != "cpu":
            raise GraspInputError(f"the numba feature backend runs on the CPU only, not on {self.device}")
        if backend == "numba" and not kernels.available():
            raise GraspInputError("the numba feature backend needs numba, which does not import here")
        self.backend = backend
        self._vol = torch.from_numpy(volume.data).to(self.device)[None, None]  # (1, 1, X, Y, Z)
        self._padded = kernels.pad_volume(volume.data) if backend == "numba" else None
        self._axes_np = cuboid_axes(self.config)
        self._axes = [torch.from_numpy(a).to(self.device, torch.float32) for a in cuboid_axes(self.config)]
        # align_corners=True normalisation: index 0 -> -1, n - 1 -> +1
        self._scale = 2.0 / (np.array(volume.shape, dtype=np.float64) - 1.0)

    def _index_affine(self, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-grasp float64 (A, b) with voxel index (ix, iy, iz) = ``A p + b`` for grasp-frame points ``p``:
        R_grid^T (R_g p + t_g - o_grid) / v."""
        Tg = self.volume.T_world_grid
        v = self.volume.voxel_size_m
        A = np.einsum("ji,njk->nik", Tg[:3, :3], T[:, :3, :3]) / v
        b = (T[:, :3, 3] - Tg[:3, 3]) @ Tg[:3, :3] / v
        return A, b

    def _affine(self, T: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-grasp (A, b) with grid_sample coordinates ``g = A p + b`` for grasp-frame points ``p``.

        The voxel index of :meth:`_index_affine`, scaled to [-1, 1] and reordered to (iz, iy, ix), the
        (W, H, D) order grid_sample expects, all folded into A and b (float64 -> float32).
        """
        A, b = self._index_affine(T)
        A = (A * self._scale[None, :, None])[:, ::-1]
        b = (b * self._scale - 1.0)[:, ::-1]
        return (
            torch.from_numpy(np.ascontiguousarray(A)).to(self.device, torch.float32),
            torch.from_numpy(np.ascontiguousarray(b)).to(self.device, torch.float32),
        )

    def _grid(self, T: np.ndarray) -> torch.Tensor:
        """grid_sample coordinates of every cuboid point, (n, nx, ny, nz, 3).

        The cuboid is a regular grid, so ``A p + b`` is a sum of one term per grasp axis: the (n, ny, nz, 3)
        y-z plane is built once and broadcast-added to the (n, nx, 3) x terms (one pass over the output).
        """
        A, b = self._affine(T)
        ax, ay, az = self._axes
        gx = b[:, None, :] + ax[None, :, None] * A[:, None, :, 0]  # (n, nx, 3)
        gyz = (ay[None, :, None] * A[:, None, :, 1])[:, :, None] + (az[None, :, None] * A[:, None, :, 2])[:, None]
        return gx[:, :, None, None] + gyz[:, None]

    def sample_cuboids(self, T_world_grasp: np.ndarray) -> torch.Tensor:
        """Trilinear DLV samples inside each grasp's cuboid: (N, nx, ny, nz) float32 on ``device``."""
        T = check_poses(T_world_grasp)
        nx, ny, nz = self.config.points
        out = []
        for s in range(0, len(T), self.chunk):
            g = self._grid(T[s : s + self.chunk])
            vals = F.grid_sample(
                self._vol, g.reshape(1, -1, ny, nz, 3), mode="bilinear", padding_mode="zeros", align_corners=True
            )
            out.append(vals.reshape(-1, nx, ny, nz))
        if not out:
            return torch.zeros((0, nx, ny, nz), dtype=torch.float32, device=self.device)
        return out[0] if len(out) == 1 else torch.cat(out)

    @torch.inference_mode()
    def extract(self, T_world_grasp: np.ndarray, *, progress: Callable[[int, int], None] | None = None) -> torch.Tensor:
        """(N, 4, 4) grasp poses (world) -> (N, 9, S, S) float32 features on ``device``.

        Chunks of ``chunk`` grasps share one ``grid_sample`` call (give chunk >= the particle count to score a
        whole search iteration at once; memory is about 12 bytes x points x chunk).
        """
        T = check_poses(T_world_grasp)
        if self.backend == "numba":
            return self._extract_numba(T, progress)
        out = []
        for s in range(0, len(T), self.chunk):
            out.append(_project(self.sample_cuboids(T[s : s + self.chunk]), self.config.image_size))
            if progress is not None:
                progress(min(s + self.chunk, len(T)), len(T))
        if not out:
            S = self.config.image_size
            return torch.zeros((0, NUM_CHANNELS, S, S), dtype=torch.float32, device=self.device)
        return out[0] if len(out) == 1 else torch.cat(out)

    def _extract_numba(self, T: np.ndarray, progress: Callable[[int, int], None] | None) -> torch.Tensor:
        """The fused kernel (features resized in it), ``chunk`` grasps per call (parallel over the grasps), all
        written into one output array."""
        S = self.config.image_size
        kernels.set_threads(torch.get_num_threads())
        out = np.empty((len(T), NUM_CHANNELS, S, S), dtype=np.float32)
        for s in range(0, len(T), self.chunk):
            A, b = self._index_affine(T[s : s + self.chunk])
            kernels.cuboid_features(self._padded, self.volume.shape, A, b, self._axes_np, S, out[s : s + self.chunk])
            if progress is not None:
                progress(min(s + self.chunk, len(T)), len(T))
        return torch.from_numpy(out)


def half_turn_features(features: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
    """Features of the same grasps turned by pi about the approach axis, from (N, 9, S, S) features.

    A parallel-jaw grasp and its half turn (y, z) -> (-y, -z) are the same grasp, so this doubles training data
    with the same labels. The cuboid's cell centres are symmetric, so the turn only reverses the y and z sample
    order: images collapsing x (rows y, cols z) flip both axes; those collapsing y (x, z) or z (x, y) flip their
    columns. Exact (bilinear resizing with half-pixel centres commutes with flips).
    """
    is_torch = isinstance(features, torch.Tensor)
    f = features if is_torch else torch.from_numpy(np.asarray(features))
    out = torch.cat([f[:, :3].flip(-2, -1), f[:, 3:].flip(-1)], dim=1)
    return out if is_torch else out.numpy()


def extract_features(
    volume: LikelihoodVolume,
    T_world_grasp: np.ndarray,
    config: FeatureConfig | None = None,
    *,
    device: str | torch.device = "cpu",
    chunk: int = 16,
    backend: str = "auto",
) -> np.ndarray:
    """Convenience wrapper: (N, 4, 4) grasp poses -> (N, 9, S, S) float32 numpy features."""
    ex = FeatureExtractor(volume, config, device=device, chunk=chunk, backend=backend)
    return ex.extract(T_world_grasp).cpu().numpy()


# ------------------------------------------------------------------------------------------- reference
def trilinear_reference(data: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Plain trilinear interpolation from the eight nearest voxels; (..., 3) fractional indices -> (...)."""
    i0 = np.floor(idx).astype(np.int64)
    f = idx - i0
    out = np.zeros(idx.shape[:-1])
    for corner in np.ndindex(2, 2, 2):
        c = i0 + np.array(corner)
        w = np.prod(np.where(np.array(corner, dtype=bool), f, 1.0 - f), axis=-1)
        inside = np.all((c >= 0) & (c < np.array(data.shape)), axis=-1)
        vals = np.zeros(idx.shape[:-1])
        cc = c[inside]
        vals[inside] = data[cc[:, 0], cc[:, 1], cc[:, 2]]
        out += w * vals
    return out


def extract_features_reference(
    volume: LikelihoodVolume, T_world_grasp: np.ndarray, config: FeatureConfig
) -> np.ndarray:
    """One grasp at a time in float64 numpy + OpenCV resize; the check of both :class:`FeatureExtractor` backends."""
    T = check_poses(T_world_grasp)
    pts = cuboid_points(config)
    S = config.image_size
    out = np.zeros((len(T), NUM_CHANNELS, S, S), dtype=np.float32)
    for n, Tn in enumerate(T):
        world = pts @ Tn[:3, :3].T + Tn[:3, 3]
        cube = trilinear_reference(volume.data.astype(np.float64), volume.world_to_index(world))
        ch = 0
        for axis in range(3):
            m = cube.shape[axis]
            slices = [np.take(cube, i, axis=axis) for i in range(m)]
            centre = slices[m // 2] if m % 2 else 0.5 * (slices[m // 2 - 1] + slices[m // 2])
            mean = sum(slices) / m
            diff = sum(np.abs(slices[i + 1] - slices[i]) for i in range(m - 1)) / m
            for image in (centre, mean, diff):
                out[n, ch] = cv2.resize(image.astype(np.float32), (S, S), interpolation=cv2.INTER_LINEAR)
                ch += 1
    return out
