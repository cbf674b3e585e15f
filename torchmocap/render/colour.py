"""The appearance error e_a of eq 5.1 for many particles: the coloured model projection C_P
compared pixel by pixel with the image's colour bitmasks C_I.

The model's colours are the per-triangle distributions of
:class:`torchmocap.observe.appearance.AppearanceModel` on the icosphere mesh of each ellipsoid.
Rather than rasterising triangles per particle, each ellipsoid's surface is looked up in a
cube-map table (:class:`SurfaceColours`: 6 faces of ``CUBE x CUBE`` cells, no trigonometry per
pixel) that gives, for a direction on its unit sphere, the distribution D of the nearest
triangle.  Per pixel the ray is intersected with the ellipsoid exactly, the hit point mapped
to its cell, and ``isSimilar(C_I, D)`` counted.  Every ``stride``-th pixel of every
``stride``-th row is visited (2 by default: e_a is a ratio, and a quarter of the pixels
estimate it well at a quarter of the cost).

Counting follows eq 5.1 with two documented choices: pixels whose triangle has no learned
distribution (never seen) count in neither term, and each selected ellipsoid is drawn on its own
(a pixel covered by two counts twice; no occlusion between them).  The default selection, the
head (thesis 5.3.2: "use the color-based weight term only when evaluating the model
projections corresponding to the head"), is a single ellipsoid, where both choices are exact
but for occlusion of the head by an arm.  Blocked pixels (I_B unset) count in neither term
(eqs 5.5-5.6).

:func:`colour_counts_reference` is the slow, obvious oracle of the numba kernel.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

CUBE = 12


def _cell(u0: float, u1: float, u2: float) -> int:
    """Cube-map cell of a direction: the face of its largest component (and sign), then the
    other two components over it on a CUBE x CUBE grid."""
    a0, a1, a2 = abs(u0), abs(u1), abs(u2)
    if a0 >= a1 and a0 >= a2:
        f, m, s, t = (0 if u0 > 0 else 1), a0, u1, u2
    elif a1 >= a2:
        f, m, s, t = (2 if u1 > 0 else 3), a1, u0, u2
    else:
        f, m, s, t = (4 if u2 > 0 else 5), a2, u0, u1
    i = min(int((s / m + 1.0) * 0.5 * CUBE), CUBE - 1)
    j = min(int((t / m + 1.0) * 0.5 * CUBE), CUBE - 1)
    return (f * CUBE + i) * CUBE + j


_cell_nb = nb.njit(cache=True)(_cell)


def _cell_directions() -> np.ndarray:
    """``(6 CUBE^2, 3)`` unit directions of the cube-map cell centres, by :func:`_cell` index."""
    g = (np.arange(CUBE) + 0.5) / CUBE * 2 - 1
    S, T = np.meshgrid(g, g, indexing="ij")
    one = np.ones_like(S)
    faces = [(one, S, T), (-one, S, T), (S, one, T), (S, -one, T), (S, T, one), (S, T, -one)]
    d = np.concatenate([np.stack(f, -1).reshape(-1, 3) for f in faces])
    return d / np.linalg.norm(d, axis=1, keepdims=True)


@dataclass(frozen=True)
class SurfaceColours:
    """Per selected ellipsoid a cube-map table of colour distributions (all zero: no
    distribution), ``tables (E, 6 CUBE^2, 3)`` uint32, and ``ellipsoids (E,)``: their indices in
    the outer body's ellipsoid list."""

    ellipsoids: np.ndarray
    tables: np.ndarray

    @classmethod
    def from_model(cls, distributions: np.ndarray, faces_per_ellipsoid: int, unit_centroids: np.ndarray,
                   ellipsoids) -> "SurfaceColours":
        """Tables from the ``(F, 3)`` per-triangle distributions of a mesh of icospheres (one
        per ellipsoid, ``faces_per_ellipsoid`` faces each, face centroids on the unit sphere
        ``unit_centroids (faces_per_ellipsoid, 3)``) for the ellipsoids ``ellipsoids``."""
        c = unit_centroids / np.linalg.norm(unit_centroids, axis=1, keepdims=True)
        nearest = np.argmax(_cell_directions() @ c.T, axis=1)
        ell = np.asarray(list(ellipsoids), np.int64)
        tables = np.stack([distributions[e * faces_per_ellipsoid + nearest] for e in ell]).astype(np.uint32)
        return cls(ell, np.ascontiguousarray(tables))


