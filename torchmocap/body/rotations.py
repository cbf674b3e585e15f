"""Rotation matrices of the RAMSIS Euler convention (thesis eqs 3.3-3.5, 3.36-3.42).

Standard right-handed (active) rotations about x (t), y (n) and z (b), composed as
``R = R_b @ R_n @ R_t`` (NOTES §2: the printed eqs 3.4/3.5 have passive signs, eq 3.36 is
written for the active matrices used here).  All functions are batched over leading dims and
take device/dtype from their input.
"""
from __future__ import annotations

import math

import torch


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Angles wrapped into [-pi, pi)."""
    return torch.remainder(a + torch.pi, 2 * torch.pi) - torch.pi


def euler_to_matrix(angles: torch.Tensor) -> torch.Tensor:
    """``(..., 3)`` angles (rt, rn, rb) in radians -> ``(..., 3, 3)`` matrices ``R_b R_n R_t``."""
    c = torch.cos(angles)
    s = torch.sin(angles)
    ct, cn, cb = c.unbind(-1)
    st, sn, sb = s.unbind(-1)
    row0 = torch.stack([cn * cb, st * sn * cb - ct * sb, ct * sn * cb + st * sb], -1)
    row1 = torch.stack([cn * sb, st * sn * sb + ct * cb, ct * sn * sb - st * cb], -1)
    row2 = torch.stack([-sn, st * cn, ct * cn], -1)
    return torch.stack([row0, row1, row2], -2)


def matrix_to_euler(R: torch.Tensor, eps: float = 1e-7) -> torch.Tensor:
    """``(..., 3, 3)`` rotation matrices -> ``(..., 3)`` angles (rt, rn, rb), eqs 3.37-3.42.

    ``rn`` is in [-pi/2, pi/2].  In gimbal lock (``cos rn < eps``) ``rb = 0`` and ``rt`` carries
    the combined rotation.  Eq 3.42 prints ``rt = atan2(r12, r13)``, which is right for
    ``rn = +pi/2`` only; for ``rn = -pi/2`` the signs flip (``r12 = -sin rt``, ``r13 = -cos rt``),
    which is what is implemented here.
    """
    r31 = R[..., 2, 0].clamp(-1.0, 1.0)
    rn = -torch.asin(r31)
    locked = torch.sqrt((1.0 - r31 * r31).clamp_min(0.0)) < eps  # cos(rn) ~ 0
    rt = torch.atan2(R[..., 2, 1], R[..., 2, 2])
    rb = torch.atan2(R[..., 1, 0], R[..., 0, 0])
    sign = torch.where(r31 < 0, torch.ones_like(r31), -torch.ones_like(r31))
    rt_locked = torch.atan2(sign * R[..., 0, 1], sign * R[..., 0, 2])
    rn_locked = torch.where(r31 > 0, torch.full_like(r31, -math.pi / 2),
                            torch.full_like(r31, math.pi / 2))
    rt = torch.where(locked, rt_locked, rt)
    rn = torch.where(locked, rn_locked, rn)
    rb = torch.where(locked, torch.zeros_like(rb), rb)
    return torch.stack([rt, rn, rb], -1)


def orthonormalize(M: torch.Tensor) -> torch.Tensor:
    """Nearest rotation matrix (polar decomposition via SVD) of ``(..., 3, 3)`` matrices."""
    U, _, Vh = torch.linalg.svd(M)
    d = torch.sign(torch.linalg.det(U @ Vh))
    D = torch.ones_like(M[..., 0])
    D[..., 2] = d
    return (U * D[..., None, :]) @ Vh
