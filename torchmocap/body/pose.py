"""Pose parameterisation: the full pose vector, named d.o.f. sets and spine coupling.

The *full pose* is a ``(N, 87)`` tensor: pelvis translation (tx, ty, tz) in metres followed by
the pose rotations r' = (rt, rn, rb) of all 28 parts in table order (radians, base rotations
not included).  A *reduced pose* ``(N, D)`` holds only the active parameters of a d.o.f. set;
with spine coupling (thesis eqs 3.22-3.28) the 7 spine joints are driven by three vectors
q_LS, q_US, q_HS in [0, 1].  The map reduced -> full is affine and parameter-wise:
``full[k] = offset[k] + coef[k] * reduced[src[k]]`` for active entries, the template elsewhere.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..config import config_dir, load_yaml
from ..errors import FormatError, InputError, check_finite, check_shape
from .rotations import wrap_angle
from .tables import AXES, BodyTables

TRANSLATION_NAMES = ("BEC.tx", "BEC.ty", "BEC.tz")


def full_parameter_names(tables: BodyTables) -> tuple[str, ...]:
    """Names of the 87 full-pose entries: ``BEC.tx``.. then ``<PART>.rt|rn|rb``."""
    return TRANSLATION_NAMES + tuple(f"{p}.r{a}" for p in tables.part_names for a in AXES)


def full_dim(tables: BodyTables) -> int:
    return 3 + 3 * tables.n_parts


@dataclass(frozen=True)
class DofSet:
    """A named set of active parameters (see ``configs/body/dof_sets.yaml``)."""

    name: str
    names: tuple[str, ...]
    spine_coupled: bool

    @property
    def dim(self) -> int:
        return len(self.names)


def available_dof_sets(path: str | Path | None = None) -> list[str]:
    path = Path(path) if path else config_dir() / "body" / "dof_sets.yaml"
    return list(load_yaml(path))


def load_dof_set(tables: BodyTables, name: str, path: str | Path | None = None) -> DofSet:
    """Build the d.o.f. set ``name``: all free parameters (rmin != rmax) minus its exclusions."""
    path = Path(path) if path else config_dir() / "body" / "dof_sets.yaml"
    sets = load_yaml(path)
    if name not in sets:
        raise InputError(f"unknown d.o.f. set {name!r} in {path}; known: {', '.join(sets)}")
    spec = sets[name]
    coupled = bool(spec.get("spine_coupled", False))
    candidates = list(TRANSLATION_NAMES)
    spine_parts = {j for g in tables.spine_groups.values() for j in g} if coupled else set()
    for j, part in enumerate(tables.part_names):
        if j in spine_parts:
            continue
        for c, a in enumerate(AXES):
            if tables.rmax[j, c] > tables.rmin[j, c]:
                candidates.append(f"{part}.r{a}")
    if coupled:
        for g, members in tables.spine_groups.items():
            for c, a in enumerate(AXES):
                if any(tables.rmax[j, c] > tables.rmin[j, c] for j in members):
                    candidates.append(f"{g}.q{a}")
    exclude = list(spec.get("exclude", []))
    unknown = [e for e in exclude if e not in candidates]
    if unknown:
        raise FormatError(path, f"excludes unknown or fixed parameters {unknown}", field=f"{name}.exclude")
    return DofSet(name, tuple(c for c in candidates if c not in exclude), coupled)


class PoseSpace(torch.nn.Module):
    """Maps between reduced vectors of a :class:`DofSet` and full poses, clamps to limits.

    Buffers (D = dof set size, F = 87): ``src (F,)`` source index or -1, ``coef (F,)``,
    ``offset (F,)``, ``lower/upper (D,)`` bounds, ``is_pelvis_rotation (D,)``.
    """

    def __init__(self, tables: BodyTables, dofs: DofSet):
        super().__init__()
        self.tables = tables
        self.dofs = dofs
        F = full_dim(tables)
        full_names = full_parameter_names(tables)
        fidx = {n: i for i, n in enumerate(full_names)}
        src = -np.ones(F, dtype=np.int64)
        coef = np.zeros(F)
        offset = np.zeros(F)
        lower = np.zeros(dofs.dim)
        upper = np.zeros(dofs.dim)
        pelvis_rot = np.zeros(dofs.dim, dtype=bool)
        for i, name in enumerate(dofs.names):
            part, comp = name.split(".")
            if comp.startswith("q"):
                c = AXES.index(comp[1])
                for j in tables.spine_groups[part]:
                    k = fidx[f"{tables.part_names[j]}.r{comp[1]}"]
                    src[k] = i
                    coef[k] = tables.rmax[j, c] - tables.rmin[j, c]
                    offset[k] = tables.rmin[j, c]
                lower[i], upper[i] = 0.0, 1.0
            else:
                k = fidx[name]
                src[k] = i
                coef[k] = 1.0
                if comp.startswith("t"):
                    lower[i], upper[i] = -np.inf, np.inf
                else:
                    j = tables.part_index(part)
                    c = AXES.index(comp[1])
                    lower[i], upper[i] = tables.rmin[j, c], tables.rmax[j, c]
                    pelvis_rot[i] = j == 0
        self.register_buffer("src", torch.from_numpy(src))
        self.register_buffer("coef", torch.from_numpy(coef))
        self.register_buffer("offset", torch.from_numpy(offset))
        self.register_buffer("lower", torch.from_numpy(lower))
        self.register_buffer("upper", torch.from_numpy(upper))
        self.register_buffer("is_pelvis_rotation", torch.from_numpy(pelvis_rot))
        full_lo = np.full(F, -np.inf)
        full_hi = np.full(F, np.inf)
        full_lo[3:] = tables.rmin.reshape(-1)
        full_hi[3:] = tables.rmax.reshape(-1)
        self.register_buffer("full_lower", torch.from_numpy(full_lo))
        self.register_buffer("full_upper", torch.from_numpy(full_hi))

    @property
    def dim(self) -> int:
        return self.dofs.dim

    @property
    def names(self) -> tuple[str, ...]:
        return self.dofs.names

    def to_full(self, x: torch.Tensor, template: torch.Tensor | None = None) -> torch.Tensor:
        """``(N, D)`` reduced -> ``(N, 87)`` full pose; inactive entries from ``template``
        (``(87,)`` or ``(N, 87)``, default the zero null pose)."""
        check_shape("reduced pose", x, (None, self.dim))
        N, F = x.shape[0], self.src.shape[0]
        if template is None:
            full = x.new_zeros(N, F)
        else:
            full = template.to(x).expand(N, F).clone()
        active = self.src >= 0
        s = self.src[active]
        full[:, active] = self.offset[active].to(x) + self.coef[active].to(x) * x[:, s]
        return full

    def from_full(self, full: torch.Tensor) -> torch.Tensor:
        """``(N, 87)`` full -> ``(N, D)`` reduced.  Coupled spine values are the least-squares
        fit of q to the linked joint angles (exact when the full pose came from ``to_full``)."""
        check_shape("full pose", full, (None, self.src.shape[0]))
        active = self.src >= 0
        s = self.src[active]
        coef = self.coef[active].to(full)
        resid = full[:, active] - self.offset[active].to(full)
        num = full.new_zeros(full.shape[0], self.dim).index_add_(1, s, coef * resid)
        den = full.new_zeros(self.dim).index_add_(0, s, coef * coef)
        return num / den

    def clamp(self, x: torch.Tensor) -> torch.Tensor:
        """Clamp ``(N, D)`` to the joint limits; pelvis rotations are wrapped into [-pi, pi).
        (Few tensor ops: samplers call this once per annealing layer.)"""
        lo, hi = self.lower.to(x), self.upper.to(x)
        wrap = torch.nonzero(self.is_pelvis_rotation)[:, 0]
        if len(wrap):
            x = x.clone()
            x[:, wrap] = wrap_angle(x[:, wrap])
        return torch.clamp(x, lo, hi)

    def clamp_full(self, full: torch.Tensor) -> torch.Tensor:
        """Clamp a ``(N, 87)`` full pose to the joint limits (pelvis rotation wrapped)."""
        lo, hi = self.full_lower.to(full), self.full_upper.to(full)
        rot = full[:, 3:6]
        full = torch.cat([full[:, :3], wrap_angle(rot),
                          full[:, 6:]], 1)
        return torch.maximum(torch.minimum(full, hi), lo)

    def validate(self, x: torch.Tensor, name: str = "pose") -> None:
        """Raise :class:`InputError` for NaN/inf or values outside the joint limits."""
        check_shape(name, x, (None, self.dim))
        check_finite(name, x)
        lo, hi = self.lower.to(x), self.upper.to(x)
        tol = 1e-6
        bad = (x < lo - tol) | (x > hi + tol)
        bad &= ~self.is_pelvis_rotation
        if bool(bad.any()):
            n, i = (int(v) for v in torch.nonzero(bad)[0])
            raise InputError(f"{name}[{n}] {self.names[i]} = {x[n, i].item():.4f} is outside its "
                             f"limits [{lo[i].item():.4f}, {hi[i].item():.4f}]")

    def null(self, dtype: torch.dtype = torch.float64) -> torch.Tensor:
        """``(D,)`` reduced vector closest to the null pose (coupled q are fitted, not 0.5)."""
        return self.from_full(torch.zeros(1, self.src.shape[0], dtype=dtype))[0]

    def sigma(self, fps: float) -> torch.Tensor:
        """``(D,)`` per-frame standard deviations of the motion model (thesis 3.3.2, eq 4.19).

        Rotations: ``vmax / fps`` capped at 12.5 deg.  Coupled q: mean over the linked joints of
        ``sigma_joint / (rmax - rmin)``.  Translation: ``pelvis_vmax / fps`` (our assumption,
        Table 3.4 has no entry for it).
        """
        if not fps > 0:
            raise InputError(f"frame rate must be positive, got {fps}")
        t = self.tables
        joint_sigma = np.minimum(t.vmax / fps, t.sigma_cap)
        out = np.zeros(self.dim)
        for i, name in enumerate(self.names):
            part, comp = name.split(".")
            if comp.startswith("t"):
                out[i] = t.pelvis_vmax["xyz".index(comp[1])] / fps
            elif comp.startswith("q"):
                c = AXES.index(comp[1])
                vals = [joint_sigma[j, c] / (t.rmax[j, c] - t.rmin[j, c])
                        for j in t.spine_groups[part] if t.rmax[j, c] > t.rmin[j, c]]
                out[i] = float(np.mean(vals))
            else:
                out[i] = joint_sigma[t.part_index(part), AXES.index(comp[1])]
        return torch.from_numpy(out)

    def parts_of(self, indices) -> list[int]:
        """Body parts whose coordinate systems the given reduced parameters move directly."""
        sel = set(int(i) for i in indices)
        parts = set()
        for k, s in enumerate(self.src.tolist()):
            if s in sel:
                parts.add(0 if k < 3 else (k - 3) // 3)
        return sorted(parts)
