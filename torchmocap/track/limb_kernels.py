"""Fused CPU kernel (numba) for the point scores of limb proposals (:mod:`.limb_proposals`).

A frame searched again ranks about 31,500 draws per limb by where the limb's axis points fall
on the foreground.  In torch that is the FK of every part of every draw and the projection
of its points as separate tensor operations (about 0.125 s for the four limbs of a frame on
a 2-core VM, against about 0.024 s in this kernel: ``benchmarks/limb_scores_throughput.py``).
Only the limb's own parts move, though: :func:`chain_point_scores` starts each draw from the
estimate's part frames, redoes the frames of the limb's chain alone
(:func:`~torchmocap.body.kinematics_fast.fk_pose` over those parts: the same float32
arithmetic as for the whole body, hence the same frames), and projects, looks up and sums the
points in the same pass, with the float32 operations of
:meth:`~torchmocap.cameras.camera.CameraRig.project` in their order.

:func:`~.limb_proposals.point_scores` of :meth:`~.limb_proposals.Limb.axis_points` of the
whole body's FK is the oracle the tests hold it to.
"""
from __future__ import annotations

import numba as nb
import numpy as np
import torch

from ..body.kinematics_fast import FastKinematics, fk_pose
from ..cameras.camera import CameraRig

#: draws per parallel chunk (each chunk copies the estimate's part frames once)
CHUNK = 256


@nb.njit(parallel=True, cache=True)
def chain_point_scores(x, first, stop, R0, t0, pa, pb, pf, fk, cam_R, cam_t, K, dist, sizes, maps,
                       out):  # pragma: no cover - compiled
    """Point scores of the poses ``x (N, D)`` float32 into ``out (N,)`` int64.

    Args:
        first, stop: the parts ``first .. stop - 1`` are those whose frames the rows of ``x``
            change (a chain, numbered parents first).
        R0, t0: ``(J, 3, 3)``, ``(J, 3)`` float32 part frames of a pose that agrees with every
            row of ``x`` in the frames of all other parts (the estimate).
        pa, pb, pf: ``(P,)`` the points, ``t[pa] + pf (t[pb] - t[pa])`` of the part origins.
        fk: :meth:`~torchmocap.body.kinematics_fast.FastKinematics.kernel_args`.
        cam_R, cam_t, K, dist: ``(C, 3, 3)``, ``(C, 3)``, ``(C, 3, 3)``, ``(C, 8)`` float32
            cameras; sizes: ``(C, 2)`` int64 (width, height).
        maps: ``(C, H_max, W_max)`` int8 values summed at the nearest pixel of each point
            in each camera (points behind a camera or outside its image add 0).
    """
    N = x.shape[0]
    C = cam_R.shape[0]
    one = np.float32(1.0)
    two = np.float32(2.0)
    for ch in nb.prange((N + CHUNK - 1) // CHUNK):
        R = R0.copy()
        t = t0.copy()
        Rl = np.empty((3, 3), dtype=np.float32)
        for n in range(ch * CHUNK, min(N, (ch + 1) * CHUNK)):
            fk_pose(x, n, fk[0], fk[1], fk[2], fk[3], fk[4], fk[5], fk[6], fk[7], fk[8], fk[9], fk[10],
                    R, t, Rl, first, stop)
            s = 0
            for p in range(pa.shape[0]):
                a, b, f = pa[p], pb[p], pf[p]
                X = t[a, 0] + f * (t[b, 0] - t[a, 0])
                Y = t[a, 1] + f * (t[b, 1] - t[a, 1])
                Z = t[a, 2] + f * (t[b, 2] - t[a, 2])
                for c in range(C):
                    z = cam_R[c, 2, 0] * X + cam_R[c, 2, 1] * Y + cam_R[c, 2, 2] * Z + cam_t[c, 2]
                    if not z > 0:
                        continue
                    xn = (cam_R[c, 0, 0] * X + cam_R[c, 0, 1] * Y + cam_R[c, 0, 2] * Z + cam_t[c, 0]) / z
                    yn = (cam_R[c, 1, 0] * X + cam_R[c, 1, 1] * Y + cam_R[c, 1, 2] * Z + cam_t[c, 1]) / z
                    k1, k2, p1, p2, k3, k4, k5, k6 = (dist[c, 0], dist[c, 1], dist[c, 2], dist[c, 3],
                                                      dist[c, 4], dist[c, 5], dist[c, 6], dist[c, 7])
                    r2 = xn * xn + yn * yn
                    radial = (one + r2 * (k1 + r2 * (k2 + r2 * k3))) / (one + r2 * (k4 + r2 * (k5 + r2 * k6)))
                    xd = xn * radial + two * p1 * xn * yn + p2 * (r2 + two * xn * xn)
                    yd = yn * radial + p1 * (r2 + two * yn * yn) + two * p2 * xn * yn
                    u = np.rint(K[c, 0, 0] * xd + K[c, 0, 1] * yd + K[c, 0, 2])
                    v = np.rint(K[c, 1, 1] * yd + K[c, 1, 2])
                    if u >= 0 and v >= 0 and u < sizes[c, 0] and v < sizes[c, 1]:
                        s += maps[c, int(v), int(u)]
            out[n] = s


class ChainScorer:
    """Point scores of many draws of one limb (the fused path of
    ``point_scores(rig, maps, points of fk(x).translations)``).

    Args:
        fk: the tracker's kinematics; rig: its cameras.
    """

    def __init__(self, fk: FastKinematics, rig: CameraRig):
        self.fk = fk
        f32 = np.float32
        self._cams = (rig.R.numpy().astype(f32), rig.t.numpy().astype(f32), rig.K.numpy().astype(f32),
                      rig.dist.numpy().astype(f32), rig.sizes.numpy().astype(np.int64))

    def __call__(self, x: torch.Tensor, base: tuple[np.ndarray, np.ndarray], path: tuple[int, ...],
                 points: tuple[np.ndarray, np.ndarray, np.ndarray], maps: torch.Tensor) -> torch.Tensor:
        """``(N,)`` float64 scores of the poses ``x (N, D)``, which differ from the pose whose
        part frames are ``base`` (``(J, 3, 3)``, ``(J, 3)`` float32) only in parameters that
        move the parts ``path`` (consecutive part numbers, a :class:`~.limb_proposals.Limb`'s);
        ``points`` are ``(pa, pb, pf)`` of :func:`chain_point_scores`, ``maps (C, H_max,
        W_max)`` int8."""
        out = np.empty(len(x), np.int64)
        chain_point_scores(self.fk.check_poses(x), path[0], path[-1] + 1, base[0], base[1], *points,
                           self.fk.kernel_args(),
                           *self._cams, maps.numpy(), out)
        return torch.from_numpy(out).double()
