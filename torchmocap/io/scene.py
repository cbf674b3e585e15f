"""Synthetic-scene datasets on disk (written by :mod:`torchmocap.sim.scene`, read by the
tracker and the evaluation scripts).

Layout of a scene folder::

    scene.json            format, version, fps, frame count, camera names, source, options,
                          "complete" (false while frames are still being written)
    cameras.toml          calibration (aniposelib / Pose2Sim TOML)
    ground_truth.npz      poses (T, 87), joints (T, 37, 3) m, times (T,) s,
                          render_lengths (43,), render_scale, tracking_lengths (43,), tracking_scale
    masks/<cam>/NNNNNN.png    foreground masks I_F (0 / 255), one per frame and camera
    blocking/<cam>.png        static blocking layer I_B (255 = use the pixel); only with occluders or marked doors
    dynamic/<cam>/NNNNNN.png  pixels of dynamic non-human objects (ground truth); only with them
    images/<cam>/NNNNNN.png   colour camera images (RGB PNG); only for scenes rendered in colour
    ground_truth_person<k>.npz  the same for the k-th other person (k = 1, 2, ...) of a scene of
                              several people ("people" in scene.json)
    poses.csv                 the ground truth in the TUM-kitchen layout (part origins, mm)
    labels.csv                TUM-kitchen activity labels per frame; only if the scene was given some
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from ..cameras.camera import Camera
from ..errors import FormatError, InputError
from .calibration import read_toml_calibration, write_toml_calibration

FORMAT = "torchmocap-scene"
VERSION = 1


def frame_name(t: int) -> str:
    return f"{t:06d}.png"


def write_mask(path: Path, mask: np.ndarray) -> None:
    """Write a bool mask as an 8-bit PNG (0 / 255), creating folders."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), mask.astype(np.uint8) * 255):
        raise OSError(f"could not write {path}")


def read_mask(path: Path, size: tuple[int, int] | None = None) -> np.ndarray:
    """Read a mask PNG (any non-zero pixel is set); check it is ``size`` = (width, height)."""
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise FormatError(path, "missing or unreadable mask image")
    if size is not None and img.shape != (size[1], size[0]):
        raise FormatError(path, f"mask is {img.shape[1]}x{img.shape[0]}, the camera is {size[0]}x{size[1]}")
    return img > 0


def write_image(path: Path, rgb: np.ndarray) -> None:
    """Write an ``(H, W, 3)`` uint8 RGB image as PNG, creating folders."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), np.ascontiguousarray(rgb[..., ::-1])):
        raise OSError(f"could not write {path}")


def read_image(path: Path, size: tuple[int, int] | None = None) -> np.ndarray:
    """Read a colour image as ``(H, W, 3)`` uint8 RGB; check it is ``size`` = (width, height)."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise FormatError(path, "missing or unreadable colour image")
    if size is not None and img.shape[:2] != (size[1], size[0]):
        raise FormatError(path, f"image is {img.shape[1]}x{img.shape[0]}, the camera is {size[0]}x{size[1]}")
    return np.ascontiguousarray(img[..., ::-1])


def write_scene_header(root: Path, cameras: list[Camera], meta: dict) -> None:
    root.mkdir(parents=True, exist_ok=True)
    write_toml_calibration(root / "cameras.toml", cameras)
    write_scene_meta(root, meta)


def write_scene_meta(root: Path, meta: dict) -> None:
    """Write scene.json atomically (a crash never leaves a half-written file)."""
    tmp = root / "scene.json.tmp"
    tmp.write_text(json.dumps({"format": FORMAT, "version": VERSION, **meta}, indent=2) + "\n")
    tmp.replace(root / "scene.json")


def ground_truth_name(person: int = 0) -> str:
    """The ground-truth file of person ``person`` of a scene (0: the first)."""
    return "ground_truth.npz" if person == 0 else f"ground_truth_person{person}.npz"


def write_ground_truth(root: Path, person: int = 0, **arrays) -> None:
    np.savez_compressed(root / ground_truth_name(person),
                        **{k: (v.detach().cpu().numpy() if isinstance(v, torch.Tensor) else np.asarray(v))
                           for k, v in arrays.items()})


