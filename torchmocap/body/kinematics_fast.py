"""Fused forward kinematics CPU kernel (numba): reduced pose -> part frames in one pass.

The torch implementation in :mod:`.kinematics` is the oracle; this kernel fuses the affine map
reduced -> full pose (:class:`~.pose.PoseSpace`), the Euler matrices, the permutations and the
kinematic chain per pose, in float32, parallel over poses.  Rotations of parts whose three
angles are constant for the d.o.f. set are precomputed once.  numba is used because torch's
per-op overhead dominates at 28 joints (NOTES §4: ~0.1 M poses/s level-by-level in torch).

No ``fastmath``: with it, LLVM was free to contract and reorder the float32 arithmetic
differently when the kernel was freshly compiled and when it was loaded from numba's cache, so
the first run after a clean checkout could draw a silhouette pixel differently from later runs
(seen on CMU 13_30: one particle in 800, one pixel), and the particle filter turned that into a
different track (14.2 against 16.0 mm over 200 frames).  IEEE arithmetic in source order makes
every run of a seed give the same poses.  FK alone: 1.39-1.44 M poses/s for the tracking set
against 1.64 M with fastmath (one run each on this VM); the fused scoring path, where FK is a
small share, kept its throughput (181,000 evaluations/s at 384x288).
"""
from __future__ import annotations

import numba as nb
import numpy as np
import torch

from ..errors import ShapeError
from .kinematics import BodyModel, Kinematics
from .pose import PoseSpace


@nb.njit(cache=True)
def fk_pose(x, n, src, coef, offs, template, base, P1, P2, const_rot, W, parents, off,
            R_out, t_out, Rl, first=0, stop=-1):  # pragma: no cover - compiled
    """Part frames of pose ``x[n]`` into ``R_out (J, 3, 3)`` and ``t_out (J, 3)``; ``Rl`` is a
    ``(3, 3)`` float32 scratch.  Shared by the FK kernel, the fused scoring kernel and the
    limb proposals' kernel, which poses only the parts ``first .. stop - 1`` (default all):
    where ``R_out``, ``t_out`` already hold their ancestors' frames, those parts get the frames
    the whole pose would give them."""
    J = parents.shape[0] if stop < 0 else stop
    for j in range(first, J):
        if const_rot[j]:
            for a in range(3):
                for b in range(3):
                    Rl[a, b] = P1[j, a, b]  # precomputed P' R P'' stored in P1
        else:
            ang0 = base[j, 0]
            ang1 = base[j, 1]
            ang2 = base[j, 2]
            k = 3 + 3 * j
            ang0 += template[k] if src[k] < 0 else offs[k] + coef[k] * x[n, src[k]]
            ang1 += template[k + 1] if src[k + 1] < 0 else offs[k + 1] + coef[k + 1] * x[n, src[k + 1]]
            ang2 += template[k + 2] if src[k + 2] < 0 else offs[k + 2] + coef[k + 2] * x[n, src[k + 2]]
            ct = np.cos(ang0)
            st = np.sin(ang0)
            cn = np.cos(ang1)
            sn = np.sin(ang1)
            cb = np.cos(ang2)
            sb = np.sin(ang2)
            m00 = cn * cb
            m01 = st * sn * cb - ct * sb
            m02 = ct * sn * cb + st * sb
            m10 = cn * sb
            m11 = st * sn * sb + ct * cb
            m12 = ct * sn * sb - st * cb
            m20 = -sn
            m21 = st * cn
            m22 = ct * cn
            # A = P1 @ M
            a00 = P1[j, 0, 0] * m00 + P1[j, 0, 1] * m10 + P1[j, 0, 2] * m20
            a01 = P1[j, 0, 0] * m01 + P1[j, 0, 1] * m11 + P1[j, 0, 2] * m21
            a02 = P1[j, 0, 0] * m02 + P1[j, 0, 1] * m12 + P1[j, 0, 2] * m22
            a10 = P1[j, 1, 0] * m00 + P1[j, 1, 1] * m10 + P1[j, 1, 2] * m20
            a11 = P1[j, 1, 0] * m01 + P1[j, 1, 1] * m11 + P1[j, 1, 2] * m21
            a12 = P1[j, 1, 0] * m02 + P1[j, 1, 1] * m12 + P1[j, 1, 2] * m22
            a20 = P1[j, 2, 0] * m00 + P1[j, 2, 1] * m10 + P1[j, 2, 2] * m20
            a21 = P1[j, 2, 0] * m01 + P1[j, 2, 1] * m11 + P1[j, 2, 2] * m21
            a22 = P1[j, 2, 0] * m02 + P1[j, 2, 1] * m12 + P1[j, 2, 2] * m22
            for a in range(3):
                r0 = a00 if a == 0 else (a10 if a == 1 else a20)
                r1 = a01 if a == 0 else (a11 if a == 1 else a21)
                r2 = a02 if a == 0 else (a12 if a == 1 else a22)
                for b in range(3):
                    Rl[a, b] = r0 * P2[j, 0, b] + r1 * P2[j, 1, b] + r2 * P2[j, 2, b]
        if j == 0:
            for a in range(3):
                for b in range(3):
                    R_out[0, a, b] = W[a, 0] * Rl[0, b] + W[a, 1] * Rl[1, b] + W[a, 2] * Rl[2, b]
            for a in range(3):
                t_out[0, a] = template[a] if src[a] < 0 else offs[a] + coef[a] * x[n, src[a]]
        else:
            p = parents[j]
            for a in range(3):
                p0 = R_out[p, a, 0]
                p1 = R_out[p, a, 1]
                p2 = R_out[p, a, 2]
                for b in range(3):
                    R_out[j, a, b] = p0 * Rl[0, b] + p1 * Rl[1, b] + p2 * Rl[2, b]
                t_out[j, a] = t_out[p, a] + p0 * off[j, 0] + p1 * off[j, 1] + p2 * off[j, 2]


