"""The kinematic tables of the body model (thesis Tables 3.1-3.4) loaded from ``configs/body``.

Joint offsets in Table 3.2 are linear in the inner lengths l1..l43, so they are stored as a
coefficient tensor: ``offset = coeffs @ lengths``.
"""
from __future__ import annotations

import ast
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import config_dir, load_yaml
from ..errors import FormatError

N_LENGTHS = 43
AXES = ("t", "n", "b")

_PERMUTATIONS = {
    "I": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
    "yx_z": [[0, 1, 0], [1, 0, 0], [0, 0, -1]],
    "_xy_z": [[-1, 0, 0], [0, 1, 0], [0, 0, -1]],
    "y_z_x": [[0, 1, 0], [0, 0, -1], [-1, 0, 0]],
    "yzx": [[0, 1, 0], [0, 0, 1], [1, 0, 0]],
    "x_z_y": [[1, 0, 0], [0, 0, 1], [0, -1, 0]],
    "x_zy": [[1, 0, 0], [0, 0, -1], [0, 1, 0]],
}


def parse_linear_expression(text: str, *, path: Path | str | None = None,
                            field: str | None = None) -> np.ndarray:
    """Parse ``"0.37*l6"``, ``"-l2"``, ``"l1 + 10"`` ... into coefficients.

    Returns a ``(44,)`` array: coefficients of l1..l43 followed by a constant (mm).  Only
    numbers, names ``l1``..``l43``, ``+``, ``-``, ``*`` and ``/`` by numbers are accepted.
    """
    def bad(msg: str) -> FormatError:
        return FormatError(path, f"{msg} in expression {text!r}", field=field)

    def walk(node: ast.AST) -> np.ndarray:
        if isinstance(node, ast.Expression):
            return walk(node.body)
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)):
            v = np.zeros(N_LENGTHS + 1)
            v[-1] = float(node.value)
            return v
        if isinstance(node, ast.Name):
            if node.id.startswith("l") and node.id[1:].isdigit() and 1 <= int(node.id[1:]) <= N_LENGTHS:
                v = np.zeros(N_LENGTHS + 1)
                v[int(node.id[1:]) - 1] = 1.0
                return v
            raise bad(f"unknown length name {node.id!r}")
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            v = walk(node.operand)
            return -v if isinstance(node.op, ast.USub) else v
        if isinstance(node, ast.BinOp):
            a, b = walk(node.left), walk(node.right)
            if isinstance(node.op, ast.Add):
                return a + b
            if isinstance(node.op, ast.Sub):
                return a - b
            const_a, const_b = not a[:-1].any(), not b[:-1].any()
            if isinstance(node.op, ast.Mult) and (const_a or const_b):
                return a * b[-1] if const_b else b * a[-1]
            if isinstance(node.op, ast.Div) and const_b and b[-1] != 0:
                return a / b[-1]
            raise bad("not a linear expression")
        raise bad("unsupported syntax")

    try:
        tree = ast.parse(str(text), mode="eval")
    except SyntaxError:
        raise bad("syntax error") from None
    return walk(tree)


@dataclass(frozen=True)
class BodyTables:
    """Body model data as numpy arrays (angles in radians, lengths in metres).

    Attributes (J = 28 parts, E = 9 endpoints):
        part_names: J names in topological order (parents first).
        parents: ``(J,)`` parent index, -1 for the root BEC.
        offset_coeffs: ``(J, 3, 43)`` Table 3.2 as coefficients of l1..l43;
        offset_const: ``(J, 3)`` its constant part (m): ``offset = coeffs @ lengths + const``.
        base: ``(J, 3)`` base rotations r~ (eq 3.6).
        rmin, rmax: ``(J, 3)`` joint limits of the pose parameters r'.
        P1, P2: ``(J, 3, 3)`` permutations P' and P'' of eq 3.2.
        vmax: ``(J, 3)`` maximum angular velocities (rad/s, Table 3.4).
        endpoint_names, endpoint_parents ``(E,)``, endpoint_coeffs ``(E, 3, 43)``,
        endpoint_const ``(E, 3)``: the same for the endpoints.
        mean_lengths: ``(43,)`` Table 3.3 in metres.
        spine_groups: name -> tuple of part indices (eqs 3.22-3.28).
        world_from_model: ``(3, 3)`` fixed rotation from the thesis's model frame to the world.
        pelvis_vmax: ``(3,)`` m/s; sigma_cap: radians.
    """

    part_names: tuple[str, ...]
    parents: np.ndarray
    offset_coeffs: np.ndarray
    offset_const: np.ndarray
    base: np.ndarray
    rmin: np.ndarray
    rmax: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    vmax: np.ndarray
    endpoint_names: tuple[str, ...]
    endpoint_parents: np.ndarray
    endpoint_coeffs: np.ndarray
    endpoint_const: np.ndarray
    endpoint_descriptions: tuple[str, ...]
    mean_lengths: np.ndarray
    spine_groups: dict[str, tuple[int, ...]]
    world_from_model: np.ndarray
    pelvis_vmax: np.ndarray
    sigma_cap: float

    @property
    def n_parts(self) -> int:
        return len(self.part_names)

    def part_index(self, name: str) -> int:
        try:
            return self.part_names.index(name)
        except ValueError:
            raise KeyError(f"unknown body part {name!r}; known: {', '.join(self.part_names)}") from None


