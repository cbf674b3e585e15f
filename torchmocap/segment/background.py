"""Background models for foreground segmentation (thesis 5: the codebook model of Kim et al.;
OpenCV's MOG2 subtractor as the alternative), shadow suppression and mask clean-up.

(OpenCV's KNN subtractor is not offered: with learning switched off after training it lost
half of a moving box in our synthetic test, ``tests/test_segment.py``.)

Codebook (Kim, Chalidabhongse, Harwood, Davis 2005), vectorised over pixels with at most ``K``
codewords per pixel.  A codeword holds a colour v (running mean), the brightness range
[I_min, I_max] it was seen with, its frequency f and its maximum negative run-length lambda (the
longest time it was not seen).  A pixel x matches a codeword when

    colordist(x, v) = sqrt(|x|^2 - <x, v>^2 / |v|^2) <= eps   and
    alpha I_max <= |x| <= min(beta I_max, I_min / alpha)

Training updates the first matching codeword or adds one (replacing the stalest when all K are
taken); afterwards codewords with lambda > N / 2 (not part of the background for half the
training) are dropped.  A pixel matching no codeword is foreground.

Shadows (optional): a foreground pixel whose colour is its most frequent codeword's colour
scaled by a factor in [shadow_low, shadow_high] (darker, same chromaticity within
``shadow_chroma``) is background: cast shadows darken the floor without changing its hue.
"""
from __future__ import annotations

import cv2
import numpy as np

from ..errors import InputError

METHODS = ("codebook", "mog2")


class BackgroundModel:
    """Learns from background frames (``partial_fit`` each, then ``finish``); ``apply(frame)``
    gives the ``(H, W)`` bool foreground of a BGR frame."""

    def fit(self, frames):
        for fr in frames:
            self.partial_fit(fr)
        return self.finish()


