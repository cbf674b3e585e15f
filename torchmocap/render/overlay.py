"""Overlay images: the projected model over the foreground masks, all cameras tiled.

Colours: foreground only = grey, model only = red, both = white; so a good fit is a white
silhouette with thin grey/red seams, and a lost limb shows as a red limb beside a grey one.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np


def overlay_tile(foreground: list[np.ndarray], model: list[np.ndarray], labels: list[str] | None = None,
                 caption: str | None = None) -> np.ndarray:
    """BGR uint8 image: one panel per camera side by side (panels padded to the tallest)."""
    H = max(m.shape[0] for m in foreground)
    panels = []
    for c, (fg, md) in enumerate(zip(foreground, model)):
        h, w = fg.shape
        img = np.zeros((H, w, 3), np.uint8)
        both = fg & md
        img[:h][fg & ~md] = (128, 128, 128)
        img[:h][md & ~fg] = (40, 40, 230)
        img[:h][both] = (255, 255, 255)
        if labels is not None:
            cv2.putText(img, labels[c], (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 200, 255), 1, cv2.LINE_AA)
        panels.append(img)
        panels.append(np.full((H, 2, 3), 60, np.uint8))
    tile = np.concatenate(panels[:-1], 1)
    if caption:
        cv2.putText(tile, caption, (4, H - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 255, 0), 1, cv2.LINE_AA)
    return tile


class OverlayVideo:
    """MP4 writer for overlay tiles (opened on the first frame, which fixes the size)."""

    def __init__(self, path: str | Path, fps: float):
        self.path = Path(path)
        self.fps = float(fps)
        self._writer = None

    def write(self, tile: np.ndarray) -> None:
        if self._writer is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            h, w = tile.shape[:2]
            self._writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h))
            if not self._writer.isOpened():
                raise OSError(f"could not open video {self.path} for writing")
        self._writer.write(tile)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None
