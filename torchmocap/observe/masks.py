"""Per-frame foreground observation: foreground masks I_F and blocking layers I_B (thesis 4.3,
5.2), preprocessed once per frame into what the rasterisers need.

Blocking (eqs 5.5, 5.6): pixels where ``I_B`` is 0 are removed from both the foreground and
every projection before the shape error is counted.  The fast kernel reads the masks
bit-packed, 64 pixels per uint64 word (bit j of word w is column 64 w + j); packing is O(image
area) once per frame, never per particle.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

from ..errors import InputError


def _as_mask_stack(name: str, masks, sizes: np.ndarray) -> list[np.ndarray]:
    """A list of C boolean ``(H, W)`` arrays checked against the camera sizes ``(C, 2)``."""
    if isinstance(masks, (np.ndarray, torch.Tensor)) and np.ndim(masks) == 2:
        masks = [masks]
    masks = [m.detach().cpu().numpy() if isinstance(m, torch.Tensor) else np.asarray(m) for m in masks]
    if len(masks) != len(sizes):
        raise InputError(f"{name}: got {len(masks)} masks for {len(sizes)} cameras")
    out = []
    for c, (m, (w, h)) in enumerate(zip(masks, sizes)):
        if m.shape != (h, w):
            raise InputError(f"{name}[{c}]: mask has shape {m.shape}, camera {c} images are "
                             f"{h} rows x {w} columns")
        out.append(m.astype(bool))
    return out


def pack_rows(masks: np.ndarray) -> np.ndarray:
    """Bit-pack ``(..., H, W)`` bool masks into ``(..., H, ceil(W / 64))`` uint64 words."""
    *lead, H, W = masks.shape
    nw = (W + 63) // 64
    padded = np.zeros((*lead, H, nw * 64), bool)
    padded[..., :W] = masks
    return np.packbits(padded, axis=-1, bitorder="little").view("<u8").astype(np.uint64, copy=False)


def unpack_rows(bits: np.ndarray, width: int) -> np.ndarray:
    """Inverse of :func:`pack_rows`: ``(..., H, words)`` uint64 -> ``(..., H, width)`` bool."""
    b = np.ascontiguousarray(bits).view(np.uint8)
    return np.unpackbits(b, axis=-1, bitorder="little")[..., :width].astype(bool)


@dataclass(frozen=True)
class ForegroundObservation:
    """Foreground (and blocking) masks of C cameras for one frame.

    foreground: C boolean ``(H_c, W_c)`` masks I_F; blocking: C masks I_B (True = use the pixel)
    or None.  ``bits_fb``/``bits_b``: ``(C, H_max, words)`` uint64 bit-packed AND(I_F, I_B) and
    I_B (zero padded); ``n_foreground``: ``(C,)`` COUNT(AND(I_F, I_B)).
    """

    foreground: list[np.ndarray]
    blocking: list[np.ndarray] | None
    sizes: np.ndarray
    bits_fb: np.ndarray
    bits_b: np.ndarray
    n_foreground: np.ndarray

    @classmethod
    def build(cls, sizes, foreground, blocking=None) -> "ForegroundObservation":
        """``sizes``: ``(C, 2)`` (width, height) per camera; masks as C arrays ``(H, W)``."""
        sizes = np.asarray(sizes, dtype=np.int64).reshape(-1, 2)
        fg = _as_mask_stack("foreground", foreground, sizes)
        bl = None if blocking is None else _as_mask_stack("blocking", blocking, sizes)
        Hm, Wm = int(sizes[:, 1].max()), int(sizes[:, 0].max())
        fb = np.zeros((len(sizes), Hm, Wm), bool)
        b = np.zeros((len(sizes), Hm, Wm), bool)
        for c, (w, h) in enumerate(sizes):
            b[c, :h, :w] = True if bl is None else bl[c]
            fb[c, :h, :w] = fg[c] & b[c, :h, :w]
        n_fg = fb.reshape(len(sizes), -1).sum(1).astype(np.int64)
        return cls(fg, bl, sizes, pack_rows(fb), pack_rows(b), n_fg)


def resize_masks(masks, sizes) -> list[np.ndarray]:
    """Boolean masks resized to ``sizes (C, 2)`` (width, height): a pixel is set where at least
    half of the area it covers is (area averaging, as for scoring at a lower resolution)."""
    return [cv2.resize(np.asarray(m, np.float32), (int(w), int(h)), interpolation=cv2.INTER_AREA) >= 0.5
            for m, (w, h) in zip(masks, sizes)]


def thick_residual(obs: ForegroundObservation, model: np.ndarray, width: int) -> int:
    """The largest area (pixels, over cameras) of the mismatch between a pose's projection
    ``model (C, H_max, W_max)`` bool (:meth:`~torchmocap.render.silhouette.SilhouetteRenderer.render`)
    and the foreground that is at least ``width`` px thick: foreground the model leaves
    uncovered, or model outside the foreground, where not blocked, each opened by a ``width``
    px disc.  A good fit leaves thin seams along the outline, which the opening removes; a lost
    limb leaves a limb-wide region (its true place uncovered, or the model's limb on background)."""
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (int(width), int(width)))
    worst = 0
    for c, (w, h) in enumerate(obs.sizes):
        fg = obs.foreground[c]
        md = model[c, :h, :w]
        use = np.ones_like(fg) if obs.blocking is None else obs.blocking[c]
        for r in (fg & ~md & use, md & ~fg & use):
            worst = max(worst, int(cv2.morphologyEx(r.astype(np.uint8), cv2.MORPH_OPEN, disc).sum()))
    return worst
