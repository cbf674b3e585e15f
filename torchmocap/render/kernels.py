"""Fast CPU silhouette kernels (numba): row spans of projected ellipsoids ORed into bit rows.

Per particle and camera, every visible ellipse contributes one pixel span per image row it
covers (the pixel rule of :mod:`.conics`, evaluated with the same float64 operations as the
torch reference, so both give the same pixels).  Spans are ORed into a bit-packed row buffer
(64 pixels per word); the rows the particle touched are then ANDed with the bit-packed
foreground AND(I_F, I_B) (and I_B) prepared once per frame
(:class:`torchmocap.observe.masks.ForegroundObservation`), popcounted and cleared.  Nothing per
particle is O(image area): the cost is O(rows covered x (ellipses per row + words per row)).
"""
from __future__ import annotations

import numba as nb
import numpy as np
from numba.core import types
from numba.extending import intrinsic

from ..body.kinematics_fast import fk_pose

#: most particles per parallel work item (scratch buffers are allocated once per block)
BLOCK = 64
_ONES = np.uint64(0xFFFFFFFFFFFFFFFF)


@intrinsic
def _popcount(typingctx, x):  # pragma: no cover - compiled
    """Number of set bits of a uint64 (LLVM ctpop)."""
    if x != types.uint64:
        return None

    def codegen(context, builder, signature, args):
        return builder.ctpop(args[0])

    return types.uint64(types.uint64), codegen


