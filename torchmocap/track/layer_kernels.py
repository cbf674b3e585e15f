"""Fast CPU kernels (numba) for the particle arithmetic of one annealing layer.

A BIHS frame runs about 130 annealing layers, most of them over a few dozen particles, so the
per-operation overhead of small torch tensors used to cost about a third of the frame.  These
two kernels do each layer's bookkeeping in one call each:

- :func:`propagate`: systematic resampling of the previous set, Gaussian diffusion of the
  stage's parameters with noise drawn by the caller, elitism and clamping to the joint limits
  (pelvis rotations wrapped);
- :func:`power_log_weights`: errors -> eqs 4.27 and 4.29 -> normalised log weights.

They compute what :func:`~.particles.systematic_resample`, :func:`~torchmocap.body.rotations.
wrap_angle`, :meth:`~torchmocap.body.pose.PoseSpace.clamp` and
:class:`~torchmocap.observe.weights.WeightFunction` compute with torch; the tests hold them to
those references.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np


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
    two_pi = 2.0 * math.pi
    for k in range(n):
        for a in range(dim):
            v = out[k, a]
            if wrap[a]:
                v = v + math.pi
                v = v - two_pi * math.floor(v / two_pi) - math.pi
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
