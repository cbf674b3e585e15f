"""The silhouette rasteriser API: shape errors of particle poses against foreground masks.

``SilhouetteRenderer(cameras, ellipsoids).score(kin, obs)`` returns, per particle and camera,
the shape error e_s = COUNT(XOR(I_P, I_F)) of eq 4.26 together with COUNT(I_P) and
COUNT(AND(I_P, I_F)), without materialising full images (numba backend) or in bounded chunks
(torch backend).  ``parts=`` renders only the ellipsoids of those body parts (partitioned
sampling).  Both backends follow the pixel rule of :mod:`.conics` and agree exactly.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..body.kinematics import Kinematics
from ..body.kinematics_fast import FastKinematics
from ..body.outer import Ellipsoids
from ..cameras.camera import Camera
from ..errors import InputError
from ..observe.masks import ForegroundObservation, unpack_rows
from . import kernels
from .conics import NEAR, CameraMatrices, ellipse_conics, posed_ellipsoids
from .reference import reference_masks, reference_scores

BACKENDS = ("numba", "torch")


@dataclass(frozen=True)
class ShapeScores:
    """Per particle and camera: ``error`` = COUNT(XOR(I_P, I_F)), ``projected`` = COUNT(I_P),
    ``overlap`` = COUNT(AND(I_P, I_F)); all ``(N, C)`` int64, blocked pixels excluded."""

    error: torch.Tensor
    projected: torch.Tensor
    overlap: torch.Tensor

    @property
    def total(self) -> torch.Tensor:
        """``(N,)`` e_s over all cameras (the masks of all cameras stitched together)."""
        return self.error.sum(1)


class SilhouetteRenderer:
    """Rasterises the outer ellipsoids of posed bodies into C cameras.

    Args:
        cameras: calibrated pinhole cameras (zero distortion unless ``allow_distortion``).
        ellipsoids: the outer primitives (:meth:`torchmocap.body.outer.OuterShape.primitives`).
        backend: ``"numba"`` (fast CPU kernel) or ``"torch"`` (reference; any device).
        near: ellipsoids not entirely this far (m) in front of a camera are not drawn.
        chunk: particles per chunk of the torch backend (bounds its memory).
    """

    def __init__(self, cameras: list[Camera], ellipsoids: Ellipsoids, *, backend: str = "numba",
                 near: float = NEAR, allow_distortion: bool = False, chunk: int = 32):
        if backend not in BACKENDS:
            raise InputError(f"unknown rasteriser backend {backend!r}; choose one of {BACKENDS}")
        self.cameras = list(cameras)
        self.ellipsoids = ellipsoids
        self.backend = backend
        self.near = float(near)
        self.chunk = int(chunk)
        self.matrices = CameraMatrices.from_cameras(self.cameras, allow_distortion)
        self.sizes = self.matrices.sizes
        self._arg_cache: dict = {}
        self._last_parts: tuple = (object(), None)     # (parts object, its kernel arrays)
        self._checked_obs = None                       # the observation last checked against the cameras

    def observe(self, foreground, blocking=None) -> ForegroundObservation:
        """Preprocess one frame's C foreground masks (and optional blocking layers I_B)."""
        return ForegroundObservation.build(self.sizes, foreground, blocking)

    def _ellipsoids(self, parts) -> Ellipsoids:
        if parts is None:
            return self.ellipsoids
        ell = self.ellipsoids.subset(parts)
        if len(ell.names) == 0:
            raise InputError(f"no outer ellipsoid is attached to the parts {list(parts)}")
        return ell

    def _ellipsoid_args(self, parts) -> tuple:
        """Kernel arrays (parts, centres, radii) of the ellipsoids of ``parts``, cached: a
        tracker renders the same few part subsets thousands of times."""
        last, last_args = self._last_parts
        if parts is last:              # a sampler stage scores the same part set layer after layer
            return last_args
        key = None if parts is None else tuple(sorted(int(p) for p in parts))
        args = self._arg_cache.get(key)
        if args is None:
            ell = self._ellipsoids(parts)
            args = (ell.parts.numpy().astype(np.int64), np.ascontiguousarray(ell.centres.double().numpy()),
                    np.ascontiguousarray(ell.radii.double().numpy()))
            self._arg_cache[key] = args
        if parts is None or isinstance(parts, (tuple, frozenset)):     # immutable: safe to know by identity
            self._last_parts = (parts, args)
        return args

    def _pose_args(self, kin: Kinematics, parts) -> tuple:
        R = np.ascontiguousarray(kin.rotations.detach().cpu().numpy())
        T = np.ascontiguousarray(kin.translations.detach().cpu().numpy())
        return (R, T, *self._ellipsoid_args(parts))

    def _check_obs(self, obs: ForegroundObservation) -> None:
        if obs is self._checked_obs:   # one frame's observation is scored a hundred times
            return
        if not np.array_equal(obs.sizes, self.sizes):
            raise InputError(f"observation image sizes {obs.sizes.tolist()} do not match the "
                             f"cameras {self.sizes.tolist()}")
        self._checked_obs = obs

    def _conics(self, kin: Kinematics, ell: Ellipsoids):
        centres, axes = posed_ellipsoids(kin, ell)
        return ellipse_conics(centres, axes, self.matrices, self.near)

    def conics(self, kin: Kinematics, parts=None):
        """The image ellipses (:class:`~.conics.Conics`) of the posed bodies."""
        return self._conics(kin, self._ellipsoids(parts))

    def _frame_args(self, obs: ForegroundObservation) -> tuple:
        """The score kernels' arguments after the poses' and before the outputs."""
        return (self.matrices.KR, self.matrices.Kt, self.sizes, self.near, obs.bits_fb, obs.bits_b,
                obs.blocking is not None, obs.n_foreground)

    def _run_score_kernel(self, kernel, pose_args: tuple, n: int, obs: ForegroundObservation) -> ShapeScores:
        """Run a numba score kernel whose arguments start with ``pose_args`` for n particles."""
        err, proj, ovl = (np.empty((n, len(self.cameras)), np.int64) for _ in range(3))
        kernel(*pose_args, *self._frame_args(obs), err, proj, ovl, kernels.block_size(n))
        return ShapeScores(torch.from_numpy(err), torch.from_numpy(proj), torch.from_numpy(ovl))

    def score_pose_args(self, fk: FastKinematics, obs: ForegroundObservation, parts=None) -> tuple:
        """The arguments of :func:`~.kernels.score_poses_kernel` between the poses and the
        outputs, for numba code that scores poses itself (the fused annealing layers of
        :func:`torchmocap.track.layer_kernels.anneal_layers`); numba backend only."""
        if self.backend != "numba":
            raise InputError(f"the fused scoring path needs the numba backend, not {self.backend!r}")
        self._check_obs(obs)
        return (fk.kernel_args(), *self._ellipsoid_args(parts), *self._frame_args(obs))

    def score(self, kin: Kinematics, obs: ForegroundObservation, parts=None) -> ShapeScores:
        """Shape errors of the N posed bodies in ``kin`` against ``obs``."""
        self._check_obs(obs)
        if self.backend == "torch":
            dev = kin.rotations.device
            fg = [torch.as_tensor(m, device=dev) for m in obs.foreground]
            bl = None if obs.blocking is None else [torch.as_tensor(m, device=dev) for m in obs.blocking]
            err, proj, ovl = reference_scores(self._conics(kin, self._ellipsoids(parts)), self.sizes,
                                              fg, bl, self.chunk)
            return ShapeScores(err, proj, ovl)
        return self._run_score_kernel(kernels.score_kernel, self._pose_args(kin, parts),
                                      kin.rotations.shape[0], obs)

    def score_poses(self, x, fk: FastKinematics, obs: ForegroundObservation, parts=None) -> ShapeScores:
        """The whole scoring path for ``(N, D)`` reduced poses: forward kinematics (``fk``),
        projection and rasterised XOR error.  The numba backend fuses all three in one kernel;
        the torch backend scores ``fk(x)``."""
        if self.backend == "torch":
            return self.score(fk(x), obs, parts)
        xa = fk.check_poses(x)
        self._check_obs(obs)
        return self._run_score_kernel(kernels.score_poses_kernel,
                                      (xa, fk.kernel_args(), *self._ellipsoid_args(parts)), len(xa), obs)

    def render(self, kin: Kinematics, parts=None) -> torch.Tensor:
        """Full projection masks ``(N, C, H_max, W_max)`` bool (zero padded for smaller cameras).
        Meant for small N: visualisation and synthetic observations."""
        N, C = kin.rotations.shape[0], len(self.cameras)
        Hm, Wm = int(self.sizes[:, 1].max()), int(self.sizes[:, 0].max())
        if self.backend == "torch":
            con = self._conics(kin, self._ellipsoids(parts))
            out = torch.zeros(N, C, Hm, Wm, dtype=torch.bool, device=con.coef.device)
            for c, (w, h) in enumerate(self.sizes):
                out[:, c, :h, :w] = reference_masks(con, self.sizes, c)
            return out
        bits = np.zeros((N, C, Hm, (Wm + 63) // 64), np.uint64)
        kernels.mask_kernel(*self._pose_args(kin, parts), self.matrices.KR, self.matrices.Kt, self.sizes,
                            self.near, bits)
        return torch.from_numpy(unpack_rows(bits, Wm))
