"""Plain torch silhouette rasteriser: the test oracle and the any-device path.

Every pixel centre of every image is tested against every ellipse with the pixel rule of
:mod:`.conics`; particles are processed in chunks so that at most ``chunk`` full images per
camera exist at a time.  Slow on a CPU (O(N x C x E x H x W)) but obviously right.
"""
from __future__ import annotations

import torch

from .conics import Conics


def reference_masks(conics: Conics, sizes, camera: int) -> torch.Tensor:
    """``(N, H, W)`` bool projection masks of camera ``camera`` (union of its valid ellipses)."""
    W, H = (int(s) for s in sizes[camera])
    coef = conics.coef[:, camera]
    valid = conics.valid[:, camera]
    rows = conics.rows[:, camera]
    dev = coef.device
    u = torch.arange(W, dtype=torch.float64, device=dev)
    v = torch.arange(H, dtype=torch.float64, device=dev)
    out = torch.zeros(coef.shape[0], H, W, dtype=torch.bool, device=dev)
    for e in range(coef.shape[1]):
        Bq, Cq, Dq, Eq, Fq = (x[:, None] for x in coef[:, e].unbind(-1))
        b = Bq * v + Dq                              # (N, H)
        c = (Cq * v + Eq) * v + Fq
        disc = 0.25 * b * b - c
        m = -0.5 * b
        sq = torch.sqrt(torch.clamp(disc, min=0.0))
        lo = torch.ceil(m - sq)
        hi = torch.floor(m + sq)
        row_ok = (disc >= 0) & (v >= rows[:, e, :1]) & (v <= rows[:, e, 1:]) & valid[:, e, None]
        out |= row_ok[..., None] & (u >= lo[..., None]) & (u <= hi[..., None])
    return out


def reference_scores(conics: Conics, sizes, foreground: list[torch.Tensor],
                     blocking: list[torch.Tensor] | None = None, chunk: int = 32):
    """XOR error, COUNT(P), COUNT(P AND F) as ``(N, C)`` int64 tensors, blocked pixels removed
    from both masks (eqs 4.26, 5.5, 5.6).  ``foreground``/``blocking``: C bool ``(H, W)``."""
    N, C = conics.valid.shape[:2]
    dev = conics.coef.device
    err = torch.zeros(N, C, dtype=torch.long, device=dev)
    proj = torch.zeros_like(err)
    ovl = torch.zeros_like(err)
    for c in range(C):
        F = foreground[c].to(dev)
        B = None if blocking is None else blocking[c].to(dev)
        if B is not None:
            F = F & B
        for s in range(0, N, chunk):
            P = reference_masks(conics[s:s + chunk], sizes, c)
            if B is not None:
                P = P & B
            err[s:s + chunk, c] = (P ^ F).sum((1, 2))
            proj[s:s + chunk, c] = P.sum((1, 2))
            ovl[s:s + chunk, c] = (P & F).sum((1, 2))
    return err, proj, ovl
