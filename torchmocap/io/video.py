"""Synchronised multi-camera input: video files or image folders, per-camera frame offsets,
frame ranges and resolution scaling (track at a lower resolution than the footage)."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError

IMAGE_TYPES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


class FrameSource:
    """One camera's frames: a video file or a folder of images (sorted by name).

    ``offset``: frames of this camera to skip so that its frame ``offset + i`` is the rig's
    frame i; ``scale``: resize factor applied to every frame (0 < scale <= 1 typically).
    """

    def __init__(self, path: str | Path, offset: int = 0, scale: float = 1.0):
        self.path = Path(path)
        if not self.path.exists():
            raise FileNotFoundError(f"camera input {self.path} not found")
        if offset < 0:
            raise InputError(f"{self.path}: frame offset must be >= 0, got {offset}")
        if not scale > 0:
            raise InputError(f"{self.path}: scale must be positive, got {scale}")
        self.offset, self.scale = int(offset), float(scale)
        if self.path.is_dir():
            self.files = sorted(f for f in self.path.iterdir() if f.suffix.lower() in IMAGE_TYPES)
            total = len(self.files)
            first = cv2.imread(str(self.files[0])) if self.files else None
            size = None if first is None else (first.shape[1], first.shape[0])
        else:
            self.files = None
            cap = cv2.VideoCapture(str(self.path))
            if not cap.isOpened():
                raise InputError(f"{self.path}: OpenCV cannot open this video")
            total = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
            ok, first = cap.read()
            cap.release()
            size = (first.shape[1], first.shape[0]) if ok else None
        if size is None:
            raise InputError(f"{self.path}: no readable frames")
        self.native_size = size
        self.size = (max(1, round(size[0] * self.scale)), max(1, round(size[1] * self.scale)))
        self.frames = total - self.offset
        if self.frames <= 0:
            raise InputError(f"{self.path}: offset {offset} is past its {total} frames")

    def read(self, start: int = 0, stop: int | None = None):
        """Yield BGR frames ``start..stop-1`` of the rig's numbering (after the offset, scaled)."""
        stop = self.frames if stop is None else min(stop, self.frames)
        if self.files is not None:
            for f in self.files[self.offset + start:self.offset + stop]:
                img = cv2.imread(str(f))
                if img is None:
                    raise InputError(f"{f}: not a readable image")
                yield self._scaled(img, f)
            return
        cap = cv2.VideoCapture(str(self.path))
        try:
            for _ in range(self.offset + start):          # sequential skip: seeking is codec-dependent
                if not cap.grab():
                    raise InputError(f"{self.path}: ended before frame {self.offset + start}")
            for i in range(start, stop):
                ok, img = cap.read()
                if not ok:
                    raise InputError(f"{self.path}: could not decode frame {self.offset + i}")
                yield self._scaled(img, f"{self.path} frame {self.offset + i}")
        finally:
            cap.release()

    def _scaled(self, img: np.ndarray, where) -> np.ndarray:
        if (img.shape[1], img.shape[0]) != self.native_size:
            raise InputError(f"{where}: frame is {img.shape[1]}x{img.shape[0]}, the first frame was "
                             f"{self.native_size[0]}x{self.native_size[1]}")
        if self.scale == 1.0:
            return img
        return cv2.resize(img, self.size, interpolation=cv2.INTER_AREA)


def open_sources(paths: list, offsets: list[int] | None = None, scale: float = 1.0) -> list[FrameSource]:
    """One :class:`FrameSource` per camera; ``offsets`` one per camera (default 0)."""
    offsets = [0] * len(paths) if offsets is None else list(offsets)
    if len(offsets) != len(paths):
        raise InputError(f"{len(paths)} camera inputs but {len(offsets)} frame offsets")
    return [FrameSource(p, o, scale) for p, o in zip(paths, offsets)]
