"""From shape errors to particle weights (thesis eqs 4.27-4.30, 5.2-5.4).

Errors are mapped relative to the current particle set (eq 4.27: best particle 1, worst 0),
sharpened to steer the survival diagnostic D (eq 4.28) with ``w^beta`` (eq 4.29) or
``1 - (1 - w^a)^b`` (eq 4.30), and handed to the samplers as normalised log weights.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..errors import InputError, check_finite

SHARPENING = ("power", "ab", "none")


def relative_weights(errors: torch.Tensor) -> torch.Tensor:
    """Eq 4.27: ``w = 1 - (e - min e) / (max e - min e)`` for ``(N,)`` errors (float64).
    If every error is equal, every weight is 1."""
    if errors.ndim != 1 or errors.numel() == 0:
        raise InputError(f"errors must be a non-empty (N,) tensor, got shape {tuple(errors.shape)}")
    e = errors.double()
    check_finite("errors", e)
    lo, hi = e.min(), e.max()
    if hi == lo:
        return torch.ones_like(e)
    return 1.0 - (e - lo) / (hi - lo)


def sharpen_power(w: torch.Tensor, beta: float = 8.0) -> torch.Tensor:
    """Eq 4.29: ``w^beta`` (beta > 1 fewer survivors, beta < 1 more)."""
    if beta <= 0:
        raise InputError(f"beta must be positive, got {beta}")
    return w ** beta


def sharpen_ab(w: torch.Tensor, a: float = 16.0, b: float = 8.0) -> torch.Tensor:
    """Eq 4.30: ``1 - (1 - w^a)^b``."""
    if a <= 0 or b <= 0:
        raise InputError(f"a and b must be positive, got a={a}, b={b}")
    return 1.0 - (1.0 - w ** a) ** b


def normalised_log_weights(w: torch.Tensor) -> torch.Tensor:
    """``(N,)`` non-negative weights -> log of the weights normalised to sum 1 (zeros -> -inf)."""
    if bool((w < 0).any()) or not bool((w > 0).any()):
        raise InputError("weights must be non-negative with at least one positive weight")
    logw = torch.log(w.double())
    return logw - torch.logsumexp(logw, 0)


def survival_diagnostic(log_weights: torch.Tensor) -> float:
    """Eq 4.28: ``D = 1 / sum w^2`` of the normalised weights (the effective sample size)."""
    return float(torch.exp(-torch.logsumexp(2.0 * log_weights, 0)))


def combine_weights(w_shape: torch.Tensor, w_appearance: torch.Tensor, alpha: float = 0.7,
                    beta: float = 0.3) -> torch.Tensor:
    """Eq 5.4: ``alpha * w_s + beta * w_a`` (both from :func:`relative_weights`)."""
    return alpha * w_shape + beta * w_appearance


@dataclass(frozen=True)
class WeightFunction:
    """Errors -> normalised log weights, as configured for a sampler.

    sharpening: ``"power"`` (eq 4.29 with ``beta``), ``"ab"`` (eq 4.30 with ``a``, ``b``) or
    ``"none"``.  Defaults are the thesis's (beta = 8; a = 16, b = 8).
    """

    sharpening: str = "power"
    beta: float = 8.0
    a: float = 16.0
    b: float = 8.0

    def __post_init__(self):
        if self.sharpening not in SHARPENING:
            raise InputError(f"unknown sharpening {self.sharpening!r}; choose one of {SHARPENING}")

    def weights(self, errors: torch.Tensor) -> torch.Tensor:
        """``(N,)`` sharpened relative weights in [0, 1]."""
        w = relative_weights(errors)
        if self.sharpening == "power":
            return sharpen_power(w, self.beta)
        if self.sharpening == "ab":
            return sharpen_ab(w, self.a, self.b)
        return w

    def __call__(self, errors: torch.Tensor) -> torch.Tensor:
        """``(N,)`` errors -> ``(N,)`` normalised log weights."""
        return normalised_log_weights(self.weights(errors))
