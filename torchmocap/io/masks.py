"""Tracking input without ground truth: a folder of calibrated cameras and per-camera
foreground masks, in the scene layout minus ``scene.json`` and ``ground_truth.npz``::

    cameras.toml              calibration (aniposelib / Pose2Sim TOML); camera names = folders
    masks/<cam>/NNNNNN.png    foreground masks, frames numbered from 0
    blocking/<cam>.png        optional static blocking layers I_B (255 = use the pixel)
    images/<cam>/NNNNNN.png   optional colour frames (``segment`` writes them), for the
                              appearance model of ``track --environment``

:func:`open_dataset` opens either this or a synthetic scene (:mod:`.scene`) and checks that
cameras and masks agree before any tracking starts.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..cameras.camera import Camera
from ..errors import FormatError, InputError
from .calibration import read_toml_calibration
from .scene import SceneData, frame_name, read_image, read_mask, read_scene


@dataclass
class MaskDataset:
    """Cameras and foreground masks (no ground truth)."""

    root: Path
    cameras: list[Camera]
    frames: int
    fps: float
    has_blocking: bool

    def __len__(self) -> int:
        return self.frames

    def foreground(self, t: int) -> list[np.ndarray]:
        if not 0 <= t < self.frames:
            raise IndexError(f"{self.root}: frame {t} outside 0..{self.frames - 1}")
        return [read_mask(self.root / "masks" / c.name / frame_name(t), c.size) for c in self.cameras]

    def images(self, t: int) -> list[np.ndarray] | None:
        """The colour frames (RGB) of frame t, or None if the folder has no images/."""
        if not (self.root / "images").is_dir():
            return None
        if not 0 <= t < self.frames:
            raise IndexError(f"{self.root}: frame {t} outside 0..{self.frames - 1}")
        return [read_image(self.root / "images" / c.name / frame_name(t), c.size) for c in self.cameras]

    def blocking(self) -> list[np.ndarray] | None:
        if not self.has_blocking:
            return None
        return [read_mask(self.root / "blocking" / f"{c.name}.png", c.size) for c in self.cameras]


def read_mask_folder(root: str | Path, fps: float) -> MaskDataset:
    """Open a mask folder; raises :class:`FormatError` if cameras and masks disagree in count,
    a camera lacks frames the others have, or frames are not numbered 0..T-1."""
    root = Path(root)
    cams_path = root / "cameras.toml"
    if not cams_path.exists():
        raise FormatError(cams_path, "missing camera calibration (a mask folder needs cameras.toml)")
    cameras = read_toml_calibration(cams_path)
    mask_root = root / "masks"
    if not mask_root.is_dir():
        raise FormatError(mask_root, "missing masks folder (masks/<camera>/NNNNNN.png)")
    folders = sorted(p.name for p in mask_root.iterdir() if p.is_dir())
    names = [c.name for c in cameras]
    if sorted(names) != folders:
        raise FormatError(mask_root, f"the calibration has cameras {names} but the mask folders are {folders}")
    counts = {}
    for c in cameras:
        files = sorted(p.name for p in (mask_root / c.name).glob("*.png"))
        expected = [frame_name(t) for t in range(len(files))]
        if files != expected:
            missing = sorted(set(frame_name(t) for t in range(len(files) + 1)) - set(files))
            raise FormatError(mask_root / c.name, f"frames must be numbered 000000.png upwards without "
                              f"gaps; first missing: {missing[0] if missing else '?'}")
        counts[c.name] = len(files)
    if len(set(counts.values())) != 1:
        raise FormatError(mask_root, f"cameras have different frame counts: {counts}")
    frames = next(iter(counts.values()))
    if frames == 0:
        raise FormatError(mask_root, "no mask images")
    for c in cameras:                        # sizes: the first frame of every camera
        read_mask(mask_root / c.name / frame_name(0), c.size)
    block = root / "blocking"
    has_blocking = block.is_dir()
    if has_blocking:
        for c in cameras:
            read_mask(block / f"{c.name}.png", c.size)
    if not fps > 0:
        raise InputError(f"frame rate must be positive, got {fps}")
    return MaskDataset(root, cameras, frames, float(fps), has_blocking)


def open_dataset(root: str | Path, fps: float | None = None) -> SceneData | MaskDataset:
    """A synthetic scene (``scene.json`` present) or a mask folder (``fps`` needed, default 25)."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"dataset folder {root} not found")
    if (root / "scene.json").exists():
        return read_scene(root)
    return read_mask_folder(root, 25.0 if fps is None else fps)
