"""Slow, literal forward kinematics for one pose: the test oracle for the batched paths.

Builds the 4x4 matrices of eqs 3.1-3.5 (active rotation signs, NOTES §2) and walks the tree
recursively from the root, in float64 numpy.
"""
from __future__ import annotations

import math

import numpy as np

from .tables import BodyTables


def _homogeneous(R: np.ndarray | None = None, t=None) -> np.ndarray:
    H = np.eye(4)
    if R is not None:
        H[:3, :3] = R
    if t is not None:
        H[:3, 3] = t
    return H


def _rot_t(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return _homogeneous(np.array([[1, 0, 0], [0, c, -s], [0, s, c]]))


def _rot_n(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return _homogeneous(np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]))


def _rot_b(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return _homogeneous(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]))


def reference_forward_kinematics(tables: BodyTables, pose: np.ndarray, lengths: np.ndarray):
    """One ``(87,)`` full pose, ``(43,)`` lengths (m) -> (``(28, 4, 4)`` H, ``(9, 3)`` endpoints)."""
    J = tables.n_parts
    offsets = np.einsum("jcl,l->jc", tables.offset_coeffs, lengths) + tables.offset_const
    children: dict[int, list[int]] = {j: [] for j in range(J)}
    for j in range(1, J):
        children[int(tables.parents[j])].append(j)
    H = np.zeros((J, 4, 4))

    def rotation(j: int) -> np.ndarray:
        r = pose[3 + 3 * j: 6 + 3 * j] + tables.base[j]
        return _rot_b(r[2]) @ _rot_n(r[1]) @ _rot_t(r[0])

    def visit(j: int) -> None:
        p = int(tables.parents[j])
        H[j] = (H[p] @ _homogeneous(t=offsets[j]) @ _homogeneous(tables.P1[j]) @ rotation(j)
                @ _homogeneous(tables.P2[j]))
        for c in children[j]:
            visit(c)

    H[0] = _homogeneous(t=pose[:3]) @ _homogeneous(tables.world_from_model) @ rotation(0)
    for c in children[0]:
        visit(c)
    ep_off = np.einsum("jcl,l->jc", tables.endpoint_coeffs, lengths) + tables.endpoint_const
    ends = np.array([(H[p] @ np.append(o, 1.0))[:3]
                     for p, o in zip(tables.endpoint_parents, ep_off)])
    return H, ends
