"""Sub-pixel image shifts by frequency-domain phase ramps (Jeon et al., CVPR 2015, sec. 3.1).

A band-limited image sampled on a grid is shifted exactly by multiplying its spectrum by a linear phase:
``I(x + dx, y + dy) <-> F(kx, ky) exp(2 pi i (kx dx + ky dy))`` (k in cycles per sample). Two details make the
result a faithful sub-pixel shift rather than a circular one:

* the image is reflect-padded by ``pad`` pixels (to an FFT-friendly size) so its periodic extension has no jump
  at the borders (a jump would ring across the whole image);
* for even sizes the Nyquist row/column is zeroed: its phase under a fractional shift is ambiguous (it would make
  the result complex), and zeroing it keeps the shifted image real and the spectrum Hermitian.

On CPU the FFTs run in ``ducc0.fft`` (the successor of scipy's pocketfft by the same author; with its
``allow_overwriting_input`` and ``out`` options an inverse real 2-D transform of 3 x 336^2 took 0.49 ms against
scipy's 1.1-1.3 ms here, which copies its input first); on other torch devices (CUDA) in ``torch.fft``. Everything
is float32 / complex64.
"""

from __future__ import annotations

import os

import ducc0
import numpy as np
import torch


def padded_size(n: int, pad: int) -> int:
    """Smallest FFT-friendly length >= n + 2 * pad: factors 2, 3, 5, 7, 11 (``ducc0.fft.good_size``).

    Not scipy's real-transform rule (2, 3, 5 only): for 320 px and pad 8 that gives 360 instead of 336, and the
    inverse transform of 3 x 360^2 took 0.72 ms against 0.45 ms for 3 x 336^2 here (ducc0, 2 threads).
    """
    return int(ducc0.fft.good_size(n + 2 * pad))


def workers() -> int:
    """Threads for the CPU FFTs: torch's thread setting, at most the CPU count."""
    return max(1, min(torch.get_num_threads(), os.cpu_count() or 1))


def rfft2(x: torch.Tensor) -> torch.Tensor:
    """Real 2-D FFT over the last two axes (complex64), ducc0 on CPU, torch elsewhere."""
    if x.device.type == "cpu":
        return torch.from_numpy(ducc0.fft.r2c(x.numpy(), axes=(-2, -1), forward=True, nthreads=workers()))
    return torch.fft.rfft2(x)


