"""Body shape: inner lengths (thesis 3.1.2) and the PCA shape space (thesis 3.2, eqs 3.17-3.21)."""
from __future__ import annotations

import numpy as np
import torch

from ..errors import InputError, check_finite, check_shape
from .tables import BodyTables


def stature(tables: BodyTables, lengths: torch.Tensor) -> float:
    """Height (m) from the top of the skull to the ball of the foot in the null pose."""
    from .kinematics import BodyModel
    model = BodyModel(tables, torch.as_tensor(lengths, dtype=torch.float64))
    j = model(torch.zeros(1, model.full_dim, dtype=torch.float64)).joints[0]
    names = model.joint_names
    return float(j[names.index("KO'"), 2] - j[names.index("FBL"), 2])


def scaled_lengths(tables: BodyTables, factor: float | None = None,
                   height: float | None = None) -> torch.Tensor:
    """``(43,)`` mean lengths (m) scaled by ``factor`` or to a null-pose ``height`` (see
    :func:`stature`; the mean male model is 1.726 m from skull top to ball of foot)."""
    mean = torch.as_tensor(tables.mean_lengths, dtype=torch.float64)
    if (factor is None) == (height is None):
        raise InputError("give exactly one of factor or height")
    if height is not None:
        factor = height / stature(tables, mean)
    if not factor > 0:
        raise InputError(f"scale factor must be positive, got {factor}")
    return mean * factor


class ShapePCA:
    """PCA of shape vectors (eqs 3.17-3.21), scikit-learn style.

    ``fit(X)`` with ``X (M, d)`` shape vectors (e.g. inner lengths of M subjects).  Learned:
    ``mean_ (d,)``, ``components_ (x, d)`` (rows e_1..e_x = W^T), ``explained_variance_ (x,)``
    (eigenvalues lambda_i) and ``explained_variance_ratio_``.
    """

    def __init__(self, *, n_components: int | None = None, variance: float | None = None):
        self.n_components = n_components
        self.variance = variance

    def fit(self, X) -> "ShapePCA":
        X = torch.as_tensor(X, dtype=torch.float64)
        check_shape("shape vectors", X, (None, None))
        check_finite("shape vectors", X)
        M, d = X.shape
        if M < 2:
            raise InputError("PCA needs at least two shape vectors")
        self.mean_ = X.mean(0)                                   # eq 3.18
        Xc = X - self.mean_
        cov = Xc.T @ Xc / (M - 1)                                # eq 3.17
        U, S, _ = torch.linalg.svd(cov)                          # eq 3.19 (symmetric PSD)
        ratio = S / S.sum() if S.sum() > 0 else torch.zeros_like(S)
        k = min(M, d)
        if self.n_components is not None:
            k = min(k, int(self.n_components))
        elif self.variance is not None:
            k = min(k, int(torch.searchsorted(ratio.cumsum(0), torch.tensor(self.variance,
                                                                              dtype=torch.float64))) + 1)
        self.components_ = U[:, :k].T
        self.explained_variance_ = S[:k]
        self.explained_variance_ratio_ = ratio[:k]
        return self

    def transform(self, X) -> torch.Tensor:
        """``(M, d)`` -> ``(M, x)``: eq 3.20, ``W^T (phi - mean)``."""
        X = torch.as_tensor(X, dtype=torch.float64)
        return (X - self.mean_) @ self.components_.T

    def inverse_transform(self, Z) -> torch.Tensor:
        """``(M, x)`` -> ``(M, d)``: eq 3.21, ``W z + mean``."""
        Z = torch.as_tensor(Z, dtype=torch.float64)
        return Z @ self.components_ + self.mean_

    def sample(self, n: int, generator: torch.Generator | None = None, scale: float = 1.0) -> torch.Tensor:
        """``(n, d)`` shapes diffused along the components with their own variance."""
        z = torch.randn(n, self.components_.shape[0], generator=generator, dtype=torch.float64)
        return self.inverse_transform(z * self.explained_variance_.sqrt() * scale)

    def save(self, path) -> None:
        np.savez(path, mean=self.mean_.numpy(), components=self.components_.numpy(),
                 explained_variance=self.explained_variance_.numpy(),
                 explained_variance_ratio=self.explained_variance_ratio_.numpy())

    @classmethod
    def load(cls, path) -> "ShapePCA":
        d = np.load(path)
        self = cls(n_components=d["components"].shape[0])
        self.mean_ = torch.from_numpy(d["mean"])
        self.components_ = torch.from_numpy(d["components"])
        self.explained_variance_ = torch.from_numpy(d["explained_variance"])
        self.explained_variance_ratio_ = torch.from_numpy(d["explained_variance_ratio"])
        return self
