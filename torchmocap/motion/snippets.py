"""Motion snippets (thesis 6.1.1, eqs 6.1-6.5): short joint-position histories in a body frame
of their newest pose.

Everything here works on joint tracks, ``positions (T, 28, 3)`` of the 28 part origins in world
metres (z up), whatever the source (our pose files through forward kinematics, our BVH,
TUM-kitchen CSV).  The pelvis frame H_BEC of every pose is recovered from the joints themselves:
BEC's children ULW, OSL and OSR sit at fixed offsets in the pelvis frame, so the rotation that
maps those offsets onto the observed vectors (Kabsch) is R_BEC, exactly for our skeleton and as
a best fit for others.

Two snippet frames (:data:`FRAMES`), origin the pelvis joint either way:
  ``"pelvis"``   the thesis's frame, R_BEC itself (eqs 6.1-6.4); the default here and of motion
                 graphs, whose informed predictions it serves better (see below);
  ``"heading"``  R_BEC's rotation about the vertical only: the null pose's pelvis frame turned
                 to the pelvis's heading; the default of activity recognition.  The pelvis
                 orientation recovered from tracked joints is noisy (its three children are
                 10-20 cm from it, so 1 cm of joint error tilts it by several degrees, which
                 moves a hand a metre away by 5 cm or more); a gravity-aligned frame keeps the
                 torso's lean in the joint positions instead of in the frame.  Measured on the CMU exercise sessions
                 (benchmarks/activity_eval.py): cross-subject recognition on tracked joints
                 8.5 % -> 49 %, same subject 93.8 % -> 95 %.  For the tracker's informed
                 prediction (benchmarks/informed_eval.py, 13_30 with the graph of tracked
                 13_29) it matched more frames (71.8 % instead of 70.0 %) but predicted worse
                 motion: +7.7 mm joint error against uninformed tracking instead of +2.6 mm.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..body import BodyModel
from ..errors import FormatError, InputError

#: the 28 part origins a snippet holds, in the order of the body tables
N_JOINTS = 28
#: children of the pelvis whose offsets fix its orientation
FRAME_JOINTS = ("ULW", "OSL", "OSR")
#: snippet frames (see the module docstring)
FRAMES = ("pelvis", "heading")


@dataclass(frozen=True)
class JointTrack:
    """A sequence of poses as joint positions: ``positions (T, 28, 3)`` world metres of the part
    origins (body-table order), the frame rate, a name for messages and, when the source has
    them, the full poses ``(T, 87)`` (motion graphs that predict poses need them)."""

    positions: np.ndarray
    fps: float
    name: str = "<track>"
    poses: np.ndarray | None = None

    def __post_init__(self):
        p = np.asarray(self.positions)
        if p.ndim != 3 or p.shape[1:] != (N_JOINTS, 3):
            raise InputError(f"{self.name}: joint positions must be (T, {N_JOINTS}, 3), got {p.shape}")
        if len(p) == 0:
            raise InputError(f"{self.name}: no frames")
        if not np.isfinite(p).all():
            raise InputError(f"{self.name}: non-finite joint position in frame "
                             f"{int(np.argwhere(~np.isfinite(p))[0, 0])}")
        if not self.fps > 0:
            raise InputError(f"{self.name}: frame rate must be positive, got {self.fps}")
        if self.poses is not None and np.shape(self.poses) != (len(p), 87):
            raise InputError(f"{self.name}: poses must be ({len(p)}, 87), got {np.shape(self.poses)}")

    def __len__(self) -> int:
        return len(self.positions)

    @staticmethod
    def from_poses(model: BodyModel, poses: torch.Tensor, fps: float, name: str = "<poses>") -> "JointTrack":
        """Part origins of ``poses (T, 87)`` posed on ``model``."""
        with torch.no_grad():
            pos = model(poses.double()).translations.numpy()
        return JointTrack(pos, float(fps), name, poses.detach().double().numpy())


def load_joint_track(path: str | Path, model: BodyModel | None = None) -> JointTrack:
    """A joint track from a native pose file (``.npz``, posed on its own body or on ``model``),
    one of our BVH files (``.bvh``, joints named after our body parts) or a TUM-kitchen
    ``poses.csv`` (or a sequence folder holding one).  Raises :class:`FormatError` naming the
    file when its joints are not ours."""
    from ..io._text import Y_UP_TO_Z_UP
    from ..io.bvh import read_bvh
    from ..io.kitchen import read_kitchen_poses
    from ..io.poses import load_pose_sequence

    path = Path(path)
    names = list(BodyModel().tables.part_names) if model is None else list(model.tables.part_names)
    if path.is_dir():
        path = path / "poses.csv"
    suffix = path.suffix.lower()
    if not path.exists():
        raise FileNotFoundError(f"pose file {path} not found")
    if suffix == ".npz":
        seq = load_pose_sequence(path)
        return JointTrack.from_poses(model or seq.model(), seq.poses, seq.fps, str(path))
    if suffix == ".bvh":
        m = read_bvh(path)
        missing = [n for n in names if n not in m.names]
        if missing:
            raise FormatError(path, f"BVH joints {missing[:4]}... are not torchmocap body parts; "
                              "retarget foreign skeletons first (torchmocap retarget)")
        pos = m.positions(0.01) @ Y_UP_TO_Z_UP.T                     # our BVH files are in cm, y up
        return JointTrack(pos[:, [m.names.index(n) for n in names]], 1.0 / m.frame_time, str(path))
    if suffix == ".csv":
        return kitchen_joint_track(read_kitchen_poses(path), path, names)
    raise InputError(f"{path}: unknown pose file type (expected .npz, .bvh, .csv or a sequence folder)")


def kitchen_joint_track(k, path: str | Path, names: list[str] | None = None) -> JointTrack:
    """The joint track of TUM-kitchen poses ``k`` (:class:`~torchmocap.io.kitchen.KitchenPoses`
    read from ``path``): columns reordered to the body parts ``names`` (default: ours), frame
    rate from the time column (25 Hz if it has none)."""
    names = list(BodyModel().tables.part_names) if names is None else names
    missing = [n for n in names if n not in k.joint_names]
    if missing:
        raise FormatError(path, f"columns for the body parts {missing[:4]} are missing")
    dt = np.diff(k.time)
    fps = 1.0 / float(np.median(dt)) if len(dt) and np.median(dt) > 0 else 25.0
    return JointTrack(k.positions[:, [k.joint_names.index(n) for n in names]], fps, str(path))


def pelvis_offsets(model: BodyModel | None = None) -> np.ndarray:
    """``(3, 3)`` offsets (rows ULW, OSL, OSR) of the pelvis's children in the pelvis frame."""
    model = model or BodyModel()
    with torch.no_grad():
        k = model(torch.zeros(1, model.full_dim, dtype=torch.float64))
    names = list(model.tables.part_names)
    R0, o0 = k.rotations[0, 0].numpy(), k.translations[0, 0].numpy()
    return np.stack([R0.T @ (k.translations[0, names.index(n)].numpy() - o0) for n in FRAME_JOINTS])