def block_size(n: int) -> int:
    """Particles per parallel work item for a batch of n: at most :data:`BLOCK`, and small
    enough that small batches (partitioned sampling scores tens of particles) still give every
    thread several work items."""
    return max(1, min(BLOCK, -(-n // (4 * nb.get_num_threads()))))


@nb.njit(cache=True)
def _world_ellipsoids(R, T, n, parts, cl, rad, cw, Aw):  # pragma: no cover - compiled
    """Posed ellipsoids of particle n into ``cw (E, 3)`` and ``Aw (E, 3, 3)`` (as in conics.py)."""
    for e in range(parts.shape[0]):
        p = parts[e]
        for a in range(3):
            r0 = np.float64(R[n, p, a, 0])
            r1 = np.float64(R[n, p, a, 1])
            r2 = np.float64(R[n, p, a, 2])
            cw[e, a] = np.float64(T[n, p, a]) + ((r0 * cl[e, 0] + r1 * cl[e, 1]) + r2 * cl[e, 2])
            Aw[e, a, 0] = r0 * rad[e, 0]
            Aw[e, a, 1] = r1 * rad[e, 1]
            Aw[e, a, 2] = r2 * rad[e, 2]


@nb.njit(cache=True, inline="always")
def _set_span(rows, v, lo, hi):  # pragma: no cover - compiled
    """OR the pixels lo..hi (inclusive) into bit row v."""
    w0 = lo >> 6
    w1 = hi >> 6
    m0 = _ONES << np.uint64(lo & 63)
    m1 = _ONES >> np.uint64(63 - (hi & 63))
    if w0 == w1:
        rows[v, w0] |= m0 & m1
    else:
        rows[v, w0] |= m0
        for w in range(w0 + 1, w1):
            rows[v, w] = _ONES
        rows[v, w1] |= m1


@nb.njit(cache=True)
def _draw_view(cw, Aw, KR, Kt, ci, W, H, near, rows):  # pragma: no cover - compiled
    """OR every ellipse's spans in camera ci into the bit rows; returns the rows ``(ymin, ymax)``
    that may hold pixels (ymin > ymax if none).  Same arithmetic, in the same order, as conics.py."""
    ymin = H
    ymax = -1
    Wm1 = W - 1.0
    for e in range(cw.shape[0]):
        M00 = (KR[ci, 0, 0] * Aw[e, 0, 0] + KR[ci, 0, 1] * Aw[e, 1, 0]) + KR[ci, 0, 2] * Aw[e, 2, 0]
        M01 = (KR[ci, 0, 0] * Aw[e, 0, 1] + KR[ci, 0, 1] * Aw[e, 1, 1]) + KR[ci, 0, 2] * Aw[e, 2, 1]
        M02 = (KR[ci, 0, 0] * Aw[e, 0, 2] + KR[ci, 0, 1] * Aw[e, 1, 2]) + KR[ci, 0, 2] * Aw[e, 2, 2]
        M10 = (KR[ci, 1, 0] * Aw[e, 0, 0] + KR[ci, 1, 1] * Aw[e, 1, 0]) + KR[ci, 1, 2] * Aw[e, 2, 0]
        M11 = (KR[ci, 1, 0] * Aw[e, 0, 1] + KR[ci, 1, 1] * Aw[e, 1, 1]) + KR[ci, 1, 2] * Aw[e, 2, 1]
        M12 = (KR[ci, 1, 0] * Aw[e, 0, 2] + KR[ci, 1, 1] * Aw[e, 1, 2]) + KR[ci, 1, 2] * Aw[e, 2, 2]
        M20 = (KR[ci, 2, 0] * Aw[e, 0, 0] + KR[ci, 2, 1] * Aw[e, 1, 0]) + KR[ci, 2, 2] * Aw[e, 2, 0]
        M21 = (KR[ci, 2, 0] * Aw[e, 0, 1] + KR[ci, 2, 1] * Aw[e, 1, 1]) + KR[ci, 2, 2] * Aw[e, 2, 1]
        M22 = (KR[ci, 2, 0] * Aw[e, 0, 2] + KR[ci, 2, 1] * Aw[e, 1, 2]) + KR[ci, 2, 2] * Aw[e, 2, 2]
        m0 = ((KR[ci, 0, 0] * cw[e, 0] + KR[ci, 0, 1] * cw[e, 1]) + KR[ci, 0, 2] * cw[e, 2]) + Kt[ci, 0]
        m1 = ((KR[ci, 1, 0] * cw[e, 0] + KR[ci, 1, 1] * cw[e, 1]) + KR[ci, 1, 2] * cw[e, 2]) + Kt[ci, 1]
        m2 = ((KR[ci, 2, 0] * cw[e, 0] + KR[ci, 2, 1] * cw[e, 1]) + KR[ci, 2, 2] * cw[e, 2]) + Kt[ci, 2]
        if not (m2 - np.sqrt((M20 * M20 + M21 * M21) + M22 * M22) > near):
            continue
        s00 = ((M00 * M00 + M01 * M01) + M02 * M02) - m0 * m0
        s01 = ((M00 * M10 + M01 * M11) + M02 * M12) - m0 * m1
        s02 = ((M00 * M20 + M01 * M21) + M02 * M22) - m0 * m2
        s11 = ((M10 * M10 + M11 * M11) + M12 * M12) - m1 * m1
        s12 = ((M10 * M20 + M11 * M21) + M12 * M22) - m1 * m2
        s22 = ((M20 * M20 + M21 * M21) + M22 * M22) - m2 * m2
        ia = 1.0 / (s11 * s22 - s12 * s12)
        Bq = 2.0 * (s02 * s12 - s01 * s22) * ia
        Cq = (s00 * s22 - s02 * s02) * ia
        Dq = 2.0 * (s01 * s12 - s02 * s11) * ia
        Eq = 2.0 * (s01 * s02 - s00 * s12) * ia
        Fq = (s00 * s11 - s01 * s01) * ia
        d = np.sqrt(max(s12 * s12 - s11 * s22, 0.0))
        i22 = 1.0 / s22
        v1 = (s12 + d) * i22
        v2 = (s12 - d) * i22
        r0 = max(np.ceil(min(v1, v2)), 0.0)
        r1 = min(np.floor(max(v1, v2)), H - 1.0)
        if r0 > r1:
            continue
        if r0 < ymin:
            ymin = int(r0)
        if r1 > ymax:
            ymax = int(r1)
        for v in range(int(r0), int(r1) + 1):
            vf = np.float64(v)
            b = Bq * vf + Dq
            c = (Cq * vf + Eq) * vf + Fq
            disc = 0.25 * b * b - c
            if disc < 0.0:
                continue
            m = -0.5 * b
            sq = np.sqrt(disc)
            lof = np.ceil(m - sq)
            hif = np.floor(m + sq)
            if lof < 0.0:
                lof = 0.0
            if hif > Wm1:
                hif = Wm1
            if lof <= hif:
                _set_span(rows, v, int(lof), int(hif))
    return ymin, ymax


@nb.njit(cache=True, inline="always")
def _count_view(rows, ymin, ymax, nw, bits_fb, bits_b, has_block, ci):  # pragma: no cover
    """COUNT(P) and COUNT(P AND F) of bit rows ymin..ymax (words 0..nw), clearing them."""
    proj = np.uint64(0)
    ovl = np.uint64(0)
    if has_block:
        for v in range(ymin, ymax + 1):
            for w in range(nw):
                x = rows[v, w]
                proj += _popcount(x & bits_b[ci, v, w])
                ovl += _popcount(x & bits_fb[ci, v, w])
                rows[v, w] = 0
    else:
        for v in range(ymin, ymax + 1):
            for w in range(nw):
                x = rows[v, w]
                proj += _popcount(x)
                ovl += _popcount(x & bits_fb[ci, v, w])
                rows[v, w] = 0
    return proj, ovl


@nb.njit(cache=True)
def _score_particle(cw, Aw, KR, Kt, sizes, near, rows, bits_fb, bits_b, has_block, n_fg, n,
                    out_err, out_proj, out_ovl):  # pragma: no cover - compiled
    """Draw and count particle n (its posed ellipsoids in cw/Aw) in every camera."""
    for ci in range(KR.shape[0]):
        W = sizes[ci, 0]
        ymin, ymax = _draw_view(cw, Aw, KR, Kt, ci, W, sizes[ci, 1], near, rows)
        proj, ovl = _count_view(rows, ymin, ymax, (W + 63) >> 6, bits_fb, bits_b, has_block, ci)
        out_proj[n, ci] = proj
        out_ovl[n, ci] = ovl
        out_err[n, ci] = np.int64(proj) + n_fg[ci] - 2 * np.int64(ovl)


@nb.njit(parallel=True, cache=True)
def score_kernel(R, T, parts, cl, rad, KR, Kt, sizes, near, bits_fb, bits_b, has_block, n_fg,
                 out_err, out_proj, out_ovl, block):  # pragma: no cover - compiled
    """Shape error of N particles in C cameras.

    R ``(N, J, 3, 3)``, T ``(N, J, 3)`` part frames; parts/cl/rad: the E ellipsoids; bits_fb
    ``(C, H, words)`` bit-packed AND(I_F, I_B); bits_b the same of I_B (read if has_block);
    n_fg ``(C,)`` = COUNT(AND(I_F, I_B)).  Writes ``(N, C)`` XOR error, COUNT(P), COUNT(P AND F).
    ``block``: particles per parallel work item (see :func:`block_size`).
    """
    N = R.shape[0]
    E = parts.shape[0]
    Hmax = bits_fb.shape[1]
    for blk in nb.prange((N + block - 1) // block):
        rows = np.zeros((Hmax, bits_fb.shape[2]), np.uint64)
        cw = np.empty((E, 3))
        Aw = np.empty((E, 3, 3))
        for n in range(blk * block, min(N, (blk + 1) * block)):
            _world_ellipsoids(R, T, n, parts, cl, rad, cw, Aw)
            _score_particle(cw, Aw, KR, Kt, sizes, near, rows, bits_fb, bits_b, has_block, n_fg, n,
                            out_err, out_proj, out_ovl)


@nb.njit(parallel=True, cache=True)
def score_poses_kernel(x, fk, parts, cl, rad, KR, Kt, sizes, near, bits_fb, bits_b, has_block,
                       n_fg, out_err, out_proj, out_ovl, block):  # pragma: no cover - compiled
    """:func:`score_kernel` fused with forward kinematics: ``x (N, D)`` float32 reduced poses,
    ``fk`` the constant arguments of :func:`torchmocap.body.kinematics_fast.fk_pose`."""
    N = x.shape[0]
    E = parts.shape[0]
    J = fk[9].shape[0]            # fk[9]: parents (J,), see FastKinematics.kernel_args
    Hmax = bits_fb.shape[1]
    for blk in nb.prange((N + block - 1) // block):
        rows = np.zeros((Hmax, bits_fb.shape[2]), np.uint64)
        cw = np.empty((E, 3))
        Aw = np.empty((E, 3, 3))
        R = np.empty((1, J, 3, 3), np.float32)
        T = np.empty((1, J, 3), np.float32)
        Rl = np.empty((3, 3), np.float32)
        for n in range(blk * block, min(N, (blk + 1) * block)):
            fk_pose(x, n, fk[0], fk[1], fk[2], fk[3], fk[4], fk[5], fk[6], fk[7], fk[8], fk[9],
                    fk[10], R[0], T[0], Rl)
            _world_ellipsoids(R, T, 0, parts, cl, rad, cw, Aw)
            _score_particle(cw, Aw, KR, Kt, sizes, near, rows, bits_fb, bits_b, has_block, n_fg, n,
                            out_err, out_proj, out_ovl)


@nb.njit(parallel=True, cache=True)
def mask_kernel(R, T, parts, cl, rad, KR, Kt, sizes, near, out):  # pragma: no cover - compiled
    """Full projection masks, bit-packed: ``out (N, C, H, words)`` uint64, zeroed by the caller."""
    N = R.shape[0]
    E = parts.shape[0]
    for n in nb.prange(N):
        cw = np.empty((E, 3))
        Aw = np.empty((E, 3, 3))
        _world_ellipsoids(R, T, n, parts, cl, rad, cw, Aw)
        for ci in range(KR.shape[0]):
            _draw_view(cw, Aw, KR, Kt, ci, sizes[ci, 0], sizes[ci, 1], near, out[n, ci])