@nb.njit(parallel=True, cache=True)
def _fk_kernel(x, src, coef, offs, template, base, P1, P2, const_rot, W, parents, off,
               ep_parents, ep_off, R_out, t_out, e_out):  # pragma: no cover - compiled
    N = x.shape[0]
    E = ep_parents.shape[0]
    for n in nb.prange(N):
        Rl = np.empty((3, 3), dtype=np.float32)
        fk_pose(x, n, src, coef, offs, template, base, P1, P2, const_rot, W, parents, off,
                R_out[n], t_out[n], Rl)
        for e in range(E):
            p = ep_parents[e]
            for a in range(3):
                e_out[n, e, a] = (t_out[n, p, a] + R_out[n, p, a, 0] * ep_off[e, 0]
                                  + R_out[n, p, a, 1] * ep_off[e, 1] + R_out[n, p, a, 2] * ep_off[e, 2])


class FastKinematics:
    """Fused CPU forward kinematics for reduced poses of one :class:`PoseSpace`.

    Args:
        model: body model (its lengths are baked in; rebuild after changing the shape).
        space: the d.o.f. set the reduced poses belong to.
        template: ``(87,)`` full pose supplying inactive parameters (default zeros).
    """

    def __init__(self, model: BodyModel, space: PoseSpace, template: torch.Tensor | None = None):
        f32 = np.float32
        tpl = np.zeros(model.full_dim) if template is None else template.detach().cpu().double().numpy()
        src = space.src.cpu().numpy().astype(np.int64)
        self.dim = space.dim
        self._src = src
        self._coef = space.coef.cpu().numpy().astype(f32)
        self._offs = space.offset.cpu().numpy().astype(f32)
        self._template = tpl.astype(f32)
        base = model.base.cpu().numpy()
        P1 = model.P1.cpu().numpy().copy()
        P2 = model.P2.cpu().numpy()
        const_rot = np.array([all(src[3 + 3 * j + c] < 0 for c in range(3))
                              for j in range(model.n_parts)])
        if const_rot.any():
            full = torch.as_tensor(tpl, dtype=torch.float64)[None]
            Rloc = model.local_rotations(full)[0].cpu().numpy()
            P1[const_rot] = Rloc[const_rot]
        self._base = base.astype(f32)
        self._P1 = P1.astype(f32)
        self._P2 = P2.astype(f32)
        self._const = const_rot
        self._W = model.world_from_model.cpu().numpy().astype(f32)
        self._parents = model.parents.cpu().numpy().astype(np.int64)
        t, e = model.offsets()
        self._off = t.cpu().numpy().astype(f32)
        self._ep_parents = model.endpoint_parents.cpu().numpy().astype(np.int64)
        self._ep_off = e.cpu().numpy().astype(f32)

    def __call__(self, x: np.ndarray | torch.Tensor, out: Kinematics | None = None) -> Kinematics:
        """``(N, D)`` reduced poses -> :class:`Kinematics` (float32 CPU tensors).

        ``out`` (from an earlier call with the same N) is reused to avoid allocation.
        """
        xa = self.check_poses(x)
        N, J, E = xa.shape[0], self._parents.shape[0], self._ep_parents.shape[0]
        if out is None or out.rotations.shape[0] != N:
            out = Kinematics(torch.empty(N, J, 3, 3), torch.empty(N, J, 3), torch.empty(N, E, 3))
        _fk_kernel(xa, *self.kernel_args(), self._ep_parents, self._ep_off, out.rotations.numpy(),
                   out.translations.numpy(), out.endpoints.numpy())
        return out

    def check_poses(self, x) -> np.ndarray:
        """``(N, D)`` reduced poses as a contiguous float32 array (raises ShapeError)."""
        xa = x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)
        xa = np.ascontiguousarray(xa, dtype=np.float32)
        if xa.ndim != 2 or xa.shape[1] != self.dim:
            raise ShapeError(f"reduced pose must have shape (N, {self.dim}), got {xa.shape}")
        return xa

    def kernel_args(self) -> tuple:
        """The constant arguments of :func:`fk_pose` after ``(x, n)``, up to ``R_out``."""
        return (self._src, self._coef, self._offs, self._template, self._base, self._P1, self._P2,
                self._const, self._W, self._parents, self._off)
