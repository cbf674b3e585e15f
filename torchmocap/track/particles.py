"""Weighted particle sets and the operations samplers share: resampling, weighted moments,
Gaussian diffusion (diagonal, variance-scaled or covariance-scaled, thesis 4.4.1.1)."""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..body.rotations import wrap_angle
from ..errors import InputError


@dataclass(frozen=True)
class ParticleSet:
    """``x (N, D)`` reduced poses (float64), ``errors (N,)`` their shape errors (float64, against
    the render set they were scored with) and ``log_w (N,)`` normalised log weights."""

    x: torch.Tensor
    errors: torch.Tensor
    log_w: torch.Tensor

    def __len__(self) -> int:
        return self.x.shape[0]

    @staticmethod
    def uniform(x: torch.Tensor) -> "ParticleSet":
        """Equally weighted particles without scores (e.g. the initial pose repeated)."""
        n = x.shape[0]
        return ParticleSet(x, torch.zeros(n, dtype=torch.float64), torch.full((n,), -torch.log(torch.tensor(float(n)))))

    @staticmethod
    def concat(sets: list["ParticleSet"]) -> "ParticleSet":
        """Union of particle sets (weights are the caller's to recompute)."""
        return ParticleSet(torch.cat([s.x for s in sets]), torch.cat([s.errors for s in sets]),
                           torch.cat([s.log_w for s in sets]))

    @property
    def weights(self) -> torch.Tensor:
        return self.log_w.exp()

    def best(self) -> torch.Tensor:
        """``(D,)`` the particle with the lowest error."""
        return self.x[int(torch.argmin(self.errors))]

    def mean(self, wrap: torch.Tensor) -> torch.Tensor:
        """``(D,)`` weighted mean; dimensions flagged in ``wrap (D,)`` (pelvis rotations, which
        wrap at +-pi) are averaged as offsets from the best particle."""
        ref = self.best()
        d = self.x - ref
        d = torch.where(wrap, wrap_angle(d), d)
        return ref + (self.weights[:, None] * d).sum(0)


def systematic_resample(log_w: torch.Tensor, n: int, generator: torch.Generator) -> torch.Tensor:
    """``(n,)`` indices drawn with probabilities ``exp(log_w)`` by systematic resampling (one
    uniform offset, n evenly spaced points on the cumulative weights: lower variance than n
    independent draws).  The torch reference of :func:`.layer_kernels.propagate`, which the
    samplers run."""
    if n < 1:
        raise InputError(f"cannot resample {n} particles")
    w = torch.softmax(log_w, 0)
    c = torch.cumsum(w, 0)
    c[-1] = 1.0
    u = (torch.rand(1, generator=generator, dtype=torch.float64) + torch.arange(n, dtype=torch.float64)) / n
    return torch.searchsorted(c, u).clamp_(max=len(w) - 1)


def weighted_covariance(x: torch.Tensor, log_w: torch.Tensor, wrap: torch.Tensor | None = None) -> torch.Tensor:
    """``(D, D)`` covariance of ``x (N, D)`` under the normalised weights (eq 4.33 with the
    weights of the set, i.e. the covariance of the set after resampling).  Dimensions flagged
    in ``wrap (D,)`` (pelvis rotations, which wrap at +-pi) are taken as offsets from the
    heaviest particle, wrapped: a set straddling +-pi keeps its true spread."""
    w = torch.softmax(log_w, 0)
    if wrap is not None and bool(wrap.any()):
        ref = x[int(torch.argmax(log_w))]
        x = torch.where(wrap, ref + wrap_angle(x - ref), x)
    mu = (w[:, None] * x).sum(0)
    d = x - mu
    return (w[:, None] * d).T @ d


def gaussian_noise(n: int, cov: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """``(n, D)`` samples of N(0, cov): standard normal draws times the Cholesky factor L,
    L L^T = cov.  Dimensions of zero variance (parameters the motion model does not move, sigma
    0, in which every particle agrees) get no noise; ``cov`` must be positive definite over the
    others (the samplers add a floor to a set's covariance).  Thesis eqs 4.35-4.37 factor cov by
    its eigendecomposition; every factor A with A A^T = cov draws the same distribution, and the
    Cholesky factor is unique, so the fused numba path (:func:`.layer_kernels.set_diffusion`)
    turns the same draws into the same samples."""
    keep = (cov.diagonal() > 0).nonzero()[:, 0]
    L = torch.zeros_like(cov)
    L[keep[:, None], keep[None, :]] = torch.linalg.cholesky(cov[keep][:, keep])
    z = torch.randn(n, cov.shape[0], generator=generator, dtype=torch.float64)
    return z @ L.T
