"""Posed ellipsoids -> image ellipses (dual quadric projection, NOTES §4), and the pixel rule.

An ellipsoid ``x = c + A u, |u| <= 1`` seen by a pinhole camera ``P = K [R | t]`` projects to the
ellipse whose dual conic is ``C* = M3 M3^T - m4 m4^T`` with ``M3 = K R A`` and
``m4 = K (R c + t)`` (``C* = P Q* P^T`` for the dual quadric ``Q* = H diag(1,1,1,-1) H^T``).  The
point conic is the adjugate of ``C*``, normalised so that its ``u^2`` coefficient is 1:

    f(u, v) = u^2 + B u v + C v^2 + D u + E v + F,      inside  <=>  f(u, v) < 0.

**Pixel rule** (shared by every rasteriser here; pixel centres are the integer coordinates,
OpenCV convention, see :mod:`torchmocap.cameras.camera`).  Image row ``v`` is considered if it
lies between the ellipse's top and bottom tangent rows (``v_top <= v <= v_bottom``, from the
dual conic).  On that row ``f`` is the
quadratic ``(u + b) u + c`` with

    b = B*v + D;   c = (C*v + E)*v + F;   disc = 0.25*b*b - c;   m = -0.5*b

and, if ``disc >= 0``, the row's pixels are the columns ``ceil(m - sqrt(disc)) <= u <=
floor(m + sqrt(disc))``: the pixel centres inside the ellipse, computed in float64 (IEEE
operations only, so the torch reference and the numba kernel give identical pixels).  An
ellipsoid is drawn only when all of it lies more than ``near`` metres in front of the camera;
one that reaches behind that plane would not project to an ellipse and is dropped
(documented limitation: a camera must not be inside or right next to the body).  Lens
distortion is not modelled: give undistorted masks and cameras with zero distortion.

All arithmetic below is written element by element (no matmul) in exactly the order the numba
kernels in :mod:`.kernels` use.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..body.kinematics import Kinematics
from ..body.outer import Ellipsoids
from ..cameras.camera import Camera
from ..errors import InputError

#: default near plane (m): ellipsoids closer to a camera than this are not drawn
NEAR = 0.05


@dataclass(frozen=True)
class CameraMatrices:
    """Pinhole projection of C cameras in the form the rasterisers use (float64 numpy).

    KR: ``(C, 3, 3)`` = K R;  Kt: ``(C, 3)`` = K t;  sizes: ``(C, 2)`` (width, height).
    """

    KR: np.ndarray
    Kt: np.ndarray
    sizes: np.ndarray

    @classmethod
    def from_cameras(cls, cameras: list[Camera], allow_distortion: bool = False) -> "CameraMatrices":
        if not cameras:
            raise InputError("the rasteriser needs at least one camera")
        for c in cameras:
            if not np.allclose(c.K[2], (0.0, 0.0, 1.0)):
                raise InputError(f"camera {c.name!r}: the last row of K must be (0, 0, 1), got {c.K[2]}")
            if not allow_distortion and np.any(c.dist != 0):
                raise InputError(
                    f"camera {c.name!r} has lens distortion {c.dist[c.dist != 0]}; the silhouette "
                    "rasteriser is a pinhole model: undistort the masks (cv2.undistort with the same K) "
                    "and pass the camera with zero distortion, or pass allow_distortion=True to ignore it")
        KR = np.stack([c.K @ c.R for c in cameras]).astype(np.float64)
        Kt = np.stack([c.K @ c.t for c in cameras]).astype(np.float64)
        sizes = np.array([c.size for c in cameras], dtype=np.int64)
        return cls(KR, Kt, sizes)


@dataclass(frozen=True)
class Conics:
    """Image ellipses of E ellipsoids in C cameras for N poses (float64).

    coef: ``(N, C, E, 5)`` normalised conic ``(B, C, D, E, F)``; valid: ``(N, C, E)`` bool (drawn
    at all); rows: ``(N, C, E, 2)`` first and last image row that can hold a pixel
    (``ceil(v_top)``, ``floor(v_bottom)``; not clipped to the image).
    """

    coef: torch.Tensor
    valid: torch.Tensor
    rows: torch.Tensor

    def __getitem__(self, index) -> "Conics":
        """The poses selected by ``index`` (a slice or index list)."""
        return Conics(self.coef[index], self.valid[index], self.rows[index])


def posed_ellipsoids(kin: Kinematics, ell: Ellipsoids) -> tuple[torch.Tensor, torch.Tensor]:
    """World centres ``(N, E, 3)`` and axes ``(N, E, 3, 3)`` (columns = semi-axis vectors), in
    float64 and in the element order of the kernels (:func:`torchmocap.body.outer.world_ellipsoids`
    computes the same with matmuls)."""
    R = kin.rotations.double()[:, ell.parts]          # (N, E, 3, 3)
    t = kin.translations.double()[:, ell.parts]       # (N, E, 3)
    cl = ell.centres.double()
    r = ell.radii.double()
    centres = t + ((R[..., 0] * cl[:, None, 0] + R[..., 1] * cl[:, None, 1]) + R[..., 2] * cl[:, None, 2])
    axes = R * r[None, :, None, :]
    return centres, axes


def ellipse_conics(centres: torch.Tensor, axes: torch.Tensor, cams: CameraMatrices,
                   near: float = NEAR) -> Conics:
    """Project ``(N, E, 3)`` centres and ``(N, E, 3, 3)`` axes into every camera (float64)."""
    c = centres.double()[:, None]                      # (N, 1, E, 3)
    A = axes.double()[:, None]                         # (N, 1, E, 3, 3)
    KR = torch.as_tensor(cams.KR, device=c.device)[None, :, None]   # (1, C, 1, 3, 3)
    Kt = torch.as_tensor(cams.Kt, device=c.device)[None, :, None]   # (1, C, 1, 3)
    # M3[i, k] = sum_j KR[i, j] A[j, k];  m4[i] = sum_j KR[i, j] c[j] + Kt[i]
    M = [[(KR[..., i, 0] * A[..., 0, k] + KR[..., i, 1] * A[..., 1, k]) + KR[..., i, 2] * A[..., 2, k]
          for k in range(3)] for i in range(3)]
    m = [((KR[..., i, 0] * c[..., 0] + KR[..., i, 1] * c[..., 1]) + KR[..., i, 2] * c[..., 2]) + Kt[..., i]
         for i in range(3)]

    def S(i, j):
        return ((M[i][0] * M[j][0] + M[i][1] * M[j][1]) + M[i][2] * M[j][2]) - m[i] * m[j]

    s00, s01, s02, s11, s12, s22 = S(0, 0), S(0, 1), S(0, 2), S(1, 1), S(1, 2), S(2, 2)
    ia = 1.0 / (s11 * s22 - s12 * s12)
    coef = torch.stack([2.0 * (s02 * s12 - s01 * s22) * ia, (s00 * s22 - s02 * s02) * ia,
                        2.0 * (s01 * s12 - s02 * s11) * ia, 2.0 * (s01 * s02 - s00 * s12) * ia,
                        (s00 * s11 - s01 * s01) * ia], -1)
    depth_min = m[2] - torch.sqrt((M[2][0] * M[2][0] + M[2][1] * M[2][1]) + M[2][2] * M[2][2])
    valid = depth_min > near
    d = torch.sqrt(torch.clamp(s12 * s12 - s11 * s22, min=0.0))
    i22 = 1.0 / s22
    v1 = (s12 + d) * i22
    v2 = (s12 - d) * i22
    rows = torch.stack([torch.ceil(torch.minimum(v1, v2)), torch.floor(torch.maximum(v1, v2))], -1)
    rows = torch.where(valid[..., None], rows, torch.zeros_like(rows))
    coef = torch.where(valid[..., None], coef, torch.zeros_like(coef))
    return Conics(coef, valid, rows)
