"""Temporal smoothing of pose sequences in joint space (thesis 3.4, eqs 3.29-3.43).

Part coordinate systems are averaged over a Gaussian-weighted window (eqs 3.30/3.31, axes
re-orthonormalised), then the pose is refitted analytically down the tree (eqs 3.32-3.35):
the rotation part of ``Q = P'^-1 T^-1 H^_parent^-1 H-_bp P''^-1`` gives R^_bp, whose Euler
angles minus the base rotation are the smoothed pose parameters (eq 3.43).
"""
from __future__ import annotations

import math

import torch

from ..errors import InputError, check_finite, check_shape
from .kinematics import BodyModel
from .rotations import euler_to_matrix, matrix_to_euler, orthonormalize


def gaussian_weights(window: int, sigma: float | None = None, dtype=torch.float64) -> torch.Tensor:
    """``(window,)`` normalised Gaussian weights centred on the middle frame (window odd)."""
    if window < 1 or window % 2 == 0:
        raise InputError(f"smoothing window must be a positive odd number of frames, got {window}")
    sigma = sigma if sigma is not None else max(window / 4.0, 1e-6)
    k = torch.arange(window, dtype=dtype) - window // 2
    w = torch.exp(-0.5 * (k / sigma) ** 2)
    return w / w.sum()


def closest_euler(R: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
    """Euler angles of ``(..., 3, 3)`` rotations picking, of the two solutions of eq 3.36 and
    their 2*pi shifts, the one nearest ``reference (..., 3)`` (keeps knee flexion > 90 deg)."""
    a = matrix_to_euler(R)
    b = torch.stack([a[..., 0] + math.pi, math.pi - a[..., 1], a[..., 2] + math.pi], -1)

    def near(x):
        return x + 2 * math.pi * torch.round((reference - x) / (2 * math.pi))

    a, b = near(a), near(b)
    da = (a - reference).abs().sum(-1, keepdim=True)
    db = (b - reference).abs().sum(-1, keepdim=True)
    return torch.where(db < da, b, a)


def smooth_poses(model: BodyModel, poses: torch.Tensor, window: int = 5,
                 sigma: float | None = None) -> torch.Tensor:
    """Smooth a ``(T, 87)`` full-pose sequence; returns ``(T, 87)`` (thesis default window 5).

    At the ends of the sequence the window is cut and the weights renormalised.
    """
    check_shape("poses", poses, (None, model.full_dim))
    check_finite("poses", poses)
    T = poses.shape[0]
    w = gaussian_weights(window, sigma, poses.dtype).to(poses.device)
    kin = model(poses)
    h = window // 2
    idx = torch.arange(T, device=poses.device)[:, None] + torch.arange(-h, h + 1, device=poses.device)
    valid = (idx >= 0) & (idx < T)
    wt = w[None] * valid
    wt = wt / wt.sum(1, keepdim=True)                                       # (T, W)
    idx = idx.clamp(0, T - 1)
    R_bar = orthonormalize(torch.einsum("tw,twjab->tjab", wt, kin.rotations[idx]))   # eq 3.31
    t_bar = torch.einsum("tw,twja->tja", wt, kin.translations[idx])                  # eq 3.30
    P1, P2 = model.P1.to(poses), model.P2.to(poses)
    base = model.base.to(poses)
    ref = poses[:, 3:].reshape(T, model.n_parts, 3) + base
    out = poses.clone()
    out[:, :3] = t_bar[:, 0]                                                 # eq 3.32
    W = model.world_from_model.to(poses)
    R_hat = [None] * model.n_parts
    r0 = closest_euler(W.T @ R_bar[:, 0], ref[:, 0])
    R_hat[0] = W @ euler_to_matrix(r0)
    out[:, 3:6] = r0 - base[0]
    for level in model.levels[1:]:
        for j in level:
            p = int(model.tables.parents[j])
            Q = P1[j].T @ R_hat[p].transpose(-1, -2) @ R_bar[:, j] @ P2[j].T           # eq 3.35
            r = closest_euler(Q, ref[:, j])
            R_hat[j] = R_hat[p] @ P1[j] @ euler_to_matrix(r) @ P2[j]                  # eq 3.33
            out[:, 3 + 3 * j: 6 + 3 * j] = r - base[j]                                 # eq 3.43
    return out