def load_tables(path: str | Path | None = None) -> BodyTables:
    """Load the body tables from a YAML file (default ``configs/body/ramsis.yaml``)."""
    path = Path(path) if path is not None else config_dir() / "body" / "ramsis.yaml"
    data = load_yaml(path)
    try:
        parts = data["parts"]
        names = [p["name"] for p in parts]
        index = {n: i for i, n in enumerate(names)}
        parents, coeffs, base, rmin, rmax, P1, P2, vmax = [], [], [], [], [], [], [], []
        for i, p in enumerate(parts):
            field = f"parts[{i}] ({p['name']})"
            par = p["parent"]
            if par is None:
                parents.append(-1)
            elif par not in index or index[par] >= i:
                raise FormatError(path, f"parent {par!r} unknown or listed after the part", field=field)
            else:
                parents.append(index[par])
            if len(p["offset"]) != 3:
                raise FormatError(path, "offset needs 3 expressions", field=field)
            coeffs.append([parse_linear_expression(e, path=path, field=field) for e in p["offset"]])
            for key, dst in (("base", base), ("rmin", rmin), ("rmax", rmax), ("vmax", vmax)):
                v = np.asarray(p[key], dtype=float)
                if v.shape != (3,):
                    raise FormatError(path, f"{key} needs 3 numbers", field=field)
                dst.append(np.deg2rad(v))
            for key, dst in (("P1", P1), ("P2", P2)):
                if p[key] not in _PERMUTATIONS:
                    raise FormatError(path, f"unknown permutation {p[key]!r}", field=field)
                dst.append(np.asarray(_PERMUTATIONS[p[key]], dtype=float))
        if parents.count(-1) != 1 or parents[0] != -1:
            raise FormatError(path, "exactly one root part, listed first, is required", field="parts")
        rmin_a, rmax_a = np.array(rmin), np.array(rmax)
        if (rmin_a > rmax_a).any():
            j, c = np.argwhere(rmin_a > rmax_a)[0]
            raise FormatError(path, f"rmin > rmax for {names[j]}.r{AXES[c]}", field="parts")
        ends = data["endpoints"]
        e_parents, e_coeffs = [], []
        for i, e in enumerate(ends):
            if e["parent"] not in index:
                raise FormatError(path, f"unknown parent {e['parent']!r}", field=f"endpoints[{i}]")
            e_parents.append(index[e["parent"]])
            e_coeffs.append([parse_linear_expression(x, path=path, field=f"endpoints[{i}]")
                             for x in e["offset"]])
        lengths = np.asarray(data["mean_lengths_mm"], dtype=float)
        if lengths.shape != (N_LENGTHS,):
            raise FormatError(path, f"needs {N_LENGTHS} mean lengths, got {lengths.size}",
                              field="mean_lengths_mm")
        groups = {}
        for g, members in data["spine_groups"].items():
            unknown = [m for m in members if m not in index]
            if unknown:
                raise FormatError(path, f"unknown parts {unknown}", field=f"spine_groups.{g}")
            groups[g] = tuple(index[m] for m in members)
        W = np.asarray(data["world_from_model"], dtype=float)
        if W.shape != (3, 3) or not np.allclose(W @ W.T, np.eye(3)) or not np.isclose(np.linalg.det(W), 1):
            raise FormatError(path, "must be a 3x3 rotation matrix", field="world_from_model")
        return BodyTables(
            part_names=tuple(names), parents=np.array(parents), offset_coeffs=np.array(coeffs)[..., :-1],
            offset_const=np.array(coeffs)[..., -1] / 1000.0,
            base=np.array(base), rmin=rmin_a, rmax=rmax_a, P1=np.array(P1), P2=np.array(P2),
            vmax=np.array(vmax), endpoint_names=tuple(e["name"] for e in ends),
            endpoint_parents=np.array(e_parents), endpoint_coeffs=np.array(e_coeffs)[..., :-1],
            endpoint_const=np.array(e_coeffs)[..., -1] / 1000.0,
            endpoint_descriptions=tuple(e.get("description", "") for e in ends),
            mean_lengths=lengths / 1000.0, spine_groups=groups, world_from_model=W,
            pelvis_vmax=np.asarray(data["pelvis_vmax_m_per_s"], dtype=float),
            sigma_cap=math.radians(float(data["sigma_cap_deg"])))
    except KeyError as e:
        raise FormatError(path, f"missing key {e.args[0]!r}") from None
