"""Acclaim ASF skeletons and AMC motions (the CMU mocap database's native format).

Forward kinematics follows the Acclaim definition: for a bone with axis rotation C and motion
rotation M (its dofs applied in the listed order), ``G = G_parent C M C^-1`` and the bone's end
is ``end_parent + length * G @ direction``.  Lengths are converted to metres from
``:units length`` (inches / length) unless told otherwise.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import FormatError
from ._text import floats, read_text

INCH = 0.0254


@dataclass(frozen=True)
class ASFSkeleton:
    """Bones (index 0 = root): names, parents ``(B,)``, directions ``(B, 3)``, lengths ``(B,)``
    (metres), axis rotations ``C (B, 3, 3)``, dofs per bone (e.g. ``("rx", "ry", "rz")``),
    root order (e.g. TX TY TZ RX RY RZ), ``length_to_m`` and ``degrees``."""

    names: tuple[str, ...]
    parents: np.ndarray
    directions: np.ndarray
    lengths: np.ndarray
    C: np.ndarray
    dofs: tuple[tuple[str, ...], ...]
    root_order: tuple[str, ...]
    length_to_m: float
    degrees: bool

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"unknown bone {name!r}; known: {', '.join(self.names)}") from None


@dataclass(frozen=True)
class AMCMotion:
    """Per-bone dof values: ``values[name] (T, k)`` in file units; frame numbers ``(T,)``."""

    values: dict[str, np.ndarray]
    frames: np.ndarray

    @property
    def n_frames(self) -> int:
        return len(self.frames)


def read_asf(path: str | Path, length_to_m: float | None = None) -> ASFSkeleton:
    path = Path(path)
    lines = read_text(path).splitlines()
    section, unit_len, degrees = None, 1.0, True
    root_order = ("TX", "TY", "TZ", "RX", "RY", "RZ")
    bones: list[dict] = []
    hierarchy: list[tuple[int, list[str]]] = []
    cur: dict | None = None
    for ln, raw in enumerate(lines, start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        tok = line.split()
        if tok[0].startswith(":"):
            section = tok[0][1:]
            if section == "root" and tok[1:]:
                raise FormatError(path, "unexpected values after :root", line=ln)
            continue
        if section == "units":
            if tok[0] == "length":
                unit_len = floats(path, tok[1:2], ln, "length unit")[0]
                if not unit_len > 0:
                    raise FormatError(path, "length unit must be positive", line=ln)
            elif tok[0] == "angle":
                degrees = tok[1].lower().startswith("deg")
        elif section == "root":
            if tok[0] == "order":
                root_order = tuple(t.upper() for t in tok[1:])
        elif section == "bonedata":
            if tok[0] == "begin":
                cur = {"line": ln, "dof": (), "axis": np.zeros(3), "order": "XYZ"}
            elif tok[0] == "end":
                if cur is None:
                    raise FormatError(path, "'end' without 'begin'", line=ln)
                for k in ("name", "direction", "length"):
                    if k not in cur:
                        raise FormatError(path, f"bone without {k}", line=cur["line"])
                bones.append(cur)
                cur = None
            elif cur is not None:
                if tok[0] == "name":
                    cur["name"] = tok[1]
                elif tok[0] == "direction":
                    cur["direction"] = floats(path, tok[1:4], ln, "direction")
                elif tok[0] == "length":
                    cur["length"] = floats(path, tok[1:2], ln, "length")[0]
                elif tok[0] == "axis":
                    cur["axis"] = floats(path, tok[1:4], ln, "axis")
                    cur["order"] = tok[4].upper() if len(tok) > 4 else "XYZ"
                elif tok[0] == "dof":
                    cur["dof"] = tuple(t.lower() for t in tok[1:])
                    bad = [d for d in cur["dof"] if d not in ("rx", "ry", "rz", "tx", "ty", "tz", "l")]
                    if bad:
                        raise FormatError(path, f"unknown dof {bad[0]!r}", line=ln)
        elif section == "hierarchy":
            if tok[0] in ("begin", "end"):
                continue
            hierarchy.append((ln, tok))
    if cur is not None:
        raise FormatError(path, "bone not closed with 'end' (file truncated?)", line=cur["line"])
    if not bones:
        raise FormatError(path, "no :bonedata bones")
    names = ["root"] + [b["name"] for b in bones]
    idx = {n: i for i, n in enumerate(names)}
    parents = np.full(len(names), -2)
    parents[0] = -1
    for ln, tok in hierarchy:
        if tok[0] not in idx:
            raise FormatError(path, f"unknown bone {tok[0]!r} in :hierarchy", line=ln)
        for child in tok[1:]:
            if child not in idx:
                raise FormatError(path, f"unknown bone {child!r} in :hierarchy", line=ln)
            parents[idx[child]] = idx[tok[0]]
    orphan = [names[i] for i in range(len(names)) if parents[i] == -2]
    if orphan:
        raise FormatError(path, f"bones missing from :hierarchy: {', '.join(orphan)}")
    scale = length_to_m if length_to_m is not None else INCH / unit_len
    ang = (lambda a: a) if degrees else np.rad2deg
    # the root's axis line only names its rotation order (root_order): no axis rotation
    C = [np.eye(3)] + [_axis_rotation(b["order"], ang(b["axis"])) for b in bones]
    directions = np.array([np.zeros(3)] + [b["direction"] for b in bones])
    norms = np.linalg.norm(directions[1:], axis=1)
    if (norms == 0).any():
        raise FormatError(path, f"bone {bones[int(np.argmin(norms))]['name']!r} has a zero direction")
    directions[1:] /= norms[:, None]
    order = _topological(parents)
    if order is None:
        raise FormatError(path, "the :hierarchy has a cycle")
    return ASFSkeleton(tuple(names), parents, directions,
                       np.array([0.0] + [b["length"] for b in bones]) * scale, np.array(C),
                       (root_order,) + tuple(b["dof"] for b in bones),
                       root_order, scale, degrees)


def _axis_rotation(order: str, angles_deg) -> np.ndarray:
    """Acclaim axis rotation: angle k about the k-th axis of ``order``, first letter applied
    first (``XYZ`` -> ``Rz Ry Rx``), the same convention as the AMC dofs in :func:`amc_positions`.
    (The CMU files all use XYZ; other orders are read by this positional reading.)"""
    return Rotation.from_euler(order.lower(), angles_deg, degrees=True).as_matrix()


def _topological(parents: np.ndarray):
    seen, order = set(), []
    children = {i: [] for i in range(len(parents))}
    for i, p in enumerate(parents):
        if p >= 0:
            children[int(p)].append(i)
    stack = [0]
    while stack:
        j = stack.pop()
        if j in seen:
            return None
        seen.add(j)
        order.append(j)
        stack.extend(children[j])
    return order if len(order) == len(parents) else None


def read_amc(path: str | Path, skeleton: ASFSkeleton) -> AMCMotion:
    """Parse an AMC file against its skeleton; every frame must list the same bones."""
    path = Path(path)
    lines = read_text(path).splitlines()
    start = 0
    while start < len(lines) and not lines[start].strip().isdigit():
        s = lines[start].strip()
        if s and not (s.startswith("#") or s.startswith(":")):
            raise FormatError(path, f"unexpected line before the first frame: {s[:40]!r}", line=start + 1)
        start += 1
    if start == len(lines):
        raise FormatError(path, "no frames found")
    frames: list[int] = []
    rows: dict[str, list] = {}
    line_of: dict[str, list] = {}
    expected = {n: len(d) for n, d in zip(skeleton.names, skeleton.dofs)}
    for ln in range(start, len(lines)):
        s = lines[ln].strip()
        if not s:
            continue
        if s.isdigit():
            frames.append(int(s))
            continue
        name, _, rest = s.partition(" ")
        if name not in expected:
            raise FormatError(path, f"unknown bone {name!r} (not in the ASF skeleton)", line=ln + 1)
        rows.setdefault(name, []).append(rest)
        line_of.setdefault(name, []).append(ln + 1)
    values = {}
    T = len(frames)
    for name, r in rows.items():
        if len(r) != T:
            raise FormatError(path, f"bone {name!r} appears in {len(r)} of {T} frames (truncated?)",
                              line=line_of[name][-1])
        try:
            a = np.array(" ".join(r).split(), dtype=float)
        except ValueError:
            a = None
        k = expected[name]
        if a is None or a.size != T * k:
            for txt, ln in zip(r, line_of[name]):
                tok = txt.split()
                if len(tok) != k:
                    raise FormatError(path, f"bone {name!r} needs {k} values, got {len(tok)}", line=ln)
                floats(path, tok, ln, name)
        a = a.reshape(T, k)
        if not np.isfinite(a).all():
            raise FormatError(path, f"non-finite value for {name!r}",
                              line=line_of[name][int(np.argwhere(~np.isfinite(a))[0, 0])])
        values[name] = a
    if "root" not in values:
        raise FormatError(path, "no root values")
    return AMCMotion(values, np.array(frames))


def amc_positions(skeleton: ASFSkeleton, motion: AMCMotion) -> np.ndarray:
    """``(T, B, 3)`` positions in metres (ASF frame, y-up): index 0 the root, bone b its end."""
    T = motion.n_frames
    B = len(skeleton.names)
    G = np.zeros((T, B, 3, 3))
    pos = np.zeros((T, B, 3))
    conv = 1.0 if skeleton.degrees else 180.0 / np.pi
    for b in _topological(skeleton.parents):
        dofs = skeleton.dofs[b]
        vals = motion.values.get(skeleton.names[b])
        rot_axes, rot_vals = "", []
        trans = np.zeros((T, 3))
        for k, d in enumerate(dofs):
            d = d.lower()
            if vals is None:
                continue
            if d.startswith("r"):
                rot_axes += d[1]
                rot_vals.append(vals[:, k] * conv)
            elif d.startswith("t"):
                trans[:, "xyz".index(d[1])] = vals[:, k] * skeleton.length_to_m
        M = (Rotation.from_euler(rot_axes, np.stack(rot_vals, 1), degrees=True).as_matrix()
             if rot_axes else np.broadcast_to(np.eye(3), (T, 3, 3)))
        C = skeleton.C[b]
        L = C @ M @ C.T
        p = int(skeleton.parents[b])
        if p < 0:
            G[:, b] = L
            pos[:, b] = trans
        else:
            G[:, b] = G[:, p] @ L
            pos[:, b] = pos[:, p] + skeleton.lengths[b] * (G[:, b] @ skeleton.directions[b])
    return pos
