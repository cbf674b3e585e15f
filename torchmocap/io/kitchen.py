"""TUM-kitchen style sequences (NOTES §2): ``poses.csv`` with ``instance,time,BECX,BECY,BECZ,...``
(joint positions of the 28 body parts in mm) and ``labels.csv`` with
``instance,lefthand,righthand,trunk`` (any label streams)."""
from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ._text import read_text


@dataclass(frozen=True)
class KitchenPoses:
    """``instance (T,)``, ``time (T,)`` and ``positions (T, J, 3)`` in metres."""

    joint_names: tuple[str, ...]
    instance: np.ndarray
    time: np.ndarray
    positions: np.ndarray


def read_kitchen_poses(path: str | Path) -> KitchenPoses:
    path = Path(path)
    lines = [ln for ln in read_text(path).splitlines()]
    if not lines:
        raise FormatError(path, "empty file", line=1)
    head = [h.strip() for h in lines[0].split(",")]
    if head[:2] != ["instance", "time"] or (len(head) - 2) % 3:
        raise FormatError(path, "header must be instance,time followed by <JOINT>X,Y,Z triples", line=1)
    joints = []
    for k in range(2, len(head), 3):
        stem = head[k][:-1]
        if [head[k], head[k + 1], head[k + 2]] != [stem + "X", stem + "Y", stem + "Z"]:
            raise FormatError(path, f"columns {head[k:k + 3]} are not an X,Y,Z triple", line=1)
        joints.append(stem)
    rows = [ln for ln in lines[1:] if ln.strip()]
    try:
        data = np.array([r.split(",") for r in rows], dtype=float)
    except ValueError:
        for i, r in enumerate(lines[1:], start=2):
            tok = r.split(",")
            if r.strip() and len(tok) != len(head):
                raise FormatError(path, f"expected {len(head)} columns, got {len(tok)}", line=i)
            try:
                np.array(tok, dtype=float)
            except ValueError:
                raise FormatError(path, "non-numeric value", line=i) from None
        raise
    if data.ndim != 2 or data.shape[1] != len(head):
        raise FormatError(path, f"expected {len(head)} columns in every row")
    return KitchenPoses(tuple(joints), data[:, 0].astype(int), data[:, 1],
                        data[:, 2:].reshape(len(rows), len(joints), 3) / 1000.0)


def write_kitchen_poses(path: str | Path, joint_names, positions: np.ndarray, fps: float,
                        instance=None) -> None:
    """Write ``positions (T, J, 3)`` (metres) as ``poses.csv`` (mm, 25 Hz in the original)."""
    positions = np.asarray(positions, dtype=float)
    T = positions.shape[0]
    inst = np.arange(T) if instance is None else np.asarray(instance)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["instance", "time"] + [f"{j}{a}" for j in joint_names for a in "XYZ"])
        for t in range(T):
            w.writerow([int(inst[t]), f"{t / fps:.4f}"] + [f"{v:.2f}" for v in positions[t].reshape(-1) * 1000])


def read_kitchen_labels(path: str | Path) -> tuple[np.ndarray, dict[str, list[str]]]:
    """``labels.csv`` -> (instance ``(T,)``, {stream name: T labels})."""
    path = Path(path)
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows or rows[0][0].strip() != "instance" or len(rows[0]) < 2:
        raise FormatError(path, "header must be instance,<stream>[,<stream>...]", line=1)
    streams = [h.strip() for h in rows[0][1:]]
    inst, labels = [], {s: [] for s in streams}
    for i, r in enumerate(rows[1:], start=2):
        if not r:
            continue
        if len(r) != len(streams) + 1:
            raise FormatError(path, f"expected {len(streams) + 1} columns, got {len(r)}", line=i)
        try:
            inst.append(int(r[0]))
        except ValueError:
            raise FormatError(path, f"instance {r[0]!r} is not an integer", line=i) from None
        for s, v in zip(streams, r[1:]):
            labels[s].append(v.strip())
    return np.array(inst), labels


def write_kitchen_labels(path: str | Path, instance, labels: dict[str, list[str]]) -> None:
    streams = list(labels)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["instance"] + streams)
        for t, i in enumerate(instance):
            w.writerow([int(i)] + [labels[s][t] for s in streams])


def read_kitchen_sequence(folder: str | Path):
    """``poses.csv`` and (if present) ``labels.csv`` of one sequence; their instances must agree."""
    folder = Path(folder)
    poses = read_kitchen_poses(folder / "poses.csv")
    lab = folder / "labels.csv"
    if not lab.exists():
        return poses, None
    inst, labels = read_kitchen_labels(lab)
    if len(inst) != len(poses.instance) or not np.array_equal(inst, poses.instance):
        raise FormatError(lab, f"{len(inst)} label rows do not match the {len(poses.instance)} "
                          f"pose rows of {folder / 'poses.csv'} (instances differ)")
    return poses, labels