@nb.njit(parallel=True, cache=True)
def _colour_kernel(centres, axes, ainv, KR, Kt, KRinv, origins, sizes, image_bits, blocking, tables,
                   stride, proj, sim):  # pragma: no cover - compiled
    """Per particle, camera and ellipsoid: rows of the image bounding box, the exact span of
    each row inside the ellipsoid's outline (where the ray meets it), then per pixel the hit
    point on the unit sphere (ray x = o + s d, d = (KR)^-1 (x, y, 1), in ellipsoid units
    u = q + s p with q = A^-1 (o - c), p = A^-1 d = a x + b)."""
    N, E = centres.shape[0], centres.shape[1]
    C = KR.shape[0]
    for n in nb.prange(N):
        for c in range(C):
            W, H = sizes[c, 0], sizes[c, 1]
            npj, nsim = 0, 0
            for e in range(E):
                v_lo, v_hi = 1e300, -1e300
                behind = False
                for k in range(8):
                    sx = 1.0 if k & 1 else -1.0
                    sy = 1.0 if k & 2 else -1.0
                    sz = 1.0 if k & 4 else -1.0
                    X0 = centres[n, e, 0] + axes[n, e, 0, 0] * sx + axes[n, e, 0, 1] * sy + axes[n, e, 0, 2] * sz
                    X1 = centres[n, e, 1] + axes[n, e, 1, 0] * sx + axes[n, e, 1, 1] * sy + axes[n, e, 1, 2] * sz
                    X2 = centres[n, e, 2] + axes[n, e, 2, 0] * sx + axes[n, e, 2, 1] * sy + axes[n, e, 2, 2] * sz
                    pz = KR[c, 2, 0] * X0 + KR[c, 2, 1] * X1 + KR[c, 2, 2] * X2 + Kt[c, 2]
                    if pz <= 1e-6:
                        behind = True
                        break
                    py = (KR[c, 1, 0] * X0 + KR[c, 1, 1] * X1 + KR[c, 1, 2] * X2 + Kt[c, 1]) / pz
                    v_lo, v_hi = min(v_lo, py), max(v_hi, py)
                if behind:
                    continue
                Ai = ainv[n, e]
                q0 = Ai[0, 0] * (origins[c, 0] - centres[n, e, 0]) + Ai[0, 1] * (origins[c, 1] - centres[n, e, 1]) \
                    + Ai[0, 2] * (origins[c, 2] - centres[n, e, 2])
                q1 = Ai[1, 0] * (origins[c, 0] - centres[n, e, 0]) + Ai[1, 1] * (origins[c, 1] - centres[n, e, 1]) \
                    + Ai[1, 2] * (origins[c, 2] - centres[n, e, 2])
                q2 = Ai[2, 0] * (origins[c, 0] - centres[n, e, 0]) + Ai[2, 1] * (origins[c, 1] - centres[n, e, 1]) \
                    + Ai[2, 2] * (origins[c, 2] - centres[n, e, 2])
                qq1 = q0 * q0 + q1 * q1 + q2 * q2 - 1.0
                if qq1 <= 0.0:
                    continue                           # the camera inside the ellipsoid
                M = np.empty((3, 3))                   # A^-1 (KR)^-1: p = M (x, y, 1)
                for r in range(3):
                    for k in range(3):
                        M[r, k] = Ai[r, 0] * KRinv[c, 0, k] + Ai[r, 1] * KRinv[c, 1, k] + Ai[r, 2] * KRinv[c, 2, k]
                a0, a1, a2 = M[0, 0], M[1, 0], M[2, 0]
                aa = a0 * a0 + a1 * a1 + a2 * a2
                aq = a0 * q0 + a1 * q1 + a2 * q2
                y0, y1 = max(int(np.ceil(v_lo)), 0), min(int(np.floor(v_hi)), H - 1)
                y0 += (stride - y0 % stride) % stride
                for y in range(y0, y1 + 1, stride):
                    b0 = M[0, 1] * y + M[0, 2]
                    b1 = M[1, 1] * y + M[1, 2]
                    b2 = M[2, 1] * y + M[2, 2]
                    bq = b0 * q0 + b1 * q1 + b2 * q2
                    ab = a0 * b0 + a1 * b1 + a2 * b2
                    bb = b0 * b0 + b1 * b1 + b2 * b2
                    # disc(x) = (p.q)^2 - |p|^2 (|q|^2 - 1) = qa x^2 + qb x + qc > 0 on the span
                    qa = aq * aq - aa * qq1
                    qb = 2.0 * (aq * bq - ab * qq1)
                    qc = bq * bq - bb * qq1
                    if qa >= 0.0:
                        continue                       # no bounded span (grazing / degenerate)
                    dd = qb * qb - 4.0 * qa * qc
                    if dd <= 0.0:
                        continue
                    sq = np.sqrt(dd)
                    xa, xb = (-qb + sq) / (2.0 * qa), (-qb - sq) / (2.0 * qa)
                    x0 = max(int(np.ceil(min(xa, xb))), 0)
                    x1 = min(int(np.floor(max(xa, xb))), W - 1)
                    x0 += (stride - x0 % stride) % stride
                    for x in range(x0, x1 + 1, stride):
                        if not blocking[c, y, x]:
                            continue
                        p0, p1, p2 = a0 * x + b0, a1 * x + b1, a2 * x + b2
                        pp = p0 * p0 + p1 * p1 + p2 * p2
                        pq = p0 * q0 + p1 * q1 + p2 * q2
                        disc = pq * pq - pp * qq1
                        if disc <= 0.0:
                            continue
                        s_ = (-pq - np.sqrt(disc)) / pp
                        if s_ <= 0.0:
                            continue
                        k = _cell_nb(q0 + s_ * p0, q1 + s_ * p1, q2 + s_ * p2)
                        d0, d1, d2 = tables[e, k, 0], tables[e, k, 1], tables[e, k, 2]
                        if d0 == 0 or d1 == 0 or d2 == 0:
                            continue                   # a triangle without a learned colour
                        npj += 1
                        if (d0 & image_bits[c, y, x, 0]) != 0 and (d1 & image_bits[c, y, x, 1]) != 0 \
                                and (d2 & image_bits[c, y, x, 2]) != 0:
                            nsim += 1
            proj[n, c] = npj
            sim[n, c] = nsim


