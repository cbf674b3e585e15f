"""Virtual camera rigs (thesis 4.6.1.1): cameras on a circle or in the ceiling corners of a room,
aimed at a capture volume."""
from __future__ import annotations

import math

import numpy as np

from ..errors import InputError
from .camera import Camera


def look_at(position, target, up=(0.0, 0.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """World->camera ``(R, t)`` of a camera at ``position`` looking at ``target`` (z-up world)."""
    c = np.asarray(position, dtype=float)
    z = np.asarray(target, dtype=float) - c
    if np.linalg.norm(z) == 0:
        raise InputError("camera position and target coincide")
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=float))
    if np.linalg.norm(x) < 1e-9:
        raise InputError("camera looks straight along the up axis; choose another target")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ c


def intrinsics(size: tuple[int, int], hfov_deg: float) -> np.ndarray:
    """``K`` of an ideal pinhole with the given horizontal field of view, centred principal point."""
    w, h = size
    if not 0 < hfov_deg < 180:
        raise InputError(f"field of view must be in (0, 180) degrees, got {hfov_deg}")
    f = (w / 2) / math.tan(math.radians(hfov_deg) / 2)
    return np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])


def circle_azimuths(n: int) -> np.ndarray:
    """Azimuths (deg) of n cameras around a subject: evenly spread for odd n; for even n,
    360/(n+1) apart so that no two face each other (thesis 4.6.1.1)."""
    if n < 1:
        raise InputError("need at least one camera")
    step = 360.0 / n if n % 2 else 360.0 / (n + 1)
    if n > 1 and step < 30:
        raise InputError(f"{n} cameras cannot be placed at least 30 degrees apart")
    return np.arange(n) * step


def check_layout(cameras: list[Camera], target, min_sep_deg: float = 30.0,
                 opposite_tol_deg: float = 10.0) -> None:
    """Raise :class:`InputError` if two cameras are closer than ``min_sep_deg`` in azimuth
    around ``target`` or within ``opposite_tol_deg`` of facing each other."""
    az = [math.degrees(math.atan2(*(c.centre - np.asarray(target))[[1, 0]])) for c in cameras]
    for i in range(len(az)):
        for j in range(i + 1, len(az)):
            d = abs((az[i] - az[j] + 180) % 360 - 180)
            if d < min_sep_deg:
                raise InputError(f"cameras {cameras[i].name} and {cameras[j].name} are only {d:.1f} deg apart")
            if abs(d - 180) < opposite_tol_deg:
                raise InputError(f"cameras {cameras[i].name} and {cameras[j].name} face each other")


def circle_rig(n: int = 3, radius: float = 4.0, height: float = 1.5, target=(0.0, 0.0, 0.9),
               size: tuple[int, int] = (384, 288), hfov_deg: float = 50.0,
               start_deg: float = 90.0) -> list[Camera]:
    """n ground-level cameras on a circle around ``target`` (default: 3 cameras, 384x288).

    The first camera is at ``start_deg`` azimuth (90 = on the +y axis, facing a subject who
    faces +y)."""
    K = intrinsics(size, hfov_deg)
    cams = []
    for i, a in enumerate(circle_azimuths(n) + start_deg):
        pos = (target[0] + radius * math.cos(math.radians(a)),
               target[1] + radius * math.sin(math.radians(a)), height)
        R, t = look_at(pos, target)
        cams.append(Camera(f"cam{i + 1}", K, np.zeros(5), R, t, size))
    return cams


def ceiling_rig(n: int = 4, room=(6.0, 4.5, 2.8), target=(0.0, 0.0, 0.9),
                size: tuple[int, int] = (384, 288), hfov_deg: float = 70.0) -> list[Camera]:
    """Up to 4 cameras in the ceiling corners of a room ``(width, depth, height)`` centred on
    the origin, aimed at ``target`` (the thesis's kitchen set-up)."""
    if not 1 <= n <= 4:
        raise InputError(f"a ceiling rig has 1 to 4 corner cameras, got {n}")
    w, d, h = room
    corners = [(w / 2, d / 2), (-w / 2, d / 2), (-w / 2, -d / 2), (w / 2, -d / 2)]
    K = intrinsics(size, hfov_deg)
    cams = []
    for i, c in enumerate(range(n)):
        pos = (corners[c][0] * 0.95, corners[c][1] * 0.95, h - 0.1)
        R, t = look_at(pos, target)
        cams.append(Camera(f"cam{i + 1}", K, np.zeros(5), R, t, size))
    return cams
