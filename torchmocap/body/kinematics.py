"""Batched forward kinematics of the body model in torch (thesis eqs 3.1, 3.2, 3.7).

``H_BEC = T_BEC . W . R_BEC`` and ``H_bp = H_parent . T_bp . P'_bp . R_bp . P''_bp`` with
``R = R_b R_n R_t`` of ``r' + r~``; ``W`` is the fixed world-from-model rotation of the body
config (identity reproduces the thesis's frame exactly).  Computed level by level over
precomputed parent indices; works on any device and in float32/float64 (taken from the pose).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import torch

from ..errors import check_finite, check_shape
from .rotations import euler_to_matrix
from .tables import BodyTables, load_tables


@dataclass(frozen=True)
class Kinematics:
    """Result of forward kinematics for N poses.

    rotations: ``(N, 28, 3, 3)`` part axes (columns t, n, b) in world coordinates.
    translations: ``(N, 28, 3)`` part origins (joint positions) in world coordinates (m).
    endpoints: ``(N, 9, 3)`` Table 3.2 endpoints (head top, eyes, toes, fingertips, ...).
    """

    rotations: torch.Tensor
    translations: torch.Tensor
    endpoints: torch.Tensor

    def __getitem__(self, index) -> "Kinematics":
        """The poses selected by ``index`` (an int keeps a batch of one, a slice or index list
        selects several)."""
        if isinstance(index, int):
            index = slice(index, index + 1 if index != -1 else None)
        return Kinematics(self.rotations[index], self.translations[index], self.endpoints[index])

    @property
    def joints(self) -> torch.Tensor:
        """``(N, 37, 3)``: the 28 part origins followed by the 9 endpoints."""
        return torch.cat([self.translations, self.endpoints], 1)

    @property
    def transforms(self) -> torch.Tensor:
        """``(N, 28, 4, 4)`` homogeneous part coordinate systems H_bp."""
        N, J = self.translations.shape[:2]
        H = self.rotations.new_zeros(N, J, 4, 4)
        H[..., :3, :3] = self.rotations
        H[..., :3, 3] = self.translations
        H[..., 3, 3] = 1
        return H


class BodyModel(torch.nn.Module):
    """The RAMSIS inner model: tables as buffers, stateless forward over full poses.

    Args:
        tables: body tables (default: ``configs/body/ramsis.yaml``).
        lengths: ``(43,)`` inner lengths in metres (default: Table 3.3 mean male).
    """

    def __init__(self, tables: BodyTables | None = None, lengths: torch.Tensor | None = None):
        super().__init__()
        self.tables = tables = tables or load_tables()
        f64 = dict(dtype=torch.float64)
        self.register_buffer("parents", torch.as_tensor(tables.parents))
        self.register_buffer("offset_coeffs", torch.as_tensor(tables.offset_coeffs, **f64))
        self.register_buffer("offset_const", torch.as_tensor(tables.offset_const, **f64))
        self.register_buffer("endpoint_parents", torch.as_tensor(tables.endpoint_parents))
        self.register_buffer("endpoint_coeffs", torch.as_tensor(tables.endpoint_coeffs, **f64))
        self.register_buffer("endpoint_const", torch.as_tensor(tables.endpoint_const, **f64))
        self.register_buffer("base", torch.as_tensor(tables.base, **f64))
        self.register_buffer("P1", torch.as_tensor(tables.P1, **f64))
        self.register_buffer("P2", torch.as_tensor(tables.P2, **f64))
        self.register_buffer("world_from_model", torch.as_tensor(tables.world_from_model, **f64))
        if lengths is None:
            lengths = torch.as_tensor(tables.mean_lengths, **f64)
        check_shape("lengths", lengths, (43,))
        self.register_buffer("lengths", lengths.detach().clone().to(torch.float64))
        depth = [0] * tables.n_parts
        for j in range(1, tables.n_parts):
            depth[j] = depth[int(tables.parents[j])] + 1
        self.levels: list[list[int]] = [[j for j in range(tables.n_parts) if depth[j] == d]
                                        for d in range(max(depth) + 1)]

    @property
    def n_parts(self) -> int:
        return self.tables.n_parts

    @property
    def full_dim(self) -> int:
        return 3 + 3 * self.n_parts

    @cached_property
    def joint_names(self) -> tuple[str, ...]:
        return self.tables.part_names + self.tables.endpoint_names

    @cached_property
    def descendants(self) -> list[frozenset[int]]:
        """For each part, the set of parts in its subtree (itself included)."""
        out = [{j} for j in range(self.n_parts)]
        for j in reversed(range(1, self.n_parts)):
            out[int(self.tables.parents[j])] |= out[j]
        return [frozenset(s) for s in out]

    def offsets(self, lengths: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Part offsets ``(..., 28, 3)`` and endpoint offsets ``(..., 9, 3)`` for ``(..., 43)``
        lengths (default: the model's own)."""
        L = self.lengths if lengths is None else lengths
        t = torch.einsum("jcl,...l->...jc", self.offset_coeffs.to(L), L) + self.offset_const.to(L)
        e = torch.einsum("jcl,...l->...jc", self.endpoint_coeffs.to(L), L) + self.endpoint_const.to(L)
        return t, e

    def local_rotations(self, pose: torch.Tensor) -> torch.Tensor:
        """``(N, 87)`` full pose -> ``(N, 28, 3, 3)`` local rotations ``P' R(r' + r~) P''``."""
        angles = pose[:, 3:].reshape(pose.shape[0], self.n_parts, 3) + self.base.to(pose)
        return self.P1.to(pose) @ euler_to_matrix(angles) @ self.P2.to(pose)

    def forward(self, pose: torch.Tensor, lengths: torch.Tensor | None = None) -> Kinematics:
        """Forward kinematics of ``(N, 87)`` full poses.

        ``lengths`` is ``(43,)`` or ``(N, 43)`` (metres), default the model's lengths; it may
        require grad (shape fitting).
        """
        return self.forward_partial(pose, None, None, lengths)

    def forward_partial(self, pose: torch.Tensor, cache: Kinematics | None,
                        changed_parts, lengths: torch.Tensor | None = None) -> Kinematics:
        """Recompute only the subtrees of ``changed_parts`` (thesis 3.3.3).

        ``cache`` holds the kinematics of poses that equal ``pose`` except in the parameters of
        ``changed_parts`` (indices of parts whose rotation, or for 0 the pelvis pose, changed).
        With ``cache=None`` everything is computed.
        """
        check_shape("pose", pose, (None, self.full_dim))
        check_finite("pose", pose)
        N = pose.shape[0]
        if cache is None:
            dirty = frozenset(range(self.n_parts))
        else:
            dirty = frozenset().union(*(self.descendants[int(j)] for j in changed_parts)) \
                if len(changed_parts) else frozenset()
        L = (self.lengths if lengths is None else lengths).to(pose)
        t_loc, e_loc = self.offsets(L)
        if t_loc.ndim == 2:
            t_loc, e_loc = t_loc.expand(N, -1, -1), e_loc.expand(N, -1, -1)
        R_w: list[torch.Tensor] = [None] * self.n_parts  # type: ignore[list-item]
        t_w: list[torch.Tensor] = [None] * self.n_parts  # type: ignore[list-item]
        if cache is not None:
            for j in range(self.n_parts):
                if j not in dirty:
                    R_w[j], t_w[j] = cache.rotations[:, j], cache.translations[:, j]
        dirty_sorted = sorted(dirty)
        if dirty_sorted:
            idx = torch.tensor(dirty_sorted, device=pose.device)
            angles = pose[:, 3:].reshape(N, self.n_parts, 3)[:, idx] + self.base.to(pose)[idx]
            R_loc_d = self.P1.to(pose)[idx] @ euler_to_matrix(angles) @ self.P2.to(pose)[idx]
            R_loc = {j: R_loc_d[:, k] for k, j in enumerate(dirty_sorted)}
        for level in self.levels:
            todo = [j for j in level if j in dirty]
            if not todo:
                continue
            if todo == [0]:
                R_w[0] = self.world_from_model.to(pose) @ R_loc[0]
                t_w[0] = pose[:, :3]
                continue
            par = [int(self.tables.parents[j]) for j in todo]
            Rp = torch.stack([R_w[p] for p in par], 1)
            tp = torch.stack([t_w[p] for p in par], 1)
            Rl = torch.stack([R_loc[j] for j in todo], 1)
            off = t_loc[:, todo]
            Rn = Rp @ Rl
            tn = tp + (Rp @ off[..., None])[..., 0]
            for k, j in enumerate(todo):
                R_w[j], t_w[j] = Rn[:, k], tn[:, k]
        rotations = torch.stack(R_w, 1)
        translations = torch.stack(t_w, 1)
        ep = self.endpoint_parents.tolist()
        if cache is not None and not any(p in dirty for p in ep):
            endpoints = cache.endpoints
        else:
            endpoints = translations[:, ep] + (rotations[:, ep] @ e_loc[..., None])[..., 0]
        return Kinematics(rotations, translations, endpoints)
