"""Fast CPU silhouette kernels (numba): row spans of projected ellipsoids ORed into bit rows.

Per particle and camera, every visible ellipse contributes one pixel span per image row it
covers (the pixel rule of :mod:`.conics`, evaluated with the same float64 operations as the
torch reference, so both give the same pixels).  Spans are ORed into a bit-packed row buffer
(64 pixels per word); the rows the particle touched are then ANDed with the bit-packed
foreground AND(I_F, I_B) (and I_B) prepared once per frame
(:class:`torchmocap.observe.masks.ForegroundObservation`), popcounted and cleared.  Nothing per
particle is O(image area): the cost is O(rows covered x (ellipses per row + words per row)).

Layout for SIMD: a particle's posed ellipsoids are held as structure of arrays, so the conic
set-up of all ellipsoids in a camera is one branch-free loop, and an ellipse's span ends are
computed for whole groups of 8 rows before its spans are set (an ellipse covers ~10 rows at
192x144, so a remainder loop would otherwise do most of the work).  This made the fused path
1.3x faster than the per-ellipse scalar loop it replaced (identical pixels).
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


#: numba compile options of every kernel here: IEEE float64 arithmetic in source order (no
#: fastmath, so results match the torch reference bit for bit) and numpy's error model, so a
#: division by zero gives inf as in torch instead of raising and the loops can vectorise
_JIT = dict(cache=True, error_model="numpy")
#: rows of an ellipse are evaluated in groups of this many (whole SIMD vectors, no remainder loop)
_ROW_GROUP = 8
#: rows of the per-ellipse conic table: B, C, D, E, F, first row, last row
_CONIC_ROWS = 7


@nb.njit(**_JIT)
def _world_ellipsoids(R, T, n, parts, cl, rad, cw, Aw):  # pragma: no cover - compiled
    """Posed ellipsoids of particle n, structure of arrays: centres ``cw (3, E)`` and semi-axis
    vectors ``Aw (3, 3, E)`` (``Aw[:, k, e]`` = axis k of ellipsoid e), as in conics.py."""
    for e in range(parts.shape[0]):
        p = parts[e]
        for a in range(3):
            r0 = np.float64(R[n, p, a, 0])
            r1 = np.float64(R[n, p, a, 1])
            r2 = np.float64(R[n, p, a, 2])
            cw[a, e] = np.float64(T[n, p, a]) + ((r0 * cl[e, 0] + r1 * cl[e, 1]) + r2 * cl[e, 2])
            Aw[a, 0, e] = r0 * rad[e, 0]
            Aw[a, 1, e] = r1 * rad[e, 1]
            Aw[a, 2, e] = r2 * rad[e, 2]


@nb.njit(**_JIT)
def _view_conics(cw, Aw, KR, Kt, ci, H, near, co):  # pragma: no cover - compiled
    """Image ellipses of all E ellipsoids in camera ci into ``co (7, E)``: the normalised conic
    (B, C, D, E, F) and the first/last image row to scan, clipped to the image (first > last if
    the ellipse is not drawn).  Same arithmetic, in the same order, as conics.py; the loop over
    ellipses has no branches so it runs as SIMD."""
    k00 = KR[ci, 0, 0]
    k01 = KR[ci, 0, 1]
    k02 = KR[ci, 0, 2]
    k10 = KR[ci, 1, 0]
    k11 = KR[ci, 1, 1]
    k12 = KR[ci, 1, 2]
    k20 = KR[ci, 2, 0]
    k21 = KR[ci, 2, 1]
    k22 = KR[ci, 2, 2]
    t0 = Kt[ci, 0]
    t1 = Kt[ci, 1]
    t2 = Kt[ci, 2]
    Hm1 = H - 1.0
    for e in range(cw.shape[1]):
        M00 = (k00 * Aw[0, 0, e] + k01 * Aw[1, 0, e]) + k02 * Aw[2, 0, e]
        M01 = (k00 * Aw[0, 1, e] + k01 * Aw[1, 1, e]) + k02 * Aw[2, 1, e]
        M02 = (k00 * Aw[0, 2, e] + k01 * Aw[1, 2, e]) + k02 * Aw[2, 2, e]
        M10 = (k10 * Aw[0, 0, e] + k11 * Aw[1, 0, e]) + k12 * Aw[2, 0, e]
        M11 = (k10 * Aw[0, 1, e] + k11 * Aw[1, 1, e]) + k12 * Aw[2, 1, e]
        M12 = (k10 * Aw[0, 2, e] + k11 * Aw[1, 2, e]) + k12 * Aw[2, 2, e]
        M20 = (k20 * Aw[0, 0, e] + k21 * Aw[1, 0, e]) + k22 * Aw[2, 0, e]
        M21 = (k20 * Aw[0, 1, e] + k21 * Aw[1, 1, e]) + k22 * Aw[2, 1, e]
        M22 = (k20 * Aw[0, 2, e] + k21 * Aw[1, 2, e]) + k22 * Aw[2, 2, e]
        m0 = ((k00 * cw[0, e] + k01 * cw[1, e]) + k02 * cw[2, e]) + t0
        m1 = ((k10 * cw[0, e] + k11 * cw[1, e]) + k12 * cw[2, e]) + t1
        m2 = ((k20 * cw[0, e] + k21 * cw[1, e]) + k22 * cw[2, e]) + t2
        n2 = (M20 * M20 + M21 * M21) + M22 * M22
        drawn = m2 - np.sqrt(n2) > near
        s00 = ((M00 * M00 + M01 * M01) + M02 * M02) - m0 * m0
        s01 = ((M00 * M10 + M01 * M11) + M02 * M12) - m0 * m1
        s02 = ((M00 * M20 + M01 * M21) + M02 * M22) - m0 * m2
        s11 = ((M10 * M10 + M11 * M11) + M12 * M12) - m1 * m1
        s12 = ((M10 * M20 + M11 * M21) + M12 * M22) - m1 * m2
        s22 = n2 - m2 * m2
        ia = 1.0 / (s11 * s22 - s12 * s12)
        co[0, e] = 2.0 * (s02 * s12 - s01 * s22) * ia
        co[1, e] = (s00 * s22 - s02 * s02) * ia
        co[2, e] = 2.0 * (s01 * s12 - s02 * s11) * ia
        co[3, e] = 2.0 * (s01 * s02 - s00 * s12) * ia
        co[4, e] = (s00 * s11 - s01 * s01) * ia
        d = np.sqrt(max(s12 * s12 - s11 * s22, 0.0))
        i22 = 1.0 / s22
        v1 = (s12 + d) * i22
        v2 = (s12 - d) * i22
        first = max(np.ceil(min(v1, v2)), 0.0)      # computed unconditionally, then
        last = min(np.floor(max(v1, v2)), Hm1)      # selected: keeps the loop branch-free
        co[5, e] = first if drawn else 1.0
        co[6, e] = last if drawn else 0.0


@nb.njit(**_JIT, inline="always")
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


@nb.njit(**_JIT)
def _draw_view(co, W, H, rows, lo, hi):  # pragma: no cover - compiled
    """OR the spans of the ellipses in ``co`` (:func:`_view_conics`) into the bit rows; returns
    the rows ``(ymin, ymax)`` that may hold pixels (ymin > ymax if none).  ``lo``/``hi``: float
    scratch of at least H + :data:`_ROW_GROUP` entries.  Each ellipse's span ends are computed
    first for whole groups of rows (SIMD; rows past its last one are computed and ignored),
    then its spans are set."""
    ymin = H
    ymax = -1
    Wm1 = W - 1.0
    for e in range(co.shape[1]):
        r0 = co[5, e]
        r1 = co[6, e]
        if r0 > r1:
            continue
        Bq = co[0, e]
        Cq = co[1, e]
        Dq = co[2, e]
        Eq = co[3, e]
        Fq = co[4, e]
        i0 = int(r0)
        n_rows = int(r1) - i0 + 1
        if i0 < ymin:
            ymin = i0
        if i0 + n_rows - 1 > ymax:
            ymax = i0 + n_rows - 1
        for k in range((n_rows + _ROW_GROUP - 1) // _ROW_GROUP * _ROW_GROUP):
            vf = r0 + np.float64(k)
            b = Bq * vf + Dq
            c = (Cq * vf + Eq) * vf + Fq
            disc = 0.25 * b * b - c
            m = -0.5 * b
            sq = np.sqrt(max(disc, 0.0))
            left = max(np.ceil(m - sq), 0.0)
            right = min(np.floor(m + sq), Wm1)
            lo[k] = left if disc >= 0.0 else 1.0
            hi[k] = right if disc >= 0.0 else 0.0
        for k in range(n_rows):
            if lo[k] <= hi[k]:
                _set_span(rows, i0 + k, int(lo[k]), int(hi[k]))
    return ymin, ymax


@nb.njit(**_JIT, inline="always")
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


@nb.njit(**_JIT)
def _scratch(E, H):  # pragma: no cover - compiled
    """Per-thread buffers: centres (3, E), axes (3, 3, E), conic table (7, E), span ends."""
    return (np.empty((3, E)), np.empty((3, 3, E)), np.empty((_CONIC_ROWS, E)),
            np.empty(H + _ROW_GROUP), np.empty(H + _ROW_GROUP))


@nb.njit(**_JIT, inline="always")
def _score_particle(cw, Aw, co, lo, hi, KR, Kt, sizes, near, rows, bits_fb, bits_b, has_block,
                    n_fg, n, out_err, out_proj, out_ovl):  # pragma: no cover - compiled
    """Draw and count particle n (its posed ellipsoids in cw/Aw) in every camera."""
    for ci in range(KR.shape[0]):
        W = sizes[ci, 0]
        _view_conics(cw, Aw, KR, Kt, ci, sizes[ci, 1], near, co)
        ymin, ymax = _draw_view(co, W, sizes[ci, 1], rows, lo, hi)
        proj, ovl = _count_view(rows, ymin, ymax, (W + 63) >> 6, bits_fb, bits_b, has_block, ci)
        out_proj[n, ci] = proj
        out_ovl[n, ci] = ovl
        out_err[n, ci] = np.int64(proj) + n_fg[ci] - 2 * np.int64(ovl)


@nb.njit(parallel=True, **_JIT)
def score_kernel(R, T, parts, cl, rad, KR, Kt, sizes, near, bits_fb, bits_b, has_block, n_fg,
                 out_err, out_proj, out_ovl, block):  # pragma: no cover - compiled
    """Shape error of N particles in C cameras.

    R ``(N, J, 3, 3)``, T ``(N, J, 3)`` part frames; parts/cl/rad: the E ellipsoids; bits_fb
    ``(C, H, words)`` bit-packed AND(I_F, I_B); bits_b the same of I_B (read if has_block);
    n_fg ``(C,)`` = COUNT(AND(I_F, I_B)).  Writes ``(N, C)`` XOR error, COUNT(P), COUNT(P AND F).
    ``block``: particles per parallel work item (see :func:`block_size`).
    """
    N = R.shape[0]
    Hmax = bits_fb.shape[1]
    for blk in nb.prange((N + block - 1) // block):
        rows = np.zeros((Hmax, bits_fb.shape[2]), np.uint64)
        cw, Aw, co, lo, hi = _scratch(parts.shape[0], Hmax)
        for n in range(blk * block, min(N, (blk + 1) * block)):
            _world_ellipsoids(R, T, n, parts, cl, rad, cw, Aw)
            _score_particle(cw, Aw, co, lo, hi, KR, Kt, sizes, near, rows, bits_fb, bits_b,
                            has_block, n_fg, n, out_err, out_proj, out_ovl)


@nb.njit(parallel=True, **_JIT)
def score_poses_kernel(x, fk, parts, cl, rad, KR, Kt, sizes, near, bits_fb, bits_b, has_block,
                       n_fg, out_err, out_proj, out_ovl, block):  # pragma: no cover - compiled
    """:func:`score_kernel` fused with forward kinematics: ``x (N, D)`` float32 reduced poses,
    ``fk`` the constant arguments of :func:`torchmocap.body.kinematics_fast.fk_pose`."""
    N = x.shape[0]
    J = fk[9].shape[0]            # fk[9]: parents (J,), see FastKinematics.kernel_args
    Hmax = bits_fb.shape[1]
    for blk in nb.prange((N + block - 1) // block):
        rows = np.zeros((Hmax, bits_fb.shape[2]), np.uint64)
        cw, Aw, co, lo, hi = _scratch(parts.shape[0], Hmax)
        R = np.empty((1, J, 3, 3), np.float32)
        T = np.empty((1, J, 3), np.float32)
        Rl = np.empty((3, 3), np.float32)
        for n in range(blk * block, min(N, (blk + 1) * block)):
            fk_pose(x, n, fk[0], fk[1], fk[2], fk[3], fk[4], fk[5], fk[6], fk[7], fk[8], fk[9],
                    fk[10], R[0], T[0], Rl)
            _world_ellipsoids(R, T, 0, parts, cl, rad, cw, Aw)
            _score_particle(cw, Aw, co, lo, hi, KR, Kt, sizes, near, rows, bits_fb, bits_b,
                            has_block, n_fg, n, out_err, out_proj, out_ovl)


@nb.njit(parallel=True, **_JIT)
def mask_kernel(R, T, parts, cl, rad, KR, Kt, sizes, near, out):  # pragma: no cover - compiled
    """Full projection masks, bit-packed: ``out (N, C, H, words)`` uint64, zeroed by the caller."""
    N = R.shape[0]
    for n in nb.prange(N):
        cw, Aw, co, lo, hi = _scratch(parts.shape[0], out.shape[2])
        _world_ellipsoids(R, T, n, parts, cl, rad, cw, Aw)
        for ci in range(KR.shape[0]):
            _view_conics(cw, Aw, KR, Kt, ci, sizes[ci, 1], near, co)
            _draw_view(co, sizes[ci, 0], sizes[ci, 1], out[n, ci], lo, hi)
