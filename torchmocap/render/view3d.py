"""A 3-D view of a pose sequence: the outer body mesh, flat-shaded, drawn by a virtual camera
that follows the body (optionally orbiting it) over a floor grid; an MP4 and/or PNG frames.

Triangles are drawn far to near (painter's algorithm) with Lambert shading from a light at the
camera, each ellipsoid in its body part's colour family: left parts blue, right parts red,
the rest grey, so a left/right swap of a limb is visible at a glance.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch

from ..body.kinematics import BodyModel
from ..body.outer import OuterShape, body_mesh
from ..cameras.camera import Camera
from ..cameras.rigs import intrinsics, look_at
from .overlay import OverlayVideo

_LEFT, _RIGHT, _MID = np.array([200, 120, 60.0]), np.array([60, 70, 200.0]), np.array([170, 170, 170.0])


def part_colours(model: BodyModel) -> np.ndarray:
    """``(J, 3)`` BGR base colour per body part (names ending in L / R: left / right)."""
    names = model.tables.part_names
    out = []
    for n in names:
        side = n[-1] if len(n) == 3 else ""
        out.append(_LEFT if side == "L" and n[:2] + "R" in names else
                   _RIGHT if side == "R" and n[:2] + "L" in names else _MID)
    return np.stack(out)


def _pixels(cam: Camera, pc: np.ndarray) -> np.ndarray:
    """``(N, 2)`` pinhole pixels of camera-frame points ``pc (N, 3)`` (in front of the camera)."""
    return pc[:, :2] / np.maximum(pc[:, 2:], 1e-6) * np.diag(cam.K)[:2] + cam.K[:2, 2]


def draw_body(cam: Camera, verts: np.ndarray, faces: np.ndarray, colours: np.ndarray,
              image: np.ndarray) -> np.ndarray:
    """Draw a mesh (world ``verts (V, 3)``, ``faces (F, 3)``, per-face BGR ``colours (F, 3)``)
    into ``image`` (BGR, modified and returned); faces behind the camera are skipped."""
    pc = verts @ cam.R.T + cam.t
    tri = pc[faces]                                               # (F, 3, 3) camera coordinates
    ok = (tri[:, :, 2] > 0.05).all(1)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    centre = tri.mean(1)
    facing = -(n * centre).sum(1) / (np.linalg.norm(n, axis=1) * np.linalg.norm(centre, axis=1) + 1e-12)
    ok &= facing > 0                                              # back faces are hidden anyway
    uv = _pixels(cam, pc)
    order = np.nonzero(ok)[0][np.argsort(-centre[ok, 2])]
    shade = 0.35 + 0.65 * np.clip(facing, 0, 1)
    for f in order:
        pts = np.round(uv[faces[f]] * 16).astype(np.int32)
        cv2.fillConvexPoly(image, pts, tuple(float(v) for v in colours[f] * shade[f]), cv2.LINE_AA, shift=4)
    return image


def floor_grid(cam: Camera, image: np.ndarray, centre: np.ndarray, half: float = 2.0, step: float = 0.5) -> None:
    """Grid lines on the floor (z = 0) around ``centre``."""
    c = np.round(centre[:2] / step) * step
    for k in np.arange(-half, half + 1e-9, step):
        for a, b in (((c[0] + k, c[1] - half), (c[0] + k, c[1] + half)), ((c[0] - half, c[1] + k), (c[0] + half, c[1] + k))):
            p = np.array([[a[0], a[1], 0.0], [b[0], b[1], 0.0]]) @ cam.R.T + cam.t
            if (p[:, 2] > 0.05).all():
                uv = _pixels(cam, p)
                cv2.line(image, tuple(np.round(uv[0] * 16).astype(int)), tuple(np.round(uv[1] * 16).astype(int)),
                         (90, 90, 90), 1, cv2.LINE_AA, shift=4)


def render_view(model: BodyModel, poses: torch.Tensor, fps: float, out: str | Path | None = None,
                png_dir: str | Path | None = None, size: tuple[int, int] = (480, 480), distance: float = 4.0,
                azimuth_deg: float = 30.0, orbit_deg_per_s: float = 0.0, scale: float = 1.0, first: int = 0,
                progress: bool = True) -> int:
    """Render ``poses (T, 87)``; writes the MP4 ``out`` and/or ``png_dir/NNNNNN.png``; returns T.
    ``first``: the sequence frame number of ``poses[0]`` (for the captions)."""
    from tqdm import tqdm
    ell = OuterShape(model.tables).primitives(model.lengths, scale)
    with torch.no_grad():
        kin = model(poses.double())
    base = part_colours(model)
    video = OverlayVideo(out, fps) if out is not None else None
    if png_dir is not None:
        Path(png_dir).mkdir(parents=True, exist_ok=True)
    K = intrinsics(size, 40.0)
    try:
        for t in tqdm(range(len(poses)), desc="3-D view", unit="frame", disable=not progress):
            mesh = body_mesh(kin, ell, index=t, subdivisions=1)
            target = kin.translations[t, 0].numpy().copy()
            target[2] = 0.9
            a = np.radians(azimuth_deg + orbit_deg_per_s * t / fps)
            eye = target + distance * np.array([np.cos(a), np.sin(a), 0.0]) + np.array([0, 0, 0.8])
            R, tv = look_at(eye, target)
            cam = Camera("view", K, np.zeros(5), R, tv, size)
            img = np.full((size[1], size[0], 3), 30, np.uint8)
            floor_grid(cam, img, target)
            draw_body(cam, np.asarray(mesh.vertices), np.asarray(mesh.faces),
                      base[mesh.metadata["face_parts"]], img)
            cv2.putText(img, f"frame {first + t}", (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 220, 0), 1, cv2.LINE_AA)
            if video is not None:
                video.write(img)
            if png_dir is not None:
                cv2.imwrite(str(Path(png_dir) / f"{t:06d}.png"), img)
    finally:
        if video is not None:
            video.close()
    return len(poses)
