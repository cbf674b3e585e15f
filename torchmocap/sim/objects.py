"""Static occluders and dynamic non-human foreground objects of synthetic scenes (thesis 5.2).

Both are boxes in the world.  A static occluder (a table, a counter) hides the body wherever it
is nearer to the camera than the body, and its image region becomes the blocking layer I_B
(marked once at set-up, as a user would).  A dynamic object (a carried tray, an opening door)
moves along a straight path and is added to the foreground mask, as a real segmentation would
add it.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..cameras.camera import Camera
from ..errors import InputError

_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) / 2


def project_polygon(cam: Camera, points: np.ndarray) -> np.ndarray | None:
    """Pinhole image of ``(P, 3)`` world points as int32 pixel coordinates with 4 fractional
    bits (OpenCV drawing ``shift=4``), or None if any point is within 5 cm of the camera plane."""
    pc = points @ cam.R.T + cam.t
    if (pc[:, 2] <= 0.05).any():
        return None
    uvw = pc @ cam.K.T
    return np.round(uvw[:, :2] / uvw[:, 2:] * 16).astype(np.int32)


@dataclass(frozen=True)
class Box:
    """Axis-aligned box: ``centre`` (m, z-up world) and ``size`` (m) along x, y, z."""

    centre: tuple[float, float, float]
    size: tuple[float, float, float]

    def __post_init__(self):
        if len(self.centre) != 3 or len(self.size) != 3 or min(self.size) <= 0:
            raise InputError(f"a box needs a 3-vector centre and 3 positive sizes, got {self}")

    def corners(self) -> np.ndarray:
        return np.asarray(self.centre) + _CORNERS * np.asarray(self.size)

    def moved(self, offset) -> "Box":
        return Box(tuple(np.asarray(self.centre) + offset), self.size)

    def region(self, cam: Camera) -> np.ndarray:
        """``(H, W)`` bool image region of the box in ``cam`` (empty if behind the camera)."""
        w, h = cam.size
        out = np.zeros((h, w), np.uint8)
        uv = project_polygon(cam, self.corners())
        if uv is not None:
            cv2.fillConvexPoly(out, cv2.convexHull(uv), 1, lineType=cv2.LINE_8, shift=4)
        return out.astype(bool)

    def ray_depth(self, cam: Camera, pixels: np.ndarray) -> np.ndarray:
        """Depth (camera z, m) at which the rays through ``(P, 2)`` pixels enter the box
        (inf where they miss it); slab method."""
        dw = cam.pixel_rays(pixels) @ cam.R                                     # world directions
        o = cam.centre
        lo = np.asarray(self.centre) - np.asarray(self.size) / 2
        hi = np.asarray(self.centre) + np.asarray(self.size) / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (lo - o) / dw
            t2 = (hi - o) / dw
        tmin = np.nanmax(np.minimum(t1, t2), axis=1)
        tmax = np.nanmin(np.maximum(t1, t2), axis=1)
        return np.where((tmax >= tmin) & (tmax > 0), np.maximum(tmin, 0), np.inf)


@dataclass(frozen=True)
class MovingBox:
    """A dynamic object: ``box`` at frame 0, moving by ``velocity`` (m/s)."""

    box: Box
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def at(self, time_s: float) -> Box:
        return self.box.moved(np.asarray(self.velocity) * time_s)


def default_occluder() -> Box:
    """A kitchen-table-like box (1.2 x 0.7 x 0.75 m) 0.55 m in front of a subject at the origin."""
    return Box((0.0, 0.75, 0.375), (1.2, 0.7, 0.75))


def default_dynamic_objects(n: int, seed: int = 0) -> list[MovingBox]:
    """n tray-sized boxes crossing the scene at hand height at walking speed."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        a = rng.uniform(0, 2 * np.pi)
        start = np.array([1.6 * np.cos(a), 1.6 * np.sin(a), rng.uniform(0.8, 1.3)])
        vel = -start * np.array([0.4, 0.4, 0.0])
        out.append(MovingBox(Box(tuple(start), (0.35, 0.25, 0.12)), tuple(vel)))
    return out
