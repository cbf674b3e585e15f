"""Our own pose sequences: the native ``.npz`` format and export to BVH / TUM-kitchen CSV."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..body import BodyModel
from ..errors import FormatError, InputError
from ._text import Y_UP_TO_Z_UP
from .bvh import BVHMotion, euler_channels, write_bvh
from .kitchen import write_kitchen_poses


@dataclass(frozen=True)
class PoseSequence:
    """``poses (T, 87)`` full poses, ``lengths (43,)`` (m) and the frame rate."""

    poses: torch.Tensor
    lengths: torch.Tensor
    fps: float

    def model(self, tables=None) -> BodyModel:
        return BodyModel(tables, self.lengths)


def save_pose_sequence(path: str | Path, seq: PoseSequence) -> None:
    """Write the native format (``.npz``: poses, lengths, fps, format version)."""
    np.savez(path, poses=seq.poses.detach().cpu().double().numpy(),
             lengths=seq.lengths.detach().cpu().double().numpy(), fps=float(seq.fps),
             format=np.array("torchmocap-poses-1"))


def load_pose_sequence(path: str | Path) -> PoseSequence:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"pose file {path} not found")
    try:
        d = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as e:
        raise FormatError(path, f"not a torchmocap pose file ({e})") from None
    for k in ("poses", "lengths", "fps"):
        if k not in d:
            raise FormatError(path, f"missing array {k!r}")
    poses, lengths = d["poses"], d["lengths"]
    if poses.ndim != 2 or poses.shape[1] != 87 or lengths.shape != (43,):
        raise FormatError(path, f"poses must be (T, 87) and lengths (43,), got {poses.shape}, {lengths.shape}")
    if not np.isfinite(poses).all():
        raise FormatError(path, f"non-finite pose value in frame {int(np.argwhere(~np.isfinite(poses))[0, 0])}")
    return PoseSequence(torch.from_numpy(poses), torch.from_numpy(lengths), float(d["fps"]))


_BVH_ENDPOINTS = {"SEH": "SEH'", "FBL": "FBL'", "FBR": "FBR'", "FIL": "FIL'", "FIR": "FIR'"}


def poses_to_bvh(model: BodyModel, poses: torch.Tensor, fps: float, unit: float = 100.0) -> BVHMotion:
    """BVH of our poses: a y-up skeleton (x ``unit``, default centimetres) whose rest pose is
    our null pose, joints named after the body parts, channels ``Zrotation Xrotation Yrotation``.
    Leaf parts get their Table 3.2 endpoint as End Site."""
    if poses.ndim != 2 or poses.shape[1] != model.full_dim:
        raise InputError(f"poses must be (T, {model.full_dim}), got {tuple(poses.shape)}")
    with torch.no_grad():
        kin = model(poses.double())
        rest = model(torch.zeros(1, model.full_dim, dtype=torch.float64))
    C = torch.as_tensor(Y_UP_TO_Z_UP.T)                       # z-up world -> y-up BVH
    G0 = C @ rest.rotations[0]                                  # (J, 3, 3)
    B = (C @ kin.rotations @ rest.rotations[0].transpose(-1, -2) @ C.T).numpy()  # (T, J, 3, 3)
    t_loc, e_loc = model.offsets()
    names = list(model.tables.part_names)
    parents = model.parents.tolist()
    J = len(names)
    offsets = [np.zeros(3)] + [(G0[parents[j]] @ t_loc[j]).numpy() * unit for j in range(1, J)]
    channels = [("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")] + \
               [("Zrotation", "Xrotation", "Yrotation")] * (J - 1)
    cols = [(C @ kin.translations[:, 0].T).T.numpy() * unit]
    for j in range(J):
        local = B[:, j] if parents[j] < 0 else np.swapaxes(B[:, parents[j]], -1, -2) @ B[:, j]
        cols.append(euler_channels(local, "ZXY"))
    ep_names = list(model.tables.endpoint_names)
    for part, ep in _BVH_ENDPOINTS.items():
        j = names.index(part)
        names.append(f"{part}_end")
        parents.append(j)
        offsets.append((G0[j] @ e_loc[ep_names.index(ep)]).numpy() * unit)
        channels.append(())
    return _depth_first(names, parents, offsets, channels, cols, 1.0 / fps)


def _depth_first(names, parents, offsets, channels, cols, frame_time) -> BVHMotion:
    """Reorder joints depth-first (the order of a BVH file, in which its motion columns run)."""
    children = {j: [k for k, p in enumerate(parents) if p == j] for j in range(len(names))}
    order, stack = [], [0]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(children[j]))
    new = {j: i for i, j in enumerate(order)}
    # motion columns: root position block first, then one rotation block per joint with channels
    blocks = {0: np.concatenate([cols[0], cols[1]], 1)}
    blocks.update({j: cols[j + 1] for j in range(1, len(cols) - 1)})
    motion = np.concatenate([blocks[j] for j in order if j in blocks], 1)
    return BVHMotion(tuple(names[j] for j in order),
                     np.array([-1 if parents[j] < 0 else new[parents[j]] for j in order]),
                     np.array([offsets[j] for j in order]), tuple(channels[j] for j in order),
                     motion, frame_time)


def export_bvh(path: str | Path, model: BodyModel, poses: torch.Tensor, fps: float) -> None:
    write_bvh(path, poses_to_bvh(model, poses, fps))


def export_kitchen_csv(path: str | Path, model: BodyModel, poses: torch.Tensor, fps: float) -> None:
    """``poses.csv`` with the 28 part origins (mm) in our z-up world."""
    with torch.no_grad():
        j = model(poses.double()).translations.numpy()
    write_kitchen_poses(path, model.tables.part_names, j, fps)
