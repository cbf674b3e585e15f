"""A body drawn into cameras, widened by a margin: the other people a run removes from its
foreground (:class:`.environment.OtherPeople`: from their finished tracks, or at their latest
estimates in a joint run) and the subject that ``segment --exclude-track`` cuts out of its
learning frames."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import torch

from ..body.kinematics import BodyModel
from ..body.outer import OuterShape
from ..errors import InputError
from ..io.poses import load_pose_sequence
from ..render.conics import posed_ellipsoids
from ..render.silhouette import SilhouetteRenderer
from ..render.zbuffer import ray_ellipsoid_depth


class BodySilhouettes:
    """Widened silhouettes of one body in poses given one at a time.

    Args:
        model: the body; scale: its outer-shape scale; cameras: the cameras to draw into (any
        resolution: poses are in world coordinates); margin: dilation in pixels.
    """

    def __init__(self, model: BodyModel, scale: float, cameras: list, margin: int):
        if margin < 0:
            raise InputError(f"the silhouette margin must be >= 0 px, got {margin}")
        self.model = model
        self.ellipsoids = ell = OuterShape(model.tables).primitives(model.lengths, float(scale))
        self.cameras = list(cameras)
        self.renderers = [SilhouetteRenderer([cam], ell) for cam in self.cameras]   # one camera at a time
        self.kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * margin + 1,) * 2) if margin else None
        self._posed: dict[bytes, object] = {}

    def _kinematics(self, pose: torch.Tensor):
        """The kinematics of a ``(87,)`` pose; the last two poses' are kept, since every camera
        (and a joint run's depth test) asks for the same pose again."""
        key = pose.detach().double().numpy().tobytes()
        if key not in self._posed:
            if len(self._posed) >= 2:
                self._posed.pop(next(iter(self._posed)))
            with torch.no_grad():
                self._posed[key] = self.model(pose.detach().double().reshape(1, -1))
        return self._posed[key]

    def draw(self, pose: torch.Tensor, camera: int) -> np.ndarray:
        """The ``(H, W)`` bool widened silhouette of the ``(87,)`` pose in camera ``camera``."""
        w, h = self.cameras[camera].size
        with torch.no_grad():
            m = self.renderers[camera].render(self._kinematics(pose))[0, 0, :h, :w].numpy()
        return (cv2.dilate(m.astype(np.uint8), self.kernel) if self.kernel is not None else m).astype(bool)

    def depth(self, pose: torch.Tensor, camera: int, pixels: np.ndarray) -> np.ndarray:
        """``(P,)`` camera depth (m) of the body's surface at ``(P, 2)`` pixels (x, y) of camera
        ``camera`` (inf where the body is not), by exact ray casting of its ellipsoids."""
        centres, axes = posed_ellipsoids(self._kinematics(pose), self.ellipsoids)
        return ray_ellipsoid_depth(centres[0].numpy(), axes[0].numpy(), self.cameras[camera],
                                   np.asarray(pixels, float).reshape(-1, 2))[0]


class TrackSilhouettes:
    """Silhouettes of the tracked body of a result folder of ``torchmocap track``.

    Args:
        run: the result folder (``track.json``, ``poses.npz``); cameras: the cameras to draw
        into (any resolution: the poses are in world coordinates); margin: dilation in pixels.

    Attributes: ``meta`` (the run's ``track.json``); ``first``: the frame of pose 0, in the
    tracked dataset's numbering (a caller that numbers frames otherwise shifts it, as
    ``segment`` does for footage frames).
    """

    def __init__(self, run: str | Path, cameras: list, margin: int):
        run = Path(run)
        if not (run / "track.json").exists() or not (run / "poses.npz").exists():
            raise InputError(f"{run}: not a finished track (a result folder of torchmocap track, with "
                             "track.json and poses.npz)")
        self.meta = json.loads((run / "track.json").read_text())
        seq = load_pose_sequence(run / "poses.npz")
        self.body = BodySilhouettes(BodyModel(lengths=seq.lengths.double()), float(self.meta.get("scale", 1.0)),
                                    cameras, margin)
        self.poses = seq.poses.double()
        self.first = int(self.meta["frames"][0])

    def mask(self, frame: int, camera: int) -> np.ndarray | None:
        """The ``(H, W)`` bool widened silhouette in camera ``camera`` at ``frame`` (None where
        the track has no pose)."""
        i = frame - self.first
        if not 0 <= i < len(self.poses):
            return None
        return self.body.draw(self.poses[i], camera)
