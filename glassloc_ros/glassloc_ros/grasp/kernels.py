"""Fused CPU kernel of the grasp features (numba): sample, project, reduce and resize in one pass per grasp.

What it replaces: ``grid_sample`` writes the whole (nx, ny, nz) cuboid of trilinear samples (75,000 floats per
grasp with the fast features) and ``_project`` then reads it nine times (three centre slices, three means, three
slice-difference sums). Here every sample is interpolated once and added at once to the nine (unresized) images:
the means and the difference sums along x, y and z are running sums over the sample order (x outer, z inner),
with the previous x slice, the previous y row and the previous z sample kept for the differences, and the
centre slices are the samples of the one or two middle indices. Nothing of cuboid size is written. The nine
images are then resized into the caller's (N, 9, S, S) output by bilinear interpolation from two rows and two
columns (:func:`resize_weights`, the weights of ``interpolate(mode="bilinear", align_corners=False)``; a side
already S long is copied): no resized copies, no concatenation. Values are the same as
``grid_sample(mode="bilinear", padding_mode="zeros", align_corners=True)`` followed by ``_project`` and the
resize (trilinear from the eight nearest voxels, 0 outside the volume), up to float rounding: coordinates are
float64 here, float32 in ``grid_sample``.

Compiled code is cached on disk (``cache=True``): in ``__pycache__`` next to this file where that is writable
(an installed colcon package's is), else numba's per-user cache directory; ``NUMBA_CACHE_DIR`` overrides both.
A fresh process then loads the kernel in about a second instead of compiling it (tens of seconds; the grasp
benchmark's ``first_detect_s_cold`` / ``first_detect_s_cached``). :func:`warm_up` compiles or loads it ahead of
the first detection, optionally in a background thread.

Numba is optional: :func:`available` says whether it imports; callers fall back to the torch path otherwise.
"""

from __future__ import annotations

import threading
import time

import numpy as np

try:  # numba is a pinned dependency, but the torch path must keep working without it
    import numba
    from numba import njit, prange
except ImportError:  # pragma: no cover - exercised only where numba is missing
    numba = None


def available() -> bool:
    """True if the numba kernel can be used."""
    return numba is not None


def set_threads(n: int) -> None:
    """Run the kernel on ``n`` threads (clamped to numba's pool, at least 1)."""
    if numba is not None:
        numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))


def pad_volume(data: np.ndarray) -> np.ndarray:
    """The volume with one voxel of zeros on every side (float32): the kernel's trilinear reads need no clamping."""
    return np.pad(np.asarray(data, dtype=np.float32), 1)