def pelvis_rotations(positions: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """``(T, 3, 3)`` pelvis rotations R_BEC (pelvis axes as columns, in world coordinates) that
    best map ``offsets (3, 3)`` onto the observed child vectors of ``positions (T, 28, 3)``
    (Kabsch, proper rotations only)."""
    idx = [1, 10, 14]                                   # ULW, OSL, OSR in body-table order
    v = positions[:, idx] - positions[:, :1]            # (T, 3, 3) observed, rows = children
    H = np.einsum("ka,tkb->tab", offsets, v)            # sum_k offset_k v_k^T
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("tab,tbc->tac", U, Vt)))
    D = np.ones((len(v), 3))
    D[:, 2] = d
    return np.einsum("tba,tb,tcb->tac", Vt, D, U)       # R = V diag(1,1,d) U^T


def null_pelvis_rotation(model: BodyModel | None = None) -> np.ndarray:
    """``(3, 3)`` R_BEC of the null pose (the body standing upright)."""
    model = model or BodyModel()
    with torch.no_grad():
        return model(torch.zeros(1, model.full_dim, dtype=torch.float64)).rotations[0, 0].numpy()


def check_frame(frame: str) -> str:
    if frame not in FRAMES:
        raise InputError(f"unknown snippet frame {frame!r}; choose one of {FRAMES}")
    return frame