class CodebookBackground(BackgroundModel):
    """Per-pixel codebook background model (see the module docstring)."""

    def __init__(self, K: int = 4, eps_train: float = 10.0, eps_detect: float = 15.0, alpha: float = 0.6,
                 beta: float = 1.25, shadows: bool = True, shadow_low: float = 0.4, shadow_high: float = 0.9,
                 shadow_chroma: float = 0.08):
        if not (0 < alpha < 1 < beta):
            raise InputError(f"codebook needs 0 < alpha < 1 < beta, got alpha={alpha}, beta={beta}")
        self.K, self.eps_train, self.eps_detect = int(K), float(eps_train), float(eps_detect)
        self.alpha, self.beta = float(alpha), float(beta)
        self.shadows = shadows
        self.shadow_low, self.shadow_high, self.shadow_chroma = shadow_low, shadow_high, shadow_chroma
        self.n = 0

    def _match(self, x: np.ndarray, eps: float) -> np.ndarray:
        """``(H, W, K)`` bool: codewords matching the frame ``x (H, W, 3)`` float32."""
        v = self.v
        xx = (x * x).sum(-1)[..., None]                               # |x|^2
        vv = (v * v).sum(-1) + 1e-6
        xv = (x[:, :, None, :] * v).sum(-1)
        dist = np.sqrt(np.maximum(xx - xv * xv / vv, 0.0))
        bright = np.sqrt(xx)
        lo = self.alpha * self.imax
        hi = np.minimum(self.beta * self.imax, self.imin / self.alpha)
        return self.used & (dist <= eps) & (bright >= lo) & (bright <= hi)

    def partial_fit(self, frame: np.ndarray, ignore: np.ndarray | None = None) -> "CodebookBackground":
        """Learn from one frame (BGR uint8).  Pixels where ``ignore (H, W)`` is set are not
        background in this frame (the subject is there) and are skipped: each pixel's clock
        counts only the frames it learned from, and the temporal filter of :meth:`finish` is
        relative to that count."""
        x = frame.astype(np.float32)
        H, W = x.shape[:2]
        if self.n == 0:
            self.v = np.zeros((H, W, self.K, 3), np.float32)
            self.imin, self.imax = np.zeros((H, W, self.K), np.float32), np.zeros((H, W, self.K), np.float32)
            self.f, self.lam, self.p, self.q = (np.zeros((H, W, self.K), np.int32) for _ in range(4))
            self.used = np.zeros((H, W, self.K), bool)
            self.seen = np.zeros((H, W), np.int32)
        elif x.shape[:2] != self.v.shape[:2]:
            raise InputError(f"frame is {W}x{H}, the model was started with "
                             f"{self.v.shape[1]}x{self.v.shape[0]}")
        if ignore is not None and np.shape(ignore) != (H, W):
            raise InputError(f"the ignore mask is {np.shape(ignore)[1]}x{np.shape(ignore)[0]}, the frame {W}x{H}")
        self.n += 1
        learn = np.ones((H, W), bool) if ignore is None else ~np.asarray(ignore, bool)
        self.seen += learn
        clock = self.seen
        bright = np.sqrt((x * x).sum(-1))
        m = self._match(x, self.eps_train)
        hit = m.any(-1)
        k = np.where(hit, m.argmax(-1), -1)
        # update matched codewords
        r, c = np.nonzero(hit & learn)
        kk = k[r, c]
        t = clock[r, c]
        f = self.f[r, c, kk].astype(np.float32)[:, None]
        self.v[r, c, kk] = (f * self.v[r, c, kk] + x[r, c]) / (f + 1)
        self.imin[r, c, kk] = np.minimum(self.imin[r, c, kk], bright[r, c])
        self.imax[r, c, kk] = np.maximum(self.imax[r, c, kk], bright[r, c])
        self.f[r, c, kk] += 1
        self.lam[r, c, kk] = np.maximum(self.lam[r, c, kk], t - self.q[r, c, kk])
        self.q[r, c, kk] = t
        # new codewords: a free slot, else the stalest one
        r, c = np.nonzero(~hit & learn)
        t = clock[r, c]
        free = ~self.used[r, c]
        stale = np.where(self.used[r, c], self.lam[r, c] + (t[:, None] - self.q[r, c]), -1)
        kk = np.where(free.any(-1), free.argmax(-1), stale.argmax(-1))
        self.v[r, c, kk] = x[r, c]
        self.imin[r, c, kk] = self.imax[r, c, kk] = bright[r, c]
        self.f[r, c, kk] = 1
        self.lam[r, c, kk] = t - 1
        self.p[r, c, kk] = self.q[r, c, kk] = t
        self.used[r, c, kk] = True
        return self

    def finish(self) -> "CodebookBackground":
        """Temporal filtering after training: drop codewords absent for more than half of it."""
        if self.n == 0:
            raise InputError("the codebook saw no background frames")
        clock = self.seen[..., None]
        lam = np.maximum(self.lam, clock - self.q + self.p - 1)
        self.used &= lam <= clock // 2
        self.f[~self.used] = 0
        return self

    def apply(self, frame: np.ndarray) -> np.ndarray:
        """``(H, W)`` bool foreground of one frame."""
        if self.n == 0:
            raise InputError("the codebook background model is not trained")
        x = frame.astype(np.float32)
        fg = ~self._match(x, self.eps_detect).any(-1)
        if self.shadows and fg.any():
            best = self.f.argmax(-1)
            v = np.take_along_axis(self.v, best[..., None, None], 2)[:, :, 0]   # (H, W, 3)
            vv = (v * v).sum(-1) + 1e-6
            ratio = (x * v).sum(-1) / vv                                         # x ~ ratio * v
            resid = np.linalg.norm(x - ratio[..., None] * v, axis=-1) / np.sqrt(vv)
            shadow = (ratio >= self.shadow_low) & (ratio <= self.shadow_high) & (resid <= self.shadow_chroma)
            fg &= ~shadow
        return fg


class MOG2Background(BackgroundModel):
    """OpenCV's MOG2 subtractor (shadow detection on: shadow pixels are background); learns
    from the training frames only."""

    def __init__(self, history: int = 200, shadows: bool = True):
        self.sub = cv2.createBackgroundSubtractorMOG2(history=history, detectShadows=shadows)
        self.n = 0

    def partial_fit(self, frame: np.ndarray) -> "MOG2Background":
        self.sub.apply(frame, learningRate=-1)
        self.n += 1
        return self

    def finish(self) -> "MOG2Background":
        if self.n == 0:
            raise InputError("the background subtractor saw no background frames")
        return self

    def apply(self, frame: np.ndarray) -> np.ndarray:
        """Foreground without updating the model (the subject must not become background)."""
        return self.sub.apply(frame, learningRate=0) == 255


def make_background(method: str, **kw):
    if method == "codebook":
        return CodebookBackground(**kw)
    if method == "mog2":
        return MOG2Background(**kw)
    raise InputError(f"unknown background model {method!r}; choose one of {METHODS}")


def clean_mask(mask: np.ndarray, open_px: int = 3, close_px: int = 7, min_area: int = 50) -> np.ndarray:
    """Morphological opening (removes speckle), closing (fills small gaps) and removal of
    connected components smaller than ``min_area`` pixels."""
    m = mask.astype(np.uint8)
    if open_px > 1:
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (open_px, open_px)))
    if close_px > 1:
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (close_px, close_px)))
    if min_area > 1:
        n, lab, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
        keep = np.zeros(n, bool)
        keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_area
        m = keep[lab].astype(np.uint8)
    return m.astype(bool)