def irfft2(X: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Inverse of :func:`rfft2` to real images of ``size`` = (Hp, Wp)."""
    if X.device.type == "cpu":
        return torch.from_numpy(irfft2_cpu(X.numpy(), size))
    return torch.fft.irfft2(X, s=size)


def irfft2_cpu(
    X: np.ndarray, size: tuple[int, int], *, out: np.ndarray | None = None, overwrite_input: bool = False
) -> np.ndarray:
    """Inverse real 2-D FFT (numpy, 1/N normalised) of (..., Hp, Wp // 2 + 1) complex64 spectra to ``size``.

    ``out`` (float32, (..., Hp, Wp)) is written in place when given (a reused buffer saves the page faults of a
    fresh array per call); ``overwrite_input`` lets the transform use ``X`` as scratch (about 1.8x faster).
    """
    Hp, Wp = size
    if X.shape[-2] != Hp or X.shape[-1] != Wp // 2 + 1:
        raise ValueError(f"spectra of shape {X.shape} do not match the output size {size}")
    return ducc0.fft.c2r(
        X,
        axes=(-2, -1),
        lastsize=Wp,
        forward=False,
        inorm=2,
        out=out,
        nthreads=workers(),
        allow_overwriting_input=overwrite_input,
    )


def _reflect_margins(H: int, W: int, pad: int) -> tuple[int, int, int, int]:
    """(top, bottom, left, right) margins that reflect-pad (H, W) images to the FFT-friendly padded size."""
    top, left = pad, pad
    bottom, right = padded_size(H, pad) - H - top, padded_size(W, pad) - W - left
    if max(top, left, bottom, right) >= min(H, W):
        raise ValueError(f"pad {pad} too large for {H}x{W} images")
    return top, bottom, left, right


def pad_images(images: torch.Tensor, pad: int) -> tuple[torch.Tensor, int, int]:
    """Reflect-pad (..., H, W) images to FFT-friendly (Hp, Wp); returns (padded, top, left) offsets."""
    *lead, H, W = images.shape
    top, bottom, left, right = _reflect_margins(H, W, pad)
    Hp, Wp = H + top + bottom, W + left + right
    flat = images.reshape(-1, 1, H, W)
    out = torch.nn.functional.pad(flat, (left, right, top, bottom), mode="reflect")
    return out.reshape(*lead, Hp, Wp), top, left


def pad_subapertures(views: np.ndarray, keep: list[int], pad: int) -> tuple[np.ndarray, int, int]:
    """(A, 3, Hp, Wp) float32 reflect-padded sub-apertures ``keep`` of (g, g, H, W, 3) views, built in place.

    The same result as :func:`pad_images` of the channel-first views, with one strided copy into the padded array
    (the borders are mirrored in place) instead of a transposed copy, a gather and a padded copy.
    """
    g, _, H, W, C = views.shape
    top, bottom, left, right = _reflect_margins(H, W, pad)
    Hp, Wp = H + top + bottom, W + left + right
    flat = views.reshape(g * g, H, W, C)
    out = np.empty((len(keep), C, Hp, Wp), dtype=np.float32)
    for m, i in enumerate(keep):  # per view: the copy stays in cache
        out[m, :, top : top + H, left : left + W] = flat[i].transpose(2, 0, 1)
    rows = np.r_[np.arange(2 * top, top, -1), np.arange(top + H - 2, top + H - 2 - bottom, -1)]
    out[:, :, np.r_[0:top, top + H : Hp], left : left + W] = out[:, :, rows, left : left + W]
    cols = np.r_[np.arange(2 * left, left, -1), np.arange(left + W - 2, left + W - 2 - right, -1)]
    out[:, :, :, np.r_[0:left, left + W : Wp]] = out[:, :, :, cols]
    return out, top, left


def frequencies(Hp: int, Wp: int, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """(Hp,) row and (Wp // 2 + 1,) column frequencies in cycles per sample (float64 for exact phases)."""
    ky = torch.fft.fftfreq(Hp, dtype=torch.float64, device=device)
    kx = torch.fft.rfftfreq(Wp, dtype=torch.float64, device=device)
    return ky, kx


def spectra(padded: torch.Tensor) -> torch.Tensor:
    """rfft2 of padded (..., Hp, Wp) float32 images with the Nyquist row/column zeroed (complex64)."""
    Hp, Wp = padded.shape[-2:]
    X = rfft2(padded.contiguous())
    if Hp % 2 == 0:
        X[..., Hp // 2, :] = 0
    if Wp % 2 == 0:
        X[..., :, Wp // 2] = 0
    return X


def phase_ramps(dx: torch.Tensor, dy: torch.Tensor, Hp: int, Wp: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Separable phase ramps of shifts ``dx``, ``dy`` (any equal shape S, pixels).

    Returns ``ey`` (*S, Hp, 1) and ``ex`` (*S, 1, Wp // 2 + 1) complex64 with ``ey * ex`` the ramp of
    ``I(x + dx, y + dy)``.
    """
    ky, kx = frequencies(Hp, Wp, dx.device)
    two_pi = 2.0 * np.pi
    ey = torch.polar(torch.ones((), dtype=torch.float64, device=dx.device), two_pi * dy.double()[..., None] * ky)
    ex = torch.polar(torch.ones((), dtype=torch.float64, device=dx.device), two_pi * dx.double()[..., None] * kx)
    return ey.to(torch.complex64)[..., :, None], ex.to(torch.complex64)[..., None, :]


def subpixel_shift(image: np.ndarray, dx: float, dy: float, *, pad: int = 8) -> np.ndarray:
    """``I(x + dx, y + dy)`` of a (..., H, W) image by phase shift (a convenience for tests and users)."""
    t = torch.as_tensor(np.ascontiguousarray(image, dtype=np.float32))
    H, W = t.shape[-2:]
    padded, top, left = pad_images(t, pad)
    Hp, Wp = padded.shape[-2:]
    ey, ex = phase_ramps(torch.tensor(float(dx)), torch.tensor(float(dy)), Hp, Wp)
    out = irfft2(spectra(padded) * (ey * ex), (Hp, Wp))
    return out[..., top : top + H, left : left + W].numpy().copy()
