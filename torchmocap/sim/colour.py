"""Colour camera images of synthetic scenes, for the appearance model and the layered
environment model (thesis 5.1-5.2).

Per pixel the nearest of the body (its exact ellipsoids, as the masks), the boxes (static
occluders and dynamic objects) and the room (a tiled floor and a plain wall) gives the colour.
The body wears clothes (:data:`PALETTES`: skin, a shirt, trousers, shoes; hair on the top
and back of the head, so the head's appearance tells where it faces) lit by one
directional light plus ambient light (Lambert shading on the ellipsoid normals), so each part
spans a range of luminance, as a real person does; a little sensor noise is added.
"""
from __future__ import annotations

import numpy as np

from ..cameras.camera import Camera
from ..render.zbuffer import ray_ellipsoid_depth
from .objects import Box

_SKIN = ("KO", "SEH", "OHW", "UHW", "UAL", "UAR", "HAL", "HAR", "FIL", "FIR")
_SHIRT = ("ULW", "OLW", "UBW", "OBW", "BRK", "SBL", "SBR", "OAL", "OAR")
_TROUSERS = ("BEC", "OSL", "OSR", "USL", "USR")
_SHOES = ("FUL", "FUR", "FBL", "FBR")


def _palette(skin, shirt, trousers, shoes) -> dict:
    return {**{p: skin for p in _SKIN}, **{p: shirt for p in _SHIRT}, **{p: trousers for p in _TROUSERS},
            **{p: shoes for p in _SHOES}}


#: clothes per person of a scene: skin, shirt, trousers, shoes (the first: a blue shirt and dark
#: trousers; the second: a red shirt and khaki trousers)
PALETTES = (_palette((214, 164, 130), (40, 90, 170), (62, 60, 72), (30, 26, 24)),
            _palette((196, 142, 110), (176, 42, 40), (150, 132, 92), (92, 66, 40)))
HAIR = (58, 40, 28)
TABLE_RGB, DOOR_RGB = (150, 112, 70), (226, 228, 222)
WALL_RGB, FLOOR_RGB = (196, 188, 172), ((168, 168, 160), (120, 122, 118))
_LIGHT = np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81])


def ellipsoid_colours(part_names: tuple[str, ...], parts: np.ndarray, person: int = 0) -> np.ndarray:
    """``(E, 3)`` float RGB of the ellipsoids with body-part indices ``parts (E,)`` in the clothes
    of ``PALETTES[person]``."""
    return np.array([PALETTES[person % len(PALETTES)][part_names[p]] for p in parts], float)


def has_hair(part_names: tuple[str, ...], parts: np.ndarray) -> np.ndarray:
    """``(E,)`` bool: the ellipsoids of the head (part KO), which wear hair."""
    return np.array([part_names[p] == "KO" for p in parts])


def hair_at(u: np.ndarray) -> np.ndarray:
    """Hair on the head ellipsoid at unit-sphere points ``u (P, 3)`` of its part frame (x up,
    y front): the top and the back."""
    return (u[:, 0] > 0.45) | (u[:, 1] < -0.2)


def room_image(cam: Camera) -> np.ndarray:
    """``(H, W, 3)`` float RGB of the empty room: a checkered floor (0.5 m tiles) below the
    horizon, the wall elsewhere."""
    w, h = cam.size
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    d = cam.pixel_rays(np.c_[u.ravel(), v.ravel()]) @ cam.R               # world directions
    with np.errstate(divide="ignore"):
        s = -cam.centre[2] / d[:, 2]
    floor = (s > 0) & (s < 12)
    p = cam.centre[:2] + np.where(floor, s, 0)[:, None] * d[:, :2]
    tile = (np.floor(p[:, 0] / 0.5) + np.floor(p[:, 1] / 0.5)).astype(int) % 2
    img = np.where(floor[:, None], np.asarray(FLOOR_RGB, float)[tile], np.asarray(WALL_RGB, float))
    return img.reshape(h, w, 3)


def surfaces(cam: Camera, body: np.ndarray | None, centres: np.ndarray, axes: np.ndarray,
             boxes: list[Box]) -> tuple[np.ndarray, np.ndarray]:
    """The nearest surface per pixel: ``(H, W)`` int ids (-1 the room, ``i`` box i, ``len(boxes)
    + e`` body ellipsoid e) and ``(H, W)`` camera depths (inf for the room).

    body: ``(H, W)`` bool silhouette of the ellipsoids (the pixels to ray-cast; None: no body);
    centres ``(E, 3)``, axes ``(E, 3, 3)``: the posed ellipsoids (world)."""
    w, h = cam.size
    ids = np.full((h, w), -1, np.int64)
    depth = np.full((h, w), np.inf)
    for i, box in enumerate(boxes):
        ys, xs = np.nonzero(box.region(cam))
        if len(xs):
            z = box.ray_depth(cam, np.c_[xs, ys].astype(float))
            near = z < depth[ys, xs]
            depth[ys[near], xs[near]] = z[near]
            ids[ys[near], xs[near]] = i
    if body is not None:
        ys, xs = np.nonzero(body)
        if len(xs):
            z, e = ray_ellipsoid_depth(centres, axes, cam, np.c_[xs, ys].astype(float))
            near = np.isfinite(z) & (z < depth[ys, xs])
            depth[ys[near], xs[near]] = z[near]
            ids[ys[near], xs[near]] = len(boxes) + e[near]
    return ids, depth


def colour_frame(cam: Camera, room: np.ndarray, ids: np.ndarray, depth: np.ndarray,
                 centres: np.ndarray, axes: np.ndarray, colours: np.ndarray, hair: np.ndarray,
                 box_colours: list[tuple], rng: np.random.Generator, noise: float = 2.0) -> np.ndarray:
    """One camera's ``(H, W, 3)`` uint8 RGB image from its :func:`surfaces` ``ids``/``depth``.

    room: :func:`room_image`; centres ``(E, 3)``, axes ``(E, 3, 3)``, colours ``(E, 3)``: the
    posed ellipsoids and their colours; hair ``(E,)``: :func:`has_hair`; box_colours: one RGB
    per box; noise: sensor noise (grey levels, s.d.).
    """
    img = room.copy()
    nb = len(box_colours)
    for i, rgb in enumerate(box_colours):
        img[ids == i] = rgb
    ys, xs = np.nonzero(ids >= nb)
    if len(xs):
        e, z = ids[ys, xs] - nb, depth[ys, xs]
        pw = (cam.pixel_rays(np.c_[xs, ys].astype(float)) * z[:, None] - cam.t) @ cam.R   # world points
        u = np.linalg.solve(axes[e], (pw - centres[e])[..., None])        # unit-sphere points
        n = np.linalg.solve(np.transpose(axes[e], (0, 2, 1)), u)[..., 0]
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        shade = 0.5 + 0.5 * np.clip(n @ _LIGHT, 0, None)
        rgb = np.where((hair[e] & hair_at(u[..., 0]))[:, None], np.asarray(HAIR, float), colours[e])
        img[ys, xs] = rgb * shade[:, None]
    img += rng.normal(0, noise, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)