def centre_weights(n: int) -> tuple[int, int, float]:
    """(first, second, weight) of the centre plane of ``n`` samples: the middle one, or the mean of the two."""
    return (n // 2, n // 2, 0.5) if n % 2 else (n // 2 - 1, n // 2, 0.5)


if numba is not None:

    @njit(inline="always", fastmath=True, cache=True, boundscheck=False)
    def _trilinear(flat, sx, sy, fx, fy, fz, X, Y, Z):  # pragma: no cover - compiled
        # (fx, fy, fz): fractional index into the unpadded (X, Y, Z) volume; ``flat``: the volume padded by one
        # voxel, raveled (C order, strides sx, sy, 1). A point at or beyond one voxel outside has all eight
        # neighbours outside: 0, as grid_sample's zero padding.
        if not (-1.0 < fx < X and -1.0 < fy < Y and -1.0 < fz < Z):
            return np.float32(0.0)
        return _trilinear_inside(flat, sx, sy, fx, fy, fz)

    @njit(inline="always", fastmath=True, cache=True, boundscheck=False)
    def _trilinear_inside(flat, sx, sy, fx, fy, fz):  # pragma: no cover - compiled
        # _trilinear for a point known to be inside (-1, X) x (-1, Y) x (-1, Z): no test
        xp, yp, zp = fx + 1.0, fy + 1.0, fz + 1.0
        xi, yi, zi = int(xp), int(yp), int(zp)
        tx = np.float32(xp - xi)
        ty = np.float32(yp - yi)
        tz = np.float32(zp - zi)
        o = xi * sx + yi * sy + zi
        c00 = flat[o] + tz * (flat[o + 1] - flat[o])
        c01 = flat[o + sy] + tz * (flat[o + sy + 1] - flat[o + sy])
        c10 = flat[o + sx] + tz * (flat[o + sx + 1] - flat[o + sx])
        c11 = flat[o + sx + sy] + tz * (flat[o + sx + sy + 1] - flat[o + sx + sy])
        c0 = c00 + ty * (c01 - c00)
        c1 = c10 + ty * (c11 - c10)
        return c0 + tx * (c1 - c0)

    @njit(inline="always", fastmath=True, cache=True, boundscheck=False)
    def _resize(img, dst, rows, row_w, cols, col_w):  # pragma: no cover - compiled
        # dst[r, c] = bilinear from img's rows rows[:, r] (weights row_w[:, r]) and columns cols[:, c], in the
        # order of torch's upsample_bilinear2d: w_r0 (w_c0 x00 + w_c1 x01) + w_r1 (w_c0 x10 + w_c1 x11)
        for r in range(dst.shape[0]):
            r0, r1 = rows[0, r], rows[1, r]
            u0, u1 = row_w[0, r], row_w[1, r]
            for c in range(dst.shape[1]):
                c0, c1 = cols[0, c], cols[1, c]
                v0, v1 = col_w[0, c], col_w[1, c]
                dst[r, c] = u0 * (v0 * img[r0, c0] + v1 * img[r0, c1]) + u1 * (v0 * img[r1, c0] + v1 * img[r1, c1])

    @njit(inline="always", fastmath=True, cache=True, boundscheck=False)
    def _divide(img, n):  # pragma: no cover - compiled
        for r in range(img.shape[0]):
            for c in range(img.shape[1]):
                img[r, c] = img[r, c] / n

    @njit(parallel=True, fastmath=True, cache=True, boundscheck=False)
    def _cuboid_features(vol, shape, A, b, ax, ay, az, centres, inside, src, weights, out):  # pragma: no cover
        # vol: padded (X+2, Y+2, Z+2) float32; shape: (X, Y, Z); A (N, 3, 3), b (N, 3): voxel index = A p + b for a
        # grasp-frame point p; ax, ay, az: the cuboid's sample coordinates; centres (3, 3): per axis (first,
        # second, weight) of the centre plane; src (3, 2, S) int64 and weights (3, 2, S) float32: per grasp axis
        # the two samples and weights of each resized pixel. out (N, 9, S, S) float32: [centre, mean, diff]
        # collapsing x (rows y, cols z), y (x, z), z (x, y).
        X, Y, Z = shape[0], shape[1], shape[2]
        flat = vol.ravel()
        sy = Z + 2
        sx = (Y + 2) * sy
        nx, ny, nz = ax.shape[0], ay.shape[0], az.shape[0]
        cx0, cx1, wx = int(centres[0, 0]), int(centres[0, 1]), centres[0, 2]
        cy0, cy1, wy = int(centres[1, 0]), int(centres[1, 1]), centres[1, 2]
        cz0, cz1, wz = int(centres[2, 0]), int(centres[2, 1]), centres[2, 2]
        for n in prange(A.shape[0]):
            # float32 running images: [centre, sum, |difference| sum] per collapsed axis
            ix = np.zeros((3, ny, nz), dtype=np.float32)
            iy = np.zeros((3, nx, nz), dtype=np.float32)
            iz = np.zeros((3, nx, ny), dtype=np.float32)
            prev_x = np.zeros((ny, nz), dtype=np.float32)  # the previous x slice
            prev_y = np.zeros(nz, dtype=np.float32)  # the previous y row of this x slice
            row = np.zeros(nz, dtype=np.float32)  # the samples along z of one (x, y)
            a00, a01, a02 = A[n, 0, 0], A[n, 0, 1], A[n, 0, 2]
            a10, a11, a12 = A[n, 1, 0], A[n, 1, 1], A[n, 1, 2]
            a20, a21, a22 = A[n, 2, 0], A[n, 2, 1], A[n, 2, 2]
            for i in range(nx):
                wci = np.float32((wx if i == cx0 else 0.0) + (wx if i == cx1 else 0.0))
                px = b[n, 0] + a00 * ax[i]
                py = b[n, 1] + a10 * ax[i]
                pz = b[n, 2] + a20 * ax[i]
                for j in range(ny):
                    wcj = np.float32((wy if j == cy0 else 0.0) + (wy if j == cy1 else 0.0))
                    qx = px + a01 * ay[j]
                    qy = py + a11 * ay[j]
                    qz = pz + a21 * ay[j]
                    if inside[n]:  # the whole cuboid is inside: no per-sample test
                        for k in range(nz):
                            row[k] = _trilinear_inside(
                                flat, sx, sy, qx + a02 * az[k], qy + a12 * az[k], qz + a22 * az[k]
                            )
                    else:
                        for k in range(nz):
                            row[k] = _trilinear(
                                flat, sx, sy, qx + a02 * az[k], qy + a12 * az[k], qz + a22 * az[k], X, Y, Z
                            )
                    # collapsing z: images (i, j)
                    sz = np.float32(0.0)
                    dz = np.float32(0.0)
                    for k in range(nz):
                        sz += row[k]
                    for k in range(1, nz):
                        dz += abs(row[k] - row[k - 1])
                    iz[0, i, j] = wz * (row[cz0] + row[cz1])
                    iz[1, i, j] = sz
                    iz[2, i, j] = dz
                    # collapsing y: images (i, k)
                    for k in range(nz):
                        iy[1, i, k] += row[k]
                    if j > 0:
                        for k in range(nz):
                            iy[2, i, k] += abs(row[k] - prev_y[k])
                    if wcj != 0.0:
                        for k in range(nz):
                            iy[0, i, k] += wcj * row[k]
                    for k in range(nz):
                        prev_y[k] = row[k]
                    # collapsing x: images (j, k)
                    for k in range(nz):
                        ix[1, j, k] += row[k]
                    if i > 0:
                        for k in range(nz):
                            ix[2, j, k] += abs(row[k] - prev_x[j, k])
                    if wci != 0.0:
                        for k in range(nz):
                            ix[0, j, k] += wci * row[k]
                    for k in range(nz):
                        prev_x[j, k] = row[k]
            # sums -> means (eq. 8) and difference sums / n (eq. 9)
            for c in range(1, 3):
                _divide(ix[c], nx)
                _divide(iy[c], ny)
                _divide(iz[c], nz)
            for c in range(3):
                _resize(ix[c], out[n, c], src[1], weights[1], src[2], weights[2])
                _resize(iy[c], out[n, 3 + c], src[0], weights[0], src[2], weights[2])
                _resize(iz[c], out[n, 6 + c], src[0], weights[0], src[1], weights[1])


def resize_weights(n_in: int, n_out: int) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear resize of ``n_in`` samples to ``n_out`` with half-pixel centres and no antialiasing (the rule of
    ``torch.nn.functional.interpolate(mode="bilinear", align_corners=False)`` and OpenCV ``INTER_LINEAR``):
    (2, n_out) int64 source indices and (2, n_out) float32 weights of each output pixel. The source position is
    computed in float32 as torch computes it, so the weights are torch's (float64 would move them by up to a few
    1e-6). Equal sizes give the identity (weights 1 and 0)."""
    f32 = np.float32
    scale = f32(n_in) / f32(n_out)
    pos = np.maximum(scale * (np.arange(n_out, dtype=f32) + f32(0.5)) - f32(0.5), f32(0.0))
    i0 = np.minimum(np.floor(pos).astype(np.int64), n_in - 1)
    i1 = np.minimum(i0 + 1, n_in - 1)
    w1 = np.clip(pos - i0.astype(f32), f32(0.0), f32(1.0))
    return np.stack([i0, i1]), np.stack([f32(1.0) - w1, w1])


def cuboid_features(
    padded: np.ndarray,
    shape: tuple[int, int, int],
    A: np.ndarray,
    b: np.ndarray,
    axes: list[np.ndarray],
    image_size: int,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """The (N, 9, S, S) float32 feature images (S = ``image_size``, channel order of ``features.CHANNEL_NAMES``)
    of N grasps' cuboids, written into ``out`` (a C-contiguous float32 array of that shape) if given.

    ``padded``: :func:`pad_volume` of the (X, Y, Z) = ``shape`` volume; ``A`` (N, 3, 3) and ``b`` (N, 3): voxel
    index ``A p + b`` of the grasp-frame point p; ``axes``: the cuboid's sample coordinates along x, y, z.
    """
    if numba is None:  # pragma: no cover
        raise RuntimeError("numba is not installed; use FeatureExtractor(..., backend='torch')")
    ax, ay, az = (np.ascontiguousarray(a, dtype=np.float64) for a in axes)
    S = int(image_size)
    N = len(A)
    if out is None:
        out = np.empty((N, 9, S, S), dtype=np.float32)
    elif out.shape != (N, 9, S, S) or out.dtype != np.float32 or not out.flags.c_contiguous:
        raise ValueError(f"out must be a C-contiguous float32 array of shape {(N, 9, S, S)}")
    tables = [resize_weights(len(a), S) for a in (ax, ay, az)]
    src = np.stack([t[0] for t in tables])
    weights = np.stack([t[1] for t in tables])
    centres = np.array([centre_weights(len(a)) for a in (ax, ay, az)], dtype=np.float64)
    # The cuboid's samples are inside its eight corner samples' hull, and the volume's test region is convex:
    # a cuboid whose corners pass (with a margin for rounding) needs no per-sample test.
    corners = np.stack(np.meshgrid([ax[0], ax[-1]], [ay[0], ay[-1]], [az[0], az[-1]], indexing="ij"), -1).reshape(-1, 3)
    idx = np.einsum("nij,kj->nki", np.asarray(A, dtype=np.float64), corners) + np.asarray(b, np.float64)[:, None]
    inside = np.all((idx > -1.0 + 1e-6) & (idx < np.asarray(shape, dtype=np.float64) - 1e-6), axis=(1, 2))
    _cuboid_features(
        padded,
        np.asarray(shape, dtype=np.int64),
        np.ascontiguousarray(A, dtype=np.float64),
        np.ascontiguousarray(b, dtype=np.float64),
        ax,
        ay,
        az,
        centres,
        inside,
        src,
        weights,
        out,
    )
    return out


def warm_up(*, background: bool = False) -> threading.Thread | float:
    """Compile the kernel, or load it from the disk cache, on a tiny input, so that the first real call does not
    pay for it. Returns the seconds it took, or with ``background`` the started daemon thread (a call made while
    it runs waits for the compilation instead of starting a second one). No-op (0.0) without numba."""
    if numba is None:
        return 0.0

    def run() -> float:
        t0 = time.perf_counter()
        A = np.tile(np.eye(3), (1, 1, 1))
        axis = np.array([-0.5, 0.5])
        cuboid_features(pad_volume(np.zeros((2, 2, 2), np.float32)), (2, 2, 2), A, np.zeros((1, 3)), [axis] * 3, 2)
        return time.perf_counter() - t0

    if not background:
        return run()
    thread = threading.Thread(target=run, name="grasp-kernel-warm-up", daemon=True)
    thread.start()
    return thread
