"""Z-buffer renders for visualisation and the appearance model (thesis 5.1.2): per pixel, the
nearest body part / ellipsoid (exact ray casting) or the nearest mesh triangle (numba
triangle rasteriser).  Meant for a few poses at a time, not for particle scoring."""
from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np
import torch

from ..body.kinematics import Kinematics
from ..body.outer import Ellipsoids
from ..cameras.camera import Camera
from .conics import posed_ellipsoids


@dataclass(frozen=True)
class LabelImage:
    """One camera's z-buffer: ``index`` ``(H, W)`` int32 (-1 = background), ``depth`` ``(H, W)``
    float64 camera depth in m (inf = background)."""

    index: np.ndarray
    depth: np.ndarray


def ray_ellipsoid_depth(centres: np.ndarray, axes: np.ndarray, cam: Camera,
                        pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest intersection of the rays through ``(P, 2)`` pixel centres with E ellipsoids
    (``centres (E, 3)``, ``axes (E, 3, 3)``, world).  Returns depth ``(P,)`` (inf = miss) and
    the ellipsoid index ``(P,)`` (-1 = miss)."""
    d = cam.pixel_rays(pixels).T                    # (3, P), z = 1
    depth = np.full(len(pixels), np.inf)
    index = np.full(len(pixels), -1, np.int32)
    for e in range(len(centres)):
        Ac = cam.R @ axes[e]
        cc = cam.R @ centres[e] + cam.t
        p = np.linalg.solve(Ac, d)                  # ray x = s d in ellipsoid units
        q = np.linalg.solve(Ac, cc)
        pp, pq, qq = (p * p).sum(0), p.T @ q, q @ q
        disc = pq * pq - pp * (qq - 1)
        hit = disc > 0
        s = np.where(hit, (pq - np.sqrt(np.where(hit, disc, 0))) / pp, np.inf)   # depth (z of d = 1)
        s = np.where(s > 0, s, np.inf)
        closer = s < depth
        depth[closer] = s[closer]
        index[closer] = e
    return depth, index


def render_parts(kin: Kinematics, ell: Ellipsoids, cameras: list[Camera], index: int = 0,
                 by: str = "part") -> list[LabelImage]:
    """Z-buffer of pose ``index`` in every camera: the nearest body-part index (``by="part"``)
    or ellipsoid index (``by="ellipsoid"``) per pixel, by exact ray casting."""
    centres, axes = posed_ellipsoids(kin, ell)
    c, A = centres[index].numpy(), axes[index].numpy()
    parts = ell.parts.numpy().astype(np.int32)
    out = []
    for cam in cameras:
        w, h = cam.size
        u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
        depth, idx = ray_ellipsoid_depth(c, A, cam, np.c_[u.ravel(), v.ravel()])
        if by == "part":
            idx = np.where(idx >= 0, parts[np.maximum(idx, 0)], -1).astype(np.int32)
        out.append(LabelImage(idx.reshape(h, w), depth.reshape(h, w)))
    return out


@nb.njit(cache=True)
def _raster_triangles(uv, z, faces, W, H, index, depth):  # pragma: no cover - compiled
    """Z-buffered triangles: pixel centres inside (edge functions >= 0 for either winding),
    depth interpolated as 1/z in screen space."""
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        if z[a] <= 0 or z[b] <= 0 or z[c] <= 0:
            continue
        ax, ay, bx, by, cx, cy = uv[a, 0], uv[a, 1], uv[b, 0], uv[b, 1], uv[c, 0], uv[c, 1]
        area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
        if area == 0:
            continue
        x0 = max(int(np.ceil(min(ax, bx, cx))), 0)
        x1 = min(int(np.floor(max(ax, bx, cx))), W - 1)
        y0 = max(int(np.ceil(min(ay, by, cy))), 0)
        y1 = min(int(np.floor(max(ay, by, cy))), H - 1)
        for y in range(y0, y1 + 1):
            for x in range(x0, x1 + 1):
                w0 = ((bx - x) * (cy - y) - (by - y) * (cx - x)) / area
                w1 = ((cx - x) * (ay - y) - (cy - y) * (ax - x)) / area
                w2 = 1.0 - w0 - w1
                if w0 < 0 or w1 < 0 or w2 < 0:
                    continue
                zi = 1.0 / (w0 / z[a] + w1 / z[b] + w2 / z[c])
                if zi < depth[y, x]:
                    depth[y, x] = zi
                    index[y, x] = f


def render_triangles(vertices: np.ndarray, faces: np.ndarray, cam: Camera) -> LabelImage:
    """Z-buffer of a triangle mesh (``vertices (V, 3)`` world, ``faces (F, 3)``): the index of
    the nearest triangle per pixel (-1 = background), e.g. of
    :func:`torchmocap.body.outer.body_mesh` (``mesh.metadata['face_parts']`` maps triangles to
    body parts).  Pinhole projection; triangles touching the camera plane are skipped."""
    pc = vertices @ cam.R.T + cam.t
    uvw = pc @ cam.K.T
    z = pc[:, 2].copy()
    uv = uvw[:, :2] / np.where(np.abs(uvw[:, 2:]) > 1e-12, uvw[:, 2:], 1e-12)
    w, h = cam.size
    index = np.full((h, w), -1, np.int32)
    depth = np.full((h, w), np.inf)
    _raster_triangles(np.ascontiguousarray(uv), z, np.ascontiguousarray(faces, dtype=np.int64),
                      w, h, index, depth)
    return LabelImage(index, depth)


def silhouette_of(labels: LabelImage) -> torch.Tensor:
    """``(H, W)`` bool silhouette of a z-buffer render."""
    return torch.from_numpy(labels.index >= 0)
