"""The neural next-pose model as a proposal inside the tracker (beside the graph's predictions).

:class:`NeuralProposal` follows the tracker's estimates like the graph predictor does: it keeps
the snippet of the recent estimates (eqs 6.1-6.4, in the frame the checkpoint was trained in),
asks the ``next_pose`` :class:`~.neural.SnippetMLP` for the joints of the next kept pose, and
turns them into reduced poses of the tracker's d.o.f. set by inverse kinematics: Gauss-Newton
steps from the current estimate on the 28 part origins, with the Jacobian by finite
differences of the batched numba forward kinematics (one batch of D + 1 poses per step, well
under a millisecond), damped and clamped to the joint limits.  The model predicts the next
*kept* pose (one that moved >= 2 cm), so the proposals are the current estimate moved by
``fractions`` (half and all) of the predicted motion.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..body import BodyModel, PoseSpace
from ..body.kinematics_fast import FastKinematics
from ..errors import InputError
from .neural import load_checkpoint, newest_pose
from .snippets import N_JOINTS, SnippetHistory, null_pelvis_rotation, pelvis_offsets, snippet_rotations


class NeuralProposal:
    """Proposals of a next-pose checkpoint for one tracked sequence.

    Args:
        checkpoint: a ``next_pose`` checkpoint (``training/``, e.g. checkpoints/next_pose_cmu13.pt);
        model, space, template: the tracking body, its d.o.f. set and the full-pose template.
    """

    def __init__(self, checkpoint: str | Path, model: BodyModel, space: PoseSpace, template: torch.Tensor,
                 fractions: tuple[float, ...] = (0.5, 1.0), steps: int = 3, damping: float = 1e-4):
        self.net, kind, meta = load_checkpoint(checkpoint)
        if kind != "next_pose":
            raise InputError(f"{checkpoint}: a {kind!r} checkpoint; the tracker needs a next_pose model")
        self.frame = meta.get("snippet_frame", "pelvis")
        s = self.net.config["dim"] // (N_JOINTS * 3)
        self.model, self.space = model, space
        self.fk = FastKinematics(model, space, template)
        self.offsets = pelvis_offsets(model)
        self.null = null_pelvis_rotation(model)
        self.history = SnippetHistory(s, 0.02, self.offsets, self.frame, self.null)
        self.fractions, self.steps, self.damping = tuple(fractions), int(steps), float(damping)
        self._out: dict = {}                                      # FK output buffers by batch size
        # the MLP in numpy: a torch call between numba's parallel kernels makes the two thread
        # pools wait on each other (measured: 3 ms per FK call instead of 0.1 ms)
        lin = [m for m in self.net.net if isinstance(m, torch.nn.Linear)]
        self._layers = [(m.weight.detach().double().numpy().T.copy(), m.bias.detach().double().numpy()) for m in lin]
        self._norm = (self.net.mean.double().numpy(), self.net.std.double().numpy())

    def observe(self, reduced: torch.Tensor) -> None:
        """Record the frame's estimate ``(D,)``."""
        self.history.push(self._joints(reduced.detach().double().numpy()[None])[0])

    def _joints(self, x: np.ndarray) -> np.ndarray:
        """``(N, 28, 3)`` part origins of reduced poses ``x (N, D)``."""
        out = self._out[len(x)] = self.fk(x, self._out.get(len(x)))
        return out.translations.numpy().astype(np.float64)

    def predicted_joints(self) -> np.ndarray | None:
        """``(28, 3)`` world joints of the next kept pose (None before the first estimate)."""
        q = self.history.snippet()
        if q is None:
            return None
        h = (q.astype(np.float64) - self._norm[0]) / self._norm[1]
        for k, (W, b) in enumerate(self._layers):
            h = h @ W + b
            if k < len(self._layers) - 1:
                h = np.maximum(h, 0.0)                                     # ReLU (dropout: eval mode)
        rel = (newest_pose(q[None])[0] + h).reshape(N_JOINTS, 3)       # the next pose, snippet frame
        newest = self.history.kept[-1]
        R = snippet_rotations(newest[None], self.offsets, self.frame, self.null)[0]
        return newest[0] + rel @ R.T                              # p = o + R (R^T (p - o))

    def propose(self, current: torch.Tensor) -> torch.Tensor:
        """``(K, D)`` reduced proposals from the estimate ``current (D,)`` (empty before the
        first estimate)."""
        target = self.predicted_joints()
        if target is None:
            return torch.empty(0, self.space.dim, dtype=torch.float64)
        x0 = current.detach().double().numpy()
        now = self._joints(x0[None])[0]
        return torch.from_numpy(np.stack([self.inverse_kinematics(x0, now + f * (target - now))
                                          for f in self.fractions]))

    def inverse_kinematics(self, x: np.ndarray, target: np.ndarray, steps: int | None = None,
                           h: float = 1e-3) -> np.ndarray:
        """``(D,)`` reduced pose near ``x`` whose part origins fit ``target (28, 3)``
        (``steps`` damped Gauss-Newton steps, default the proposal's; finite-difference
        Jacobian; clamped to the limits)."""
        lo, hi = self.space.lower.double().numpy(), self.space.upper.double().numpy()
        x = x.copy()
        D = len(x)
        for _ in range(self.steps if steps is None else steps):
            batch = np.repeat(x[None], D + 1, 0)
            batch[1:] += np.eye(D) * h
            j = self._joints(batch).reshape(D + 1, -1)
            r = (target.reshape(-1) - j[0])
            J = (j[1:] - j[0]).T / h                               # (84, D)
            A = J.T @ J
            step = np.linalg.solve(A + self.damping * np.trace(A) / D * np.eye(D), J.T @ r)
            x = np.clip(x + step, lo, hi)
        return x