def snippet_rotations(positions: np.ndarray, offsets: np.ndarray, frame: str = "pelvis",
                      null: np.ndarray | None = None) -> np.ndarray:
    """``(T, 3, 3)`` snippet frames (axes as columns, world coordinates) of ``positions
    (T, 28, 3)``: R_BEC (``"pelvis"``) or ``Rz(yaw) R0`` (``"heading"``), R0 the null pose's
    R_BEC (``null``, default our body's) and yaw the twist about z of R_BEC R0^T."""
    R = pelvis_rotations(positions, offsets)
    if check_frame(frame) == "pelvis":
        return R
    R0 = null_pelvis_rotation() if null is None else null
    rel = R @ R0.T
    yaw = np.arctan2(rel[:, 1, 0] - rel[:, 0, 1], rel[:, 0, 0] + rel[:, 1, 1])
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.zeros((len(yaw), 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -s, s, c, 1.0
    return Rz @ R0


def moving_frames(positions: np.ndarray, min_move: float = 0.02) -> np.ndarray:
    """Indices of the frames kept for snippets: the first, then every frame whose mean joint
    distance to the last kept frame is at least ``min_move`` metres (thesis 6.1.1: poses that
    moved less than 2 cm are dropped, which also roughly normalises the speed)."""
    keep = [0]
    last = positions[0]
    for t in range(1, len(positions)):
        if np.linalg.norm(positions[t] - last, axis=-1).mean() >= min_move:
            keep.append(t)
            last = positions[t]
    return np.array(keep, dtype=np.int64)


class SnippetHistory:
    """The online twin of :func:`moving_frames` + :func:`snippet`: the last ``s`` kept poses of
    a sequence arriving frame by frame (a pose is kept when it moved at least ``min_move`` from
    the last kept one) and the snippet they form."""

    def __init__(self, s: int = 7, min_move: float = 0.02, offsets: np.ndarray | None = None,
                 frame: str = "pelvis", null: np.ndarray | None = None):
        self.s = int(s)
        self.min_move = float(min_move)
        self.offsets = pelvis_offsets() if offsets is None else offsets
        self.frame = check_frame(frame)
        self.null = null_pelvis_rotation() if null is None else null
        self.kept: list[np.ndarray] = []

    def push(self, joints: np.ndarray) -> bool:
        """Offer one frame's joints ``(28, 3)``; returns whether it was kept."""
        joints = np.asarray(joints, np.float64)
        if self.kept and np.linalg.norm(joints - self.kept[-1], axis=-1).mean() < self.min_move:
            return False
        self.kept.append(joints)
        del self.kept[:-self.s]
        return True

    def snippet(self) -> np.ndarray | None:
        """The current snippet ``(s * 28 * 3,)`` (None before the first frame)."""
        if not self.kept:
            return None
        h = np.asarray(self.kept)
        return snippet(h, snippet_rotations(h[-1:], self.offsets, self.frame, self.null)[0], self.s)


def snippet(history: np.ndarray, rotation: np.ndarray, s: int) -> np.ndarray:
    """Eqs 6.1-6.4: ``(s * 28 * 3,)`` float32 joint positions of the last ``s`` poses of
    ``history (n, 28, 3)`` (oldest first; padded with the oldest when n < s) relative to the
    snippet frame (``rotation (3, 3)``, origin the pelvis joint) of the newest pose."""
    if len(history) >= s:
        h = history[-s:]
    else:
        h = np.concatenate([np.repeat(history[:1], s - len(history), 0), history])
    rel = (h - history[-1, 0]) @ rotation              # R^T (p - o) for every joint (row vectors)
    return rel.reshape(-1).astype(np.float32)


def track_snippets(track: JointTrack, s: int = 7, min_move: float = 0.02,
                   offsets: np.ndarray | None = None,
                   frame: str = "pelvis") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Snippets of a whole track in the snippet ``frame`` (:data:`FRAMES`).

    Returns ``kept (K,)`` the frames kept by :func:`moving_frames`, ``vertex_snippets (K, d)``
    the snippet of every kept frame over the kept history, and ``frame_vertex (T,)`` for every
    frame the index into ``kept`` of the last kept frame at or before it (the snippet that
    describes its motion)."""
    if s < 1:
        raise InputError(f"snippet length s must be >= 1, got {s}")
    pos = np.asarray(track.positions, dtype=np.float64)
    kept = moving_frames(pos, min_move)
    R = snippet_rotations(pos[kept], pelvis_offsets() if offsets is None else offsets, frame)
    hist = pos[kept]
    snips = np.stack([snippet(hist[max(0, i - s + 1):i + 1], R[i], s) for i in range(len(kept))])
    frame_vertex = np.searchsorted(kept, np.arange(len(pos)), side="right") - 1
    return kept, snips, frame_vertex


def motion_features(snippets: np.ndarray, s: int, posture_weight: float) -> np.ndarray:
    """``(n, (s + 1) * 84)`` features of flat snippets ``(n, s * 84)``: every
    joint's positions relative to its mean over the snippet (the motion), followed by
    ``posture_weight`` times that mean (the posture).  Eq 6.5 over these is
    ``(sum_t |dc_t| + w |dm|) / (s + 1)`` per joint, where eq 6.5 over the raw snippet adds the
    posture difference ``dm`` into every one of the s poses.  Activity recognition
    (``features="motion"``) and the informed prediction's matching (``match_features``) use
    them: they compare how a body moves more than how it is held."""
    x = np.asarray(snippets, np.float64).reshape(len(snippets), s, -1)
    mean = x.mean(1, keepdims=True)
    return np.concatenate([x - mean, posture_weight * mean], 1).reshape(len(x), -1)


def snippet_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Eq 6.5: the mean Euclidean distance (m) between corresponding joints of two snippets
    (flat ``(s * 28 * 3,)`` vectors).  The obvious reference of the fast index metric."""
    d = (np.asarray(a, np.float64) - np.asarray(b, np.float64)).reshape(-1, 3)
    return float(np.linalg.norm(d, axis=1).mean())