@dataclass(frozen=True)
class SceneData:
    """A scene read back from disk (masks are read per frame on demand)."""

    root: Path
    meta: dict
    cameras: list[Camera]
    poses: torch.Tensor
    joints: torch.Tensor
    times: np.ndarray
    render_lengths: torch.Tensor
    render_scale: float
    tracking_lengths: torch.Tensor
    tracking_scale: float

    @property
    def fps(self) -> float:
        return float(self.meta["fps"])

    def __len__(self) -> int:
        return int(self.meta["frames"])

    def _check_frame(self, t: int) -> None:
        if not 0 <= t < len(self):
            raise IndexError(f"{self.root}: frame {t} outside 0..{len(self) - 1}")

    def foreground(self, t: int) -> list[np.ndarray]:
        """The C foreground masks I_F of frame t."""
        self._check_frame(t)
        return [read_mask(self.root / "masks" / c.name / frame_name(t), c.size) for c in self.cameras]

    def blocking(self) -> list[np.ndarray] | None:
        """The static blocking layers I_B (None if the scene marks no occluders or doors)."""
        if not (self.root / "blocking").is_dir():
            return None
        return [read_mask(self.root / "blocking" / f"{c.name}.png", c.size) for c in self.cameras]

    @property
    def people(self) -> int:
        return int(self.meta.get("people", 1))

    def person(self, k: int) -> "SceneData":
        """The scene with the ground truth (and tracking body) of person ``k`` (0: the first)."""
        if k == 0:
            return self
        if not 0 < k < self.people:
            raise InputError(f"{self.root}: person {k} does not exist; the scene has {self.people} "
                             f"(0..{self.people - 1})")
        gt = _read_ground_truth(self.root / ground_truth_name(k), len(self))
        return dataclasses.replace(self, poses=torch.as_tensor(gt["poses"]), joints=torch.as_tensor(gt["joints"]),
                                   render_lengths=torch.as_tensor(gt["render_lengths"]),
                                   render_scale=float(gt["render_scale"]),
                                   tracking_lengths=torch.as_tensor(gt["tracking_lengths"]),
                                   tracking_scale=float(gt["tracking_scale"]))

    def images(self, t: int) -> list[np.ndarray] | None:
        """The C colour images (RGB) of frame t (None if the scene was not rendered in colour)."""
        if not self.meta["options"].get("colour"):
            return None
        self._check_frame(t)
        return [read_image(self.root / "images" / c.name / frame_name(t), c.size) for c in self.cameras]

    def dynamic(self, t: int) -> list[np.ndarray] | None:
        """Ground-truth pixels of dynamic objects in frame t (None if there are none)."""
        if not self.meta["options"].get("dynamic_objects"):
            return None
        self._check_frame(t)
        return [read_mask(self.root / "dynamic" / c.name / frame_name(t), c.size) for c in self.cameras]


def _read_ground_truth(gt_path: Path, frames: int):
    try:
        gt = np.load(gt_path)
    except FileNotFoundError:
        raise FormatError(gt_path, "missing ground truth") from None
    need = ("poses", "joints", "times", "render_lengths", "render_scale", "tracking_lengths", "tracking_scale")
    for k in need:
        if k not in gt:
            raise FormatError(gt_path, f"missing array {k!r}", field=k)
    if len(gt["poses"]) != frames:
        raise FormatError(gt_path, f"{len(gt['poses'])} poses for {frames} frames", field="poses")
    return gt


def read_scene(root: str | Path) -> SceneData:
    """Open a scene folder; raises :class:`FormatError` naming the file that is wrong."""
    root = Path(root)
    meta_path = root / "scene.json"
    try:
        meta = json.loads(meta_path.read_text())
    except FileNotFoundError:
        raise FormatError(meta_path, "not a scene folder (scene.json missing)") from None
    except json.JSONDecodeError as e:
        raise FormatError(meta_path, f"invalid JSON: {e.msg}", line=e.lineno) from None
    if meta.get("format") != FORMAT:
        raise FormatError(meta_path, f"format is {meta.get('format')!r}, expected {FORMAT!r}", field="format")
    if int(meta.get("version", 0)) > VERSION:
        raise FormatError(meta_path, f"scene version {meta['version']} is newer than this torchmocap "
                          f"reads ({VERSION})", field="version")
    for key in ("fps", "frames", "options"):
        if key not in meta:
            raise FormatError(meta_path, f"missing {key!r}", field=key)
    if not meta.get("complete", False):
        raise FormatError(meta_path, "the scene was not written to the end (\"complete\": false); "
                          "run `torchmocap scene` again with --resume to finish it")
    cameras = read_toml_calibration(root / "cameras.toml")
    gt = _read_ground_truth(root / ground_truth_name(), int(meta["frames"]))
    return SceneData(root, meta, cameras, torch.as_tensor(gt["poses"]), torch.as_tensor(gt["joints"]),
                     gt["times"], torch.as_tensor(gt["render_lengths"]), float(gt["render_scale"]),
                     torch.as_tensor(gt["tracking_lengths"]), float(gt["tracking_scale"]))
