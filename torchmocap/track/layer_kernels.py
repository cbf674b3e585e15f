"""Fast CPU kernels (numba) for the particle arithmetic of annealing layers.

A BIHS frame runs about 130 annealing layers, most of them over a few dozen particles, so the
per-operation overhead of small torch tensors used to cost about a third of the frame.  These
kernels do each layer's bookkeeping in one call each:

- :func:`propagate`: systematic resampling of the previous set, Gaussian diffusion of the
  stage's parameters with noise drawn by the caller, elitism and clamping to the joint limits
  (pelvis rotations wrapped);
- :func:`power_log_weights`: errors -> eqs 4.27 and 4.29 -> normalised log weights;
- :func:`set_diffusion`: a layer's variance- or covariance-scaled diffusion (thesis 4.4.1.1)
  from the set before it;
- :func:`anneal_layers`: all layers of one stage (constant, variance- or covariance-scaled
  diffusion), scoring through the fused silhouette kernel
  (:func:`torchmocap.render.kernels.score_poses_kernel`);
- :func:`anneal_branches`, which the sampler calls: a sequence of such stages, or every stage
  of every branch of a branch stage (BIHS's partitioning schemes, about 20 stages), in one
  call instead of a few Python calls per layer.

They compute what :func:`~.particles.systematic_resample`, :func:`~torchmocap.body.rotations.
wrap_angle`, :meth:`~torchmocap.body.pose.PoseSpace.clamp`, :func:`~.particles.
weighted_covariance`, :func:`~.particles.gaussian_noise` and
:class:`~torchmocap.observe.weights.WeightFunction` compute with torch; the tests hold them to
those references.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..render.kernels import score_poses_kernel

#: the fused kernels' codes of the preset key ``diffusion`` (their index)
DIFFUSION_MODES = ("constant", "variance", "covariance")


@nb.njit(cache=True)
def wrap_pi(v):  # pragma: no cover - compiled
    """An angle wrapped into [-pi, pi) (:func:`~torchmocap.body.rotations.wrap_angle`)."""
    v = v + math.pi
    return v - 2.0 * math.pi * math.floor(v / (2.0 * math.pi)) - math.pi


@nb.njit(cache=True)
def propagate(x_prev, log_w, u0, noise, cols, scale, elite, lo, hi, wrap, out):  # pragma: no cover - compiled
    """Resample, diffuse and clamp one layer's particles.

    Args:
        x_prev: ``(N0, D)`` float64 previous particles; log_w: ``(N0,)`` their log weights.
        u0: the uniform offset of systematic resampling in [0, 1).
        noise: ``(n, d)`` float64 standard normal draws; cols: ``(d,)`` int64 the diffused
            parameters; scale: ``(d,)`` float64 their diffusion stds (noise * scale is added).
        elite: row of ``x_prev`` copied undisturbed into ``out[0]`` (elitism), or -1.
        lo, hi: ``(D,)`` joint limits; wrap: ``(D,)`` bool, parameters wrapped into [-pi, pi)
            instead of clamped (pelvis rotations).
        out: ``(n, D)`` float64, written.
    """
    n0 = log_w.shape[0]
    n = out.shape[0]
    dim = x_prev.shape[1]
    m = -np.inf
    for i in range(n0):
        if log_w[i] > m:
            m = log_w[i]
    c = np.empty(n0)
    acc = 0.0
    for i in range(n0):
        acc += math.exp(log_w[i] - m)
        c[i] = acc
    for i in range(n0):
        c[i] /= acc
    c[n0 - 1] = 1.0
    j = 0
    for k in range(n):
        u = (u0 + k) / n
        while j < n0 - 1 and c[j] < u:      # first j with c[j] >= u (u increases with k)
            j += 1
        for a in range(dim):
            out[k, a] = x_prev[j, a]
        for a in range(cols.shape[0]):
            out[k, cols[a]] += noise[k, a] * scale[a]
    if elite >= 0:
        for a in range(dim):
            out[0, a] = x_prev[elite, a]
    for k in range(n):
        for a in range(dim):
            v = out[k, a]
            if wrap[a]:
                v = wrap_pi(v)
            out[k, a] = min(max(v, lo[a]), hi[a])


@nb.njit(cache=True)
def power_log_weights(errors, beta, out):  # pragma: no cover - compiled
    """``(N,)`` errors -> ``out (N,)`` normalised log of ``w^beta`` with the relative weights
    ``w = 1 - (e - min e) / (max e - min e)`` of eq 4.27 (all 1 if every error is equal); the
    worst particle gets ``-inf``.  Returns False if an error is not finite."""
    n = errors.shape[0]
    lo = np.inf
    hi = -np.inf
    for i in range(n):
        e = errors[i]
        if not math.isfinite(e):
            return False
        lo = min(lo, e)
        hi = max(hi, e)
    if hi == lo:
        for i in range(n):
            out[i] = -math.log(n)
        return True
    m = -np.inf
    for i in range(n):
        w = 1.0 - (errors[i] - lo) / (hi - lo)
        out[i] = beta * math.log(w) if w > 0.0 else -np.inf
        m = max(m, out[i])
    s = 0.0
    for i in range(n):
        s += math.exp(out[i] - m)
    norm = m + math.log(s)
    for i in range(n):
        out[i] -= norm
    return True


@nb.njit(cache=True)
def set_diffusion(x, log_w, cols, wrap, z, sig, factor, floor_ratio, mode, noise, scale):  # pragma: no cover - compiled
    """The diffusion of one layer after a stage's first with variance- (``mode`` 1) or
    covariance-scaled (2) diffusion, thesis 4.4.1.1, as the sampler's layer-by-layer path
    draws it: C = ``factor`` x the weighted covariance of the set's diffused parameters +
    diag((``floor_ratio`` x ``sig``)^2), with the rows and columns of parameters of sigma 0
    zeroed (they stay put, as under constant diffusion); mode 1 writes noise = z, scale =
    sqrt(diag C), mode 2 noise = z L^T with L the Cholesky factor of C (L L^T = C; over the
    parameters of positive sigma, which the floor makes positive definite), scale = 1.

    Args:
        x: ``(N0, D)`` the set before the layer; log_w: ``(N0,)`` its normalised log weights.
        cols: ``(d,)`` int64 the diffused parameters; wrap: ``(D,)`` bool, parameters wrapped
            at +-pi (pelvis rotations), taken as wrapped offsets from the heaviest particle
            (:func:`~.particles.weighted_covariance`); z: ``(n, d)`` standard normal draws.
        sig: ``(d,)`` the stage's first-layer stds; factor: the schedule's alpha_m (the
            constant diffusion's variance ratio at this layer); floor_ratio: the floor's std
            in units of ``sig``.
        noise: ``(n, d)``, scale: ``(d,)`` float64, written (for :func:`propagate`).
    """
    n0 = x.shape[0]
    n, d = z.shape
    m = -np.inf
    heavy = 0
    for i in range(n0):
        if log_w[i] > m:
            m = log_w[i]
            heavy = i
    w = np.empty(n0)
    tot = 0.0
    for i in range(n0):
        w[i] = math.exp(log_w[i] - m)
        tot += w[i]
    xs = np.empty((n0, d))                 # the diffused parameters, wrapped ones as offsets
    for i in range(n0):
        for a in range(d):
            v = x[i, cols[a]]
            if wrap[cols[a]]:
                v = x[heavy, cols[a]] + wrap_pi(v - x[heavy, cols[a]])
            xs[i, a] = v
    mu = np.zeros(d)
    for i in range(n0):
        w[i] /= tot
        for a in range(d):
            mu[a] += w[i] * xs[i, a]
    C = np.zeros((d, d))
    dev = np.empty(d)
    for i in range(n0):
        if w[i] == 0.0:
            continue
        for a in range(d):
            dev[a] = xs[i, a] - mu[a]
        for a in range(d):
            wa = w[i] * dev[a]
            for b in range(a + 1):
                C[a, b] += wa * dev[b]
    for a in range(d):
        for b in range(a):
            C[a, b] *= factor
            C[b, a] = C[a, b]
        C[a, a] = C[a, a] * factor + (floor_ratio * sig[a]) ** 2
    for a in range(d):                    # parameters of sigma 0 stay put (as with constant diffusion)
        if sig[a] == 0.0:
            for b in range(d):
                C[a, b] = 0.0
                C[b, a] = 0.0
    if mode == 1:
        for a in range(d):
            scale[a] = math.sqrt(C[a, a])
        noise[:] = z
        return
    keep = np.array([a for a in range(d) if C[a, a] > 0.0], np.int64)   # sigma-0 parameters stay put
    L = np.zeros((d, d))
    if keep.shape[0] > 0:
        Lk = np.linalg.cholesky(C[keep][:, keep])
        for i in range(keep.shape[0]):
            for j in range(i + 1):
                L[keep[i], keep[j]] = Lk[i, j]
    for i in range(n):
        for a in range(d):
            t = 0.0
            for b in range(a + 1):
                t += z[i, b] * L[a, b]
            noise[i, a] = t
    scale[:] = 1.0


@nb.njit(cache=True)
def anneal_layers(x_prev, log_w_prev, err_prev, u0, noise, cols, scale, mode, shrink, floor_ratio, elitist,
                  lo, hi, wrap, beta, fk, parts, cl, rad, KR, Kt, sizes, near, bits_fb, bits_b, has_block,
                  n_fg, block, x_out, err_out, log_w_out):  # pragma: no cover - compiled
    """M annealing layers of one stage: per layer :func:`propagate` (resample, diffuse, elitism,
    clamp), the shape error of every particle (forward kinematics and silhouette XOR summed
    over cameras) and :func:`power_log_weights`; the same arithmetic, layer by layer, as the
    sampler's one-layer path.

    Args:
        x_prev, log_w_prev, err_prev: ``(N0, D)``, ``(N0,)``, ``(N0,)`` float64 incoming set.
        u0: ``(M,)`` resampling offsets; noise: ``(M, n, d)`` standard normal draws; scale:
            ``(M, d)`` the constant diffusion's stds per layer; cols: ``(d,)`` int64 diffused
            parameters.
        mode: the index of the preset's diffusion in :data:`DIFFUSION_MODES`; with variance- or
            covariance-scaled diffusion the layers after the first diffuse as
            :func:`set_diffusion` with ``factor`` = ``shrink`` ** (2 k) at layer k and
            ``floor_ratio``.
        elitist: copy the lowest-error particle of each layer's input set undisturbed.
        lo, hi, wrap: joint limits and wrapped parameters (see :func:`propagate`); beta: eq 4.29.
        fk ... n_fg, block: the arguments of :func:`score_poses_kernel` between the poses and
            its outputs, and its block size.
        x_out, err_out, log_w_out: ``(n, D)``, ``(n,)``, ``(n,)`` float64, the final layer's set.

    Returns False (outputs unspecified) if an error is not finite.
    """
    M = u0.shape[0]
    n = noise.shape[1]
    D = x_prev.shape[1]
    C = KR.shape[0]
    xf = np.empty((n, D), np.float32)
    e_cam = np.empty((n, C), np.int64)
    proj = np.empty((n, C), np.int64)
    ovl = np.empty((n, C), np.int64)
    d = cols.shape[0]
    z_k = np.empty((n, d))
    s_k = np.empty(d)
    x_cur, w_cur, e_cur = x_prev, log_w_prev, err_prev
    for k in range(M):
        elite = np.argmin(e_cur) if elitist else -1
        x = np.empty((n, D))
        if k > 0 and mode > 0:
            set_diffusion(x_cur, w_cur, cols, wrap, noise[k], scale[0], shrink ** (2 * k), floor_ratio, mode,
                          z_k, s_k)
            propagate(x_cur, w_cur, u0[k], z_k, cols, s_k, elite, lo, hi, wrap, x)
        else:
            propagate(x_cur, w_cur, u0[k], noise[k], cols, scale[k], elite, lo, hi, wrap, x)
        for i in range(n):
            for a in range(D):
                xf[i, a] = np.float32(x[i, a])
        score_poses_kernel(xf, fk, parts, cl, rad, KR, Kt, sizes, near, bits_fb, bits_b, has_block,
                           n_fg, e_cam, proj, ovl, block)
        e = np.empty(n)
        for i in range(n):
            t = 0
            for c in range(C):
                t += e_cam[i, c]
            e[i] = np.float64(t)
        w = np.empty(n)
        if not power_log_weights(e, beta, w):
            return False
        x_cur, w_cur, e_cur = x, w, e
    x_out[:] = x_cur
    err_out[:] = e_cur
    log_w_out[:] = w_cur
    return True


#: columns of the per-stage rows of :func:`anneal_branches`'s plan
PLAN_COLUMNS = ("branch", "layers", "particles", "col", "dims", "scale", "noise", "u0", "ellipsoid",
                "ellipsoids", "block")


@nb.njit(cache=True)
def anneal_branches(x_in, log_w_in, err_in, plan, cols, scales, u0, noise, parts, cl, rad, mode, shrinks,
                    floor_ratio, elitist, lo, hi, wrap, beta, fk, KR, Kt, sizes, near, bits_fb, bits_b,
                    has_block, n_fg, x_out, err_out, log_w_out):  # pragma: no cover - compiled
    """The stages of a branch stage, each as :func:`anneal_layers`: every branch starts from the
    incoming set and runs its stages in turn; the branches' final sets are written one after
    the other (not re-weighted together).

    Args:
        x_in, log_w_in, err_in: the incoming set, as in :func:`anneal_layers`.
        plan: ``(S, 11)`` int64, one row per stage in run order (a branch's stages consecutive),
            columns :data:`PLAN_COLUMNS`: its branch, layers M, particles N, the offsets of its
            d columns in ``cols``, of its M*d stds in ``scales``, of its M*N*d draws in
            ``noise``, of its M offsets in ``u0``, of its E ellipsoids in ``parts``/``cl``/
            ``rad``, and the scoring block size.
        cols, scales, u0, noise: the stages' values, flat, at the plan's offsets.
        parts, cl, rad: ``(E_all,)``, ``(E_all, 3)``, ``(E_all, 3)`` the stages' render sets.
        mode, floor_ratio: as in :func:`anneal_layers`; shrinks: ``(S,)`` the stages' ``shrink``.
        elitist ... n_fg: as in :func:`anneal_layers` (fk and the frame's arrays).
        x_out, err_out, log_w_out: the merged final sets, ``(sum N_final, D)`` etc.

    Returns False if an error is not finite.
    """
    S = plan.shape[0]
    D = x_in.shape[1]
    row = 0
    x_cur, w_cur, e_cur = x_in, log_w_in, err_in
    for s in range(S):
        b, M, N, c0, d, s0, n0, v0, e0, E, block = (plan[s, 0], plan[s, 1], plan[s, 2], plan[s, 3], plan[s, 4],
                                                      plan[s, 5], plan[s, 6], plan[s, 7], plan[s, 8], plan[s, 9],
                                                      plan[s, 10])
        if s == 0 or plan[s - 1, 0] != b:
            x_cur, w_cur, e_cur = x_in, log_w_in, err_in
        x = np.empty((N, D))
        e = np.empty(N)
        w = np.empty(N)
        ok = anneal_layers(x_cur, w_cur, e_cur, u0[v0:v0 + M], noise[n0:n0 + M * N * d].reshape((M, N, d)),
                           cols[c0:c0 + d], scales[s0:s0 + M * d].reshape((M, d)), mode, shrinks[s], floor_ratio,
                           elitist, lo, hi, wrap, beta,
                           fk, parts[e0:e0 + E], cl[e0:e0 + E], rad[e0:e0 + E], KR, Kt, sizes, near, bits_fb,
                           bits_b, has_block, n_fg, block, x, e, w)
        if not ok:
            return False
        x_cur, w_cur, e_cur = x, w, e
        if s == S - 1 or plan[s + 1, 0] != b:
            x_out[row:row + N] = x
            err_out[row:row + N] = e
            log_w_out[row:row + N] = w
            row += N
    return True
