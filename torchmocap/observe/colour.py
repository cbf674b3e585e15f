"""Fast approximate colours as HLS bitmasks (thesis 5.1.1, Fig 5.1, Table 5.1).

Each HLS channel is cut into 32 bins and a colour or a colour cluster is three 32-bit masks,
one per channel: a colour ``C`` sets the bins of its voxel, a distribution ``D`` an interval of
bins per channel (a cuboid in HLS space; hue intervals wrap around).  ``isSimilar(C, D)`` is
true when all three bitwise ANDs are non-zero.

Hue and saturation lose meaning for dark, bright or grey colours, so a test colour's hue and
saturation masks are *dilated* (circularly for hue) by amounts that depend on its luminance and
saturation bins (Fig 5.2).  The thesis gives the figure but not its numbers; the amounts here
are ours, chosen to reproduce its Table 5.1 (a bright red is not dilated; a very dark red,
L = 10, matches every hue and saturation) and to grow smoothly towards the extremes:

============================  =====  =====  =====  ======
bins from the nearest extreme  0-2    3-4    5-7    >= 8
============================  =====  =====  =====  ======
hue dilation by luminance      16     6      2      0
hue dilation by saturation     16     6      2      0      (low saturation only)
saturation dilation by lum.    31     6      2      0
============================  =====  =====  =====  ======

(a dilation of 16 hue bins or 31 saturation bins sets the whole mask).  ``luminance`` adds an
optional luminance dilation, the thesis's way to allow larger brightness differences.

Hue is OpenCV's full-range HLS hue (0-255 for 0-360 degrees); bin = value >> 3 for every
channel (Table 5.1 draws luminance 128 in bit 15, a rounding of ``value * 31 / 255`` that
leaves the top bin to the single value 255; equal-width bins are used here).
"""
from __future__ import annotations

import cv2
import numpy as np

from ..errors import InputError

BINS = 32
VOXELS = BINS ** 3
_FULL = np.uint32(0xFFFFFFFF)


def hls_bins(rgb: np.ndarray) -> np.ndarray:
    """``(..., 3)`` uint8 RGB -> ``(..., 3)`` uint8 HLS bin indices 0-31 (hue, luminance,
    saturation)."""
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8 or rgb.shape[-1] != 3:
        raise InputError(f"colours must be uint8 RGB (..., 3), got {rgb.dtype} {rgb.shape}")
    flat = rgb.reshape(-1, 1, 3)
    hls = cv2.cvtColor(flat, cv2.COLOR_RGB2HLS_FULL).reshape(rgb.shape)
    return hls >> 3


def voxel_index(bins: np.ndarray) -> np.ndarray:
    """``(..., 3)`` HLS bins -> ``(...,)`` int voxel index ``h * 1024 + l * 32 + s``."""
    b = np.asarray(bins).astype(np.int64)
    return (b[..., 0] * BINS + b[..., 1]) * BINS + b[..., 2]


def _step(distance: np.ndarray, values: tuple[int, int, int]) -> np.ndarray:
    """Dilation by the distance (in bins) from the nearest extreme of a channel."""
    a, b, c = values
    return np.select([distance <= 2, distance <= 4, distance <= 7], [a, b, c], 0)


def dilations(l_bin: np.ndarray, s_bin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hue and saturation dilation (bins each side) of test colours with luminance and
    saturation bins ``l_bin``, ``s_bin`` (the table in the module docstring)."""
    l_bin, s_bin = np.asarray(l_bin), np.asarray(s_bin)
    from_l = np.minimum(l_bin, BINS - 1 - l_bin)
    hue = np.maximum(_step(from_l, (16, 6, 2)), _step(s_bin, (16, 6, 2)))
    sat = _step(from_l, (31, 6, 2))
    return hue, sat


def interval_bits(lo: np.ndarray, hi: np.ndarray, circular: bool = False) -> np.ndarray:
    """uint32 masks with the bins ``lo..hi`` set (inclusive, element-wise).  Linear channels
    clip to 0-31; circular ones wrap, and an interval of 32 or more bins sets every bit."""
    lo, hi = np.broadcast_arrays(np.asarray(lo, np.int64), np.asarray(hi, np.int64))
    bins = np.arange(BINS, dtype=np.int64)
    if circular:
        width = hi - lo
        rel = (bins - lo[..., None]) % BINS
        on = (rel <= width[..., None]) | (width[..., None] >= BINS - 1)
    else:
        on = (bins >= lo[..., None]) & (bins <= hi[..., None])
    weights = (np.uint64(1) << bins.astype(np.uint64))
    return (on.astype(np.uint64) * weights).sum(-1).astype(np.uint32)


def colour_bits(bins: np.ndarray, luminance: int = 0) -> np.ndarray:
    """``(..., 3)`` HLS bins -> ``(..., 3)`` uint32 masks of the test colours C_HLS, dilated
    (hue, saturation by Fig 5.2; luminance by ``luminance`` bins)."""
    b = np.asarray(bins).astype(np.int64)
    dh, ds = dilations(b[..., 1], b[..., 2])
    out = np.empty(b.shape, np.uint32)
    out[..., 0] = interval_bits(b[..., 0] - dh, b[..., 0] + dh, circular=True)
    out[..., 1] = interval_bits(b[..., 1] - luminance, b[..., 1] + luminance)
    out[..., 2] = interval_bits(b[..., 2] - ds, b[..., 2] + ds)
    return out


def all_colour_bits(luminance: int = 0) -> np.ndarray:
    """``(32768, 3)`` uint32: the dilated masks of every voxel, by :func:`voxel_index`."""
    g = np.stack(np.meshgrid(np.arange(BINS), np.arange(BINS), np.arange(BINS), indexing="ij"), -1)
    return colour_bits(g.reshape(-1, 3), luminance)


def is_similar(c: np.ndarray, d: np.ndarray) -> np.ndarray:
    """isSimilar(C, D): ``(..., 3)`` uint32 masks (broadcast) -> bool, all three ANDs non-zero."""
    m = np.bitwise_and(c, d)
    return (m[..., 0] != 0) & (m[..., 1] != 0) & (m[..., 2] != 0)


def similar_lut(distributions: np.ndarray, luminance: int = 0, chunk: int = 256) -> np.ndarray:
    """``(32768,)`` bool: voxels whose dilated colour is similar to any of the ``(K, 3)``
    distribution masks (the thesis's 32^3 look-up table for the human appearance mask I_H)."""
    d = np.unique(np.asarray(distributions, np.uint32).reshape(-1, 3), axis=0)
    d = d[(d != 0).all(1)]                      # an empty channel matches nothing
    c = all_colour_bits(luminance)
    out = np.zeros(VOXELS, bool)
    for s in range(0, len(d), chunk):
        out |= is_similar(c[:, None, :], d[None, s:s + chunk, :]).any(1)
    return out


def lookup(lut: np.ndarray, rgb: np.ndarray) -> np.ndarray:
    """Apply a ``(32768,)`` look-up table to ``(..., 3)`` uint8 RGB pixels -> ``(...,)``."""
    return lut[voxel_index(hls_bins(rgb))]


def format_bits(mask: int) -> str:
    """A 32-bit mask as in Table 5.1 (most significant bit left)."""
    return format(int(mask) & int(_FULL), "032b")
