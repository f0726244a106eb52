"""Fused CPU kernel of the cuboid projections (numba): sample, project and reduce in one pass per grasp.

What it replaces: ``grid_sample`` writes the whole (nx, ny, nz) cuboid of trilinear samples (75,000 floats per
grasp with the fast features) and ``_project`` then reads it nine times (three centre slices, three means, three
slice-difference sums). Here every sample is interpolated once and added at once to the nine (unresized) images:
the means and the difference sums along x, y and z are running sums over the sample order (x outer, z inner),
with the previous x slice, the previous y row and the previous z sample kept for the differences, and the
centre slices are the samples of the one or two middle indices. Nothing of cuboid size is written. Values are
the same as ``grid_sample(mode="bilinear", padding_mode="zeros", align_corners=True)`` followed by
``_project`` (trilinear from the eight nearest voxels, 0 outside the volume), up to float rounding: coordinates
are float64 here, float32 in ``grid_sample``.

Numba is optional: :func:`available` says whether it imports; callers fall back to the torch path otherwise.
"""

from __future__ import annotations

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

    @njit(inline="always", fastmath=True, boundscheck=False)
    def _trilinear(flat, sx, sy, fx, fy, fz, X, Y, Z):  # pragma: no cover - compiled
        # (fx, fy, fz): fractional index into the unpadded (X, Y, Z) volume; ``flat``: the volume padded by one
        # voxel, raveled (C order, strides sx, sy, 1). A point at or beyond one voxel outside has all eight
        # neighbours outside: 0, as grid_sample's zero padding.
        if not (-1.0 < fx < X and -1.0 < fy < Y and -1.0 < fz < Z):
            return np.float32(0.0)
        return _trilinear_inside(flat, sx, sy, fx, fy, fz)

    @njit(inline="always", fastmath=True, boundscheck=False)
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

    @njit(parallel=True, fastmath=True, cache=True, boundscheck=False)
    def _cuboid_images(
        vol, shape, A, b, ax, ay, az, centres, inside, out_x, out_y, out_z
    ):  # pragma: no cover - compiled
        # vol: padded (X+2, Y+2, Z+2) float32; shape: (X, Y, Z); A (N, 3, 3), b (N, 3): voxel index = A p + b for a
        # grasp-frame point p; ax, ay, az: the cuboid's sample coordinates; centres (3, 3): per axis (first,
        # second, weight) of the centre plane. Outputs (N, 3, ., .) float32: [centre, mean, diff] collapsing x
        # (ny, nz), y (nx, nz), z (nx, ny).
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
            out_x[n, 0] = ix[0]
            out_x[n, 1] = ix[1] / nx
            out_x[n, 2] = ix[2] / nx
            out_y[n, 0] = iy[0]
            out_y[n, 1] = iy[1] / ny
            out_y[n, 2] = iy[2] / ny
            out_z[n, 0] = iz[0]
            out_z[n, 1] = iz[1] / nz
            out_z[n, 2] = iz[2] / nz


def cuboid_images(
    padded: np.ndarray,
    shape: tuple[int, int, int],
    A: np.ndarray,
    b: np.ndarray,
    axes: list[np.ndarray],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unresized projection images of N grasps' cuboids: (N, 3, ny, nz), (N, 3, nx, nz), (N, 3, nx, ny) float32.

    ``padded``: :func:`pad_volume` of the (X, Y, Z) = ``shape`` volume; ``A`` (N, 3, 3) and ``b`` (N, 3): voxel
    index ``A p + b`` of the grasp-frame point p; ``axes``: the cuboid's sample coordinates along x, y, z.
    """
    if numba is None:  # pragma: no cover
        raise RuntimeError("numba is not installed; use FeatureExtractor(..., backend='torch')")
    ax, ay, az = (np.ascontiguousarray(a, dtype=np.float64) for a in axes)
    nx, ny, nz = len(ax), len(ay), len(az)
    N = len(A)
    out_x = np.empty((N, 3, ny, nz), dtype=np.float32)
    out_y = np.empty((N, 3, nx, nz), dtype=np.float32)
    out_z = np.empty((N, 3, nx, ny), dtype=np.float32)
    centres = np.array([centre_weights(n) for n in (nx, ny, nz)], dtype=np.float64)
    # The cuboid's samples are inside its eight corner samples' hull, and the volume's test region is convex:
    # a cuboid whose corners pass (with a margin for rounding) needs no per-sample test.
    corners = np.stack(np.meshgrid([ax[0], ax[-1]], [ay[0], ay[-1]], [az[0], az[-1]], indexing="ij"), -1).reshape(-1, 3)
    idx = np.einsum("nij,kj->nki", np.asarray(A, dtype=np.float64), corners) + np.asarray(b, np.float64)[:, None]
    inside = np.all((idx > -1.0 + 1e-6) & (idx < np.asarray(shape, dtype=np.float64) - 1e-6), axis=(1, 2))
    _cuboid_images(
        padded,
        np.asarray(shape, dtype=np.int64),
        np.ascontiguousarray(A, dtype=np.float64),
        np.ascontiguousarray(b, dtype=np.float64),
        ax,
        ay,
        az,
        centres,
        inside,
        out_x,
        out_y,
        out_z,
    )
    return out_x, out_y, out_z
