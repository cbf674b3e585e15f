"""Pinhole cameras with OpenCV distortion and batched projection.

Conventions (OpenCV): ``x_cam = R @ x_world + t``; the camera looks along +z, image x to the
right, y down; pixel coordinates have their origin at the centre of the top-left pixel.
Distortion coefficients follow OpenCV's order (k1, k2, p1, p2, k3, k4, k5, k6); missing
trailing ones are zero.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from ..errors import InputError, check_shape


@dataclass(frozen=True)
class Camera:
    """One calibrated camera.  Arrays are float64 numpy; ``size`` is (width, height) pixels."""

    name: str
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    size: tuple[int, int]
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        K = np.asarray(self.K, dtype=float)
        R = np.asarray(self.R, dtype=float)
        t = np.asarray(self.t, dtype=float).reshape(-1)
        d = np.zeros(8)
        dist = np.asarray(self.dist, dtype=float).reshape(-1)
        if dist.size > 8:
            raise InputError(f"camera {self.name!r}: at most 8 distortion coefficients, got {dist.size}")
        d[:dist.size] = dist
        if K.shape != (3, 3) or R.shape != (3, 3) or t.shape != (3,):
            raise InputError(f"camera {self.name!r}: K and R must be 3x3 and t of length 3, got "
                             f"{K.shape}, {R.shape}, {t.shape}")
        for nm, a in (("K", K), ("R", R), ("t", t), ("distortion", d)):
            if not np.isfinite(a).all():
                raise InputError(f"camera {self.name!r}: {nm} has non-finite entries")
        if not (K[0, 0] > 0 and K[1, 1] > 0):
            raise InputError(f"camera {self.name!r}: focal lengths must be positive, got "
                             f"fx={K[0, 0]}, fy={K[1, 1]}")
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0:
            raise InputError(f"camera {self.name!r}: rotation is not orthonormal with det +1 "
                             f"(|R R^T - I| = {np.abs(R @ R.T - np.eye(3)).max():.2e}, "
                             f"det = {np.linalg.det(R):.4f})")
        w, h = (int(v) for v in self.size)
        if w <= 0 or h <= 0:
            raise InputError(f"camera {self.name!r}: image size must be positive, got {self.size}")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "dist", d)
        object.__setattr__(self, "size", (w, h))

    @property
    def centre(self) -> np.ndarray:
        """Camera position in world coordinates, ``-R^T t``."""
        return -self.R.T @ self.t

    @property
    def rvec(self) -> np.ndarray:
        """Rotation as a Rodrigues vector (OpenCV / aniposelib)."""
        import cv2
        return cv2.Rodrigues(self.R)[0].reshape(3)

    def pixel_rays(self, pixels: np.ndarray) -> np.ndarray:
        """Camera-frame directions ``(P, 3)`` (z = 1) of the rays through ``(P, 2)`` pixel
        coordinates, pinhole model (distortion ignored)."""
        pixels = np.asarray(pixels, dtype=float).reshape(-1, 2)
        return np.linalg.solve(self.K, np.c_[pixels, np.ones(len(pixels))].T).T

    def scaled(self, factor: float) -> "Camera":
        """The same camera for images resized by ``factor`` (pixel-centre convention kept)."""
        K = self.K.copy()
        K[:2, :] *= factor
        K[0, 2] = (self.K[0, 2] + 0.5) * factor - 0.5
        K[1, 2] = (self.K[1, 2] + 0.5) * factor - 0.5
        size = (round(self.size[0] * factor), round(self.size[1] * factor))
        return Camera(self.name, K, self.dist, self.R, self.t, size, dict(self.meta))


class CameraRig(torch.nn.Module):
    """C cameras as stacked buffers for batched projection.

    Buffers: ``K (C, 3, 3)``, ``dist (C, 8)``, ``R (C, 3, 3)``, ``t (C, 3)``, ``sizes (C, 2)``.
    """

    def __init__(self, cameras: list[Camera]):
        super().__init__()
        if not cameras:
            raise InputError("a camera rig needs at least one camera")
        self.cameras = list(cameras)
        f64 = torch.float64
        self.register_buffer("K", torch.tensor(np.stack([c.K for c in cameras]), dtype=f64))
        self.register_buffer("dist", torch.tensor(np.stack([c.dist for c in cameras]), dtype=f64))
        self.register_buffer("R", torch.tensor(np.stack([c.R for c in cameras]), dtype=f64))
        self.register_buffer("t", torch.tensor(np.stack([c.t for c in cameras]), dtype=f64))
        self.register_buffer("sizes", torch.tensor([c.size for c in cameras], dtype=torch.long))

    def __len__(self) -> int:
        return len(self.cameras)

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.cameras]

    def world_to_camera(self, points: torch.Tensor) -> torch.Tensor:
        """``(N, P, 3)`` world points -> ``(N, C, P, 3)`` camera coordinates."""
        check_shape("points", points, (None, None, 3))
        R, t = self.R.to(points), self.t.to(points)
        return torch.einsum("cab,npb->ncpa", R, points) + t[None, :, None, :]

    def camera_to_world(self, points: torch.Tensor) -> torch.Tensor:
        """``(N, C, P, 3)`` camera coordinates -> ``(N, C, P, 3)`` world points."""
        R, t = self.R.to(points), self.t.to(points)
        return torch.einsum("cba,ncpb->ncpa", R, points - t[None, :, None, :])

    def distort(self, xy: torch.Tensor) -> torch.Tensor:
        """Apply the OpenCV distortion to ``(N, C, P, 2)`` normalised coordinates."""
        d = self.dist.to(xy)[None, :, None, :]
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        k1, k2, p1, p2, k3, k4, k5, k6 = d.unbind(-1)
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return torch.stack([xd, yd], -1)

    def project(self, points: torch.Tensor, return_depth: bool = False):
        """``(N, P, 3)`` world points -> ``(N, C, P, 2)`` pixel coordinates (and depth
        ``(N, C, P)`` if asked; points with depth <= 0 are behind the camera)."""
        pc = self.world_to_camera(points)
        z = pc[..., 2]
        xy = pc[..., :2] / z[..., None]
        xy = self.distort(xy)
        K = self.K.to(points)[None, :, None]
        u = K[..., 0, 0] * xy[..., 0] + K[..., 0, 1] * xy[..., 1] + K[..., 0, 2]
        v = K[..., 1, 1] * xy[..., 1] + K[..., 1, 2]
        uv = torch.stack([u, v], -1)
        return (uv, z) if return_depth else uv