def _camera_args(KR: np.ndarray, Kt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    KRinv = np.linalg.inv(KR)
    origins = -np.einsum("cij,cj->ci", KRinv, Kt)            # camera centres
    return np.ascontiguousarray(KRinv), np.ascontiguousarray(origins)


def colour_counts(centres: np.ndarray, axes: np.ndarray, KR: np.ndarray, Kt: np.ndarray, sizes: np.ndarray,
                  image_bits: np.ndarray, blocking: np.ndarray, surface: SurfaceColours,
                  stride: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """``(N, C)`` projected pixels with a learned colour and ``(N, C)`` of those similar to the
    image, for the posed ellipsoids ``centres (N, E, 3)``, ``axes (N, E, 3, 3)`` (world; the E
    ellipsoids of ``surface``).  ``image_bits (C, H, W, 3)`` uint32: the images' dilated colour
    masks C_I (zero padded); ``blocking (C, H, W)`` bool: usable pixels; ``stride``: visit the
    pixels whose x and y are multiples of it."""
    N, C = centres.shape[0], KR.shape[0]
    proj, sim = np.zeros((N, C), np.int64), np.zeros((N, C), np.int64)
    KRinv, origins = _camera_args(KR, Kt)
    ainv = np.ascontiguousarray(np.linalg.inv(axes))
    _colour_kernel(np.ascontiguousarray(centres, np.float64), np.ascontiguousarray(axes, np.float64), ainv,
                   np.ascontiguousarray(KR), np.ascontiguousarray(Kt), KRinv, origins, np.asarray(sizes, np.int64),
                   image_bits, blocking, surface.tables, int(stride), proj, sim)
    return proj, sim


def colour_counts_reference(centres, axes, KR, Kt, sizes, image_bits, blocking, surface,
                            stride: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """The oracle of :func:`colour_counts`: every visited pixel of every image, numpy ray
    casting."""
    N, E = centres.shape[:2]
    C = KR.shape[0]
    KRinv, origins = _camera_args(KR, Kt)
    proj, sim = np.zeros((N, C), np.int64), np.zeros((N, C), np.int64)
    for c in range(C):
        W, H = sizes[c]
        ys, xs = np.mgrid[0:H:stride, 0:W:stride]
        pix = np.stack([xs.ravel(), ys.ravel(), np.ones(xs.size)], 1).astype(float)
        d = pix @ KRinv[c].T
        ok = blocking[c, ys, xs].ravel()
        for n in range(N):
            for e in range(E):
                Ainv = np.linalg.inv(axes[n, e])
                p = d @ Ainv.T
                q = Ainv @ (origins[c] - centres[n, e])
                pp, pq, qq = (p * p).sum(1), p @ q, q @ q
                disc = pq * pq - pp * (qq - 1)
                s = (-pq - np.sqrt(np.maximum(disc, 0))) / pp
                hit = (disc > 0) & (s > 0) & ok
                u = q[None] + s[:, None] * p
                for k in np.nonzero(hit)[0]:
                    D = surface.tables[e, _cell(*u[k])]
                    if (D == 0).any():
                        continue
                    proj[n, c] += 1
                    y, x = int(ys.ravel()[k]), int(xs.ravel()[k])
                    sim[n, c] += int(((D & image_bits[c, y, x]) != 0).all())
    return proj, sim
