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


def _yaw_matrix(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Box:
    """A box: ``centre`` (m, z-up world), ``size`` (m) along its own x, y, z, turned by
    ``yaw`` (radians) about the vertical through its centre (0: axis-aligned)."""

    centre: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0

    def __post_init__(self):
        if len(self.centre) != 3 or len(self.size) != 3 or min(self.size) <= 0:
            raise InputError(f"a box needs a 3-vector centre and 3 positive sizes, got {self}")

    def corners(self) -> np.ndarray:
        return np.asarray(self.centre) + (_CORNERS * np.asarray(self.size)) @ _yaw_matrix(self.yaw).T

    def moved(self, offset) -> "Box":
        return Box(tuple(np.asarray(self.centre) + offset), self.size, self.yaw)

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
        Ry = _yaw_matrix(self.yaw)
        dw = cam.pixel_rays(pixels) @ cam.R @ Ry                                # box-frame directions
        o = (cam.centre - np.asarray(self.centre)) @ Ry
        lo, hi = -np.asarray(self.size) / 2, np.asarray(self.size) / 2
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


@dataclass(frozen=True)
class SwingingDoor:
    """A dynamic object: a door (a thin box) that turns about its vertical hinge.

    hinge: (x, y) of the hinge line (m); width, height, thickness (m), bottom: height of its
    lower edge; closed / opened: the door's direction from the hinge (radians from +x) when
    shut and fully open; opens between ``start`` and ``end`` seconds (closed before, open
    after, turning at a constant rate in between).
    """

    hinge: tuple[float, float]
    width: float = 0.5
    height: float = 0.8
    thickness: float = 0.02
    bottom: float = 0.95
    closed: float = 0.0
    opened: float = 1.6
    start: float = 1.0
    end: float = 3.0

    def angle(self, time_s: float) -> float:
        f = np.clip((time_s - self.start) / max(self.end - self.start, 1e-9), 0.0, 1.0)
        return float(self.closed + f * (self.opened - self.closed))

    def at(self, time_s: float) -> Box:
        a = self.angle(time_s)
        d = np.array([np.cos(a), np.sin(a)])
        c = np.asarray(self.hinge) + d * self.width / 2
        return Box((float(c[0]), float(c[1]), self.bottom + self.height / 2),
                   (self.width, self.thickness, self.height), a)


def default_occluder() -> Box:
    """A kitchen-table-like box (1.2 x 0.7 x 0.75 m) 0.55 m in front of a subject at the origin."""
    return Box((0.0, 0.75, 0.375), (1.2, 0.7, 0.75))


def kitchen_counter() -> Box:
    """A kitchen counter (1.6 x 0.4 x 0.9 m) 0.4 m in front of a subject at the origin: it hides
    the lower legs in the ceiling cameras behind it."""
    return Box((0.0, 0.6, 0.45), (1.6, 0.4, 0.9))


def default_door() -> SwingingDoor:
    """A cupboard door (0.55 x 1.3 m, from 0.5 m up) hinged 0.75 m to the side of a subject at
    the origin; it swings open towards the subject between 1 and 2.5 s."""
    return SwingingDoor(hinge=(0.75, -0.35), width=0.55, height=1.3, bottom=0.5, closed=np.pi / 2,
                        opened=2.9, start=1.0, end=2.5)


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
