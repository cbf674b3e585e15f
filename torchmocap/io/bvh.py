"""BVH motion files: any joint naming and channel order; vectorised motion parsing.

A joint's rotation channels, read left to right, compose as ``R = R_1 R_2 R_3`` (e.g.
``Zrotation Xrotation Yrotation`` -> ``Rz Rx Ry``), the usual BVH convention.  Position
channels are added to the joint's offset.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import FormatError
from ._text import floats, read_text

_CHANNELS = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")


@dataclass(frozen=True)
class BVHMotion:
    """Skeleton and motion of a BVH file (lengths in file units).

    names ``(J,)`` joints then end sites (``<parent>_end``); parents ``(J,)`` (-1 for root);
    offsets ``(J, 3)``; channels: per joint a tuple of channel names (end sites have none);
    motion ``(T, C)`` raw channel values (degrees); frame_time in seconds.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    motion: np.ndarray
    frame_time: float

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def n_frames(self) -> int:
        return self.motion.shape[0]

    def global_transforms(self, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """``(T, J, 3, 3)`` rotations and ``(T, J, 3)`` positions (file frame, x ``scale``)."""
        T, J = self.n_frames, len(self.names)
        Rg = np.zeros((T, J, 3, 3))
        pg = np.zeros((T, J, 3))
        col = 0
        for j in range(J):
            ch = self.channels[j]
            vals = self.motion[:, col:col + len(ch)]
            col += len(ch)
            trans = np.broadcast_to(self.offsets[j], (T, 3)).copy()
            rot_axes, rot_cols = "", []
            for k, c in enumerate(ch):
                if c.endswith("position"):
                    trans[:, "XYZ".index(c[0])] += vals[:, k]
                else:
                    rot_axes += c[0]
                    rot_cols.append(k)
            if rot_axes:
                R = Rotation.from_euler(rot_axes, vals[:, rot_cols], degrees=True).as_matrix()
            else:
                R = np.broadcast_to(np.eye(3), (T, 3, 3))
            p = int(self.parents[j])
            if p < 0:
                Rg[:, j], pg[:, j] = R, trans * scale
            else:
                Rg[:, j] = Rg[:, p] @ R
                pg[:, j] = pg[:, p] + np.einsum("tab,tb->ta", Rg[:, p], trans) * scale
        return Rg, pg

    def positions(self, scale: float = 1.0) -> np.ndarray:
        """``(T, J, 3)`` joint and end-site positions in the file's frame, times ``scale``."""
        return self.global_transforms(scale)[1]


def read_bvh(path: str | Path) -> BVHMotion:
    """Parse a BVH file; errors name the file and line."""
    path = Path(path)
    text = read_text(path)
    lines = text.splitlines()
    names, parents, offsets, channels = [], [], [], []
    stack: list[int] = []
    pending: int | None = None
    if not lines or lines[0].strip() != "HIERARCHY":
        raise FormatError(path, "a BVH file starts with HIERARCHY", line=1)
    i = 1
    while i < len(lines):
        tok = lines[i].split()
        ln = i + 1
        i += 1
        if not tok:
            continue
        key = tok[0]
        if key in ("ROOT", "JOINT"):
            if key == "ROOT" and names:
                raise FormatError(path, "a second ROOT is not supported", line=ln)
            if key == "JOINT" and not stack:
                raise FormatError(path, "JOINT outside the ROOT's braces", line=ln)
            if len(tok) < 2:
                raise FormatError(path, f"{key} without a name", line=ln)
            names.append(" ".join(tok[1:]))
            parents.append(stack[-1] if stack else -1)
            offsets.append(None)
            channels.append(())
            pending = len(names) - 1
        elif key == "End":
            parent = stack[-1] if stack else -1
            if parent < 0:
                raise FormatError(path, "End Site outside a joint", line=ln)
            names.append(f"{names[parent]}_end")
            parents.append(parent)
            offsets.append(None)
            channels.append(())
            pending = len(names) - 1
        elif key == "{":
            if pending is None:
                raise FormatError(path, "unexpected '{'", line=ln)
            stack.append(pending)
            pending = None
        elif key == "}":
            if not stack:
                raise FormatError(path, "unbalanced '}'", line=ln)
            j = stack.pop()
            if offsets[j] is None:
                raise FormatError(path, f"joint {names[j]!r} has no OFFSET", line=ln)
        elif key == "OFFSET":
            if not stack or len(tok) != 4:
                raise FormatError(path, "OFFSET needs 3 numbers inside a joint", line=ln)
            offsets[stack[-1]] = floats(path, tok[1:], ln, "OFFSET")
        elif key == "CHANNELS":
            if not stack or len(tok) < 2:
                raise FormatError(path, "CHANNELS outside a joint", line=ln)
            try:
                n = int(tok[1])
            except ValueError:
                raise FormatError(path, f"channel count {tok[1]!r} is not an integer", line=ln) from None
            ch = tuple(tok[2:])
            if len(ch) != n:
                raise FormatError(path, f"CHANNELS says {n} but lists {len(ch)}", line=ln)
            unknown = [c for c in ch if c not in _CHANNELS]
            if unknown:
                raise FormatError(path, f"unknown channel {unknown[0]!r}", line=ln)
            channels[stack[-1]] = ch
        elif key == "MOTION":
            break
        else:
            raise FormatError(path, f"unexpected keyword {key!r} in HIERARCHY", line=ln)
    else:
        raise FormatError(path, "no MOTION section (file truncated?)", line=len(lines))
    if stack:
        raise FormatError(path, "hierarchy not closed before MOTION", line=i)
    if not names:
        raise FormatError(path, "no joints in HIERARCHY", line=i)
    frames_line, time_line = i + 1, i + 2
    try:
        n_frames = int(lines[i].split(":")[1])
        frame_time = float(lines[i + 1].split(":")[1])
    except (IndexError, ValueError):
        raise FormatError(path, "expected 'Frames: N' and 'Frame Time: dt'", line=frames_line) from None
    if not frame_time > 0:
        raise FormatError(path, f"frame time must be positive, got {frame_time}", line=time_line)
    n_ch = sum(len(c) for c in channels)
    body = lines[i + 2:]
    while body and not body[-1].strip():
        body.pop()
    if len(body) < n_frames:
        raise FormatError(path, f"header says {n_frames} frames, file has {len(body)} (truncated?)",
                          line=time_line + len(body) + 1)
    body = body[:n_frames]
    try:
        motion = np.array(" ".join(body).split(), dtype=float)
    except ValueError:
        motion = None
    if motion is None or motion.size != n_frames * n_ch:
        for k, ln in enumerate(body):  # locate the bad line
            tok = ln.split()
            if len(tok) != n_ch:
                raise FormatError(path, f"expected {n_ch} channel values, got {len(tok)}",
                                  line=time_line + 1 + k)
            floats(path, tok, time_line + 1 + k, "motion")
    motion = motion.reshape(n_frames, n_ch)
    if not np.isfinite(motion).all():
        k = int(np.argwhere(~np.isfinite(motion))[0, 0])
        raise FormatError(path, "non-finite motion value", line=time_line + 1 + k)
    return BVHMotion(tuple(names), np.array(parents), np.array(offsets), tuple(channels), motion,
                     frame_time)


def write_bvh(path: str | Path, motion: BVHMotion, precision: int = 6) -> None:
    """Write a :class:`BVHMotion` (joints named ``*_end`` without channels become End Sites)."""
    children: dict[int, list[int]] = {j: [] for j in range(len(motion.names))}
    for j, p in enumerate(motion.parents):
        if p >= 0:
            children[int(p)].append(j)
    out = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "  " * depth
        is_end = not motion.channels[j] and not children[j] and motion.parents[j] >= 0
        if is_end:
            out.append(f"{pad}End Site")
        else:
            out.append(f"{pad}{'ROOT' if motion.parents[j] < 0 else 'JOINT'} {motion.names[j]}")
        out.append(pad + "{")
        out.append(f"{pad}  OFFSET " + " ".join(f"{v:.{precision}f}" for v in motion.offsets[j]))
        if not is_end:
            out.append(f"{pad}  CHANNELS {len(motion.channels[j])} " + " ".join(motion.channels[j]))
        for c in children[j]:
            emit(c, depth + 1)
        out.append(pad + "}")

    emit(0, 0)
    out += ["MOTION", f"Frames: {motion.n_frames}", f"Frame Time: {motion.frame_time:.8f}"]
    fmt = f"%.{precision}f"
    body = "\n".join(" ".join(fmt % v for v in row) for row in motion.motion)
    Path(path).write_text("\n".join(out) + "\n" + body + "\n")


def euler_channels(R: np.ndarray, order: str = "ZXY") -> np.ndarray:
    """``(T, 3, 3)`` rotations -> ``(T, 3)`` degrees for channels in ``order`` (intrinsic)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # gimbal lock: scipy picks a valid solution
        return Rotation.from_matrix(R).as_euler(order, degrees=True)
