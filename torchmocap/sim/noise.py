"""Segmentation noise for synthetic foreground masks (every control is off by default).

Real foreground-background segmentation (thesis 4.3, 5.2) has ragged boundaries, holes where
clothing resembles the background, spurious blobs, and shadows on the floor next to the feet.
:class:`SegmentationNoise` imitates each of these on a perfect silhouette.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class SegmentationNoise:
    """Noise applied to each camera's foreground mask, per frame.

    jitter_px: standard deviation (px) of a smooth random displacement of the silhouette
        boundary (0 = off).
    holes: mean number of holes punched into the silhouette per mask (Poisson).
    hole_px: typical hole radius (px).
    blobs: mean number of spurious foreground blobs per mask (Poisson), anywhere in the image.
    blob_px: typical blob radius (px).
    shadows: draw a shadow-like region on the floor around each foot (see
        :func:`torchmocap.sim.scene.foot_shadow_polygons`).
    """

    jitter_px: float = 0.0
    holes: float = 0.0
    hole_px: float = 4.0
    blobs: float = 0.0
    blob_px: float = 6.0
    shadows: bool = False

    def __post_init__(self):
        for name in ("jitter_px", "holes", "hole_px", "blobs", "blob_px"):
            if getattr(self, name) < 0:
                raise InputError(f"segmentation noise {name} must be >= 0, got {getattr(self, name)}")

    @property
    def active(self) -> bool:
        return bool(self.jitter_px or self.holes or self.blobs or self.shadows)

    def apply(self, mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noisy copy of one ``(H, W)`` bool mask (shadows are added by the scene, which knows
        where the feet are)."""
        out = mask.copy()
        H, W = out.shape
        if self.jitter_px > 0:
            inside = cv2.distanceTransform(out.astype(np.uint8), cv2.DIST_L2, 3)
            outside = cv2.distanceTransform((~out).astype(np.uint8), cv2.DIST_L2, 3)
            signed = inside - outside                      # > 0 inside, < 0 outside
            field = rng.standard_normal((H, W)).astype(np.float32)
            sigma = max(2.0, 3.0 * self.jitter_px)
            field = cv2.GaussianBlur(field, (0, 0), sigma)
            field *= self.jitter_px / max(float(field.std()), 1e-6)
            out = signed + field > 0.5
        img = out.astype(np.uint8)
        if self.holes > 0 and out.any():
            ys, xs = np.nonzero(out)
            for _ in range(rng.poisson(self.holes)):
                i = rng.integers(len(xs))
                _ellipse(img, xs[i], ys[i], self.hole_px, rng, 0)
        for _ in range(rng.poisson(self.blobs) if self.blobs > 0 else 0):
            _ellipse(img, rng.integers(W), rng.integers(H), self.blob_px, rng, 1)
        return img.astype(bool)


def _ellipse(img: np.ndarray, x: int, y: int, size: float, rng: np.random.Generator, value: int):
    """Draw a random filled ellipse of about ``size`` px radius at (x, y) into a uint8 image."""
    axes = (max(1, int(round(size * rng.uniform(0.5, 1.5)))), max(1, int(round(size * rng.uniform(0.5, 1.5)))))
    cv2.ellipse(img, (int(x), int(y)), axes, float(rng.uniform(0, 180)), 0, 360, value, -1)
