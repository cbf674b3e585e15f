"""Retargeting: fit the body model's inner lengths and per-frame poses to joint positions of
another skeleton by batched optimisation in torch.

Stage 1 fits lengths and poses on a subset of frames; stage 2 fits all frames' poses with
the lengths fixed.  Poses are projected onto the joint limits after every Adam step.  The
pelvis is initialised analytically from the hips and the spine.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from ..body import BodyModel, PoseSpace, load_dof_set
from ..body.rotations import matrix_to_euler
from ..config import config_dir, load_yaml
from ..errors import FormatError, InputError, check_finite


@dataclass(frozen=True)
class Correspondence:
    """Pairs of (model joint index, source joint index, weight) for one source skeleton."""

    name: str
    model_joints: tuple[str, ...]
    source_joints: tuple[str, ...]
    weights: tuple[float, ...]


def load_correspondence(name_or_path: str | Path) -> Correspondence:
    """``cmu_asf``, ``cmu_bvh`` (``configs/retarget/<name>.yaml``) or a YAML path."""
    p = Path(name_or_path)
    if not p.suffix:
        p = config_dir() / "retarget" / f"{name_or_path}.yaml"
    if not p.exists():
        raise InputError(f"unknown correspondence {name_or_path!r} ({p} not found)")
    d = load_yaml(p)
    try:
        pairs = d["pairs"]
        return Correspondence(str(d.get("source", p.stem)), tuple(q["model"] for q in pairs),
                              tuple(q["source"] for q in pairs),
                              tuple(float(q.get("weight", 1.0)) for q in pairs))
    except (KeyError, TypeError) as e:
        raise FormatError(p, f"each pair needs 'model' and 'source' ({e})", field="pairs") from None


@dataclass(frozen=True)
class RetargetResult:
    """poses ``(T, 87)`` full poses; lengths ``(43,)`` m; residuals ``(T, K)`` per
    correspondence (m); joint names of the K pairs."""

    poses: torch.Tensor
    lengths: torch.Tensor
    residuals: torch.Tensor
    pairs: tuple[str, ...]

    def report(self) -> str:
        r = self.residuals * 1000
        lines = [f"{'joint':24s} {'mean mm':>8s} {'max mm':>8s}"]
        for k, n in enumerate(self.pairs):
            lines.append(f"{n:24s} {r[:, k].mean():8.1f} {r[:, k].max():8.1f}")
        lines.append(f"{'all':24s} {r.mean():8.1f} {r.max():8.1f}")
        return "\n".join(lines)


def _pelvis_init(model: BodyModel, src: torch.Tensor, idx: dict[str, int]) -> torch.Tensor:
    """Pelvis translation and rotation (T, 6) from the hips and the spine of the source."""
    lh, rh = src[:, idx["OSL"]], src[:, idx["OSR"]]
    centre = (lh + rh) / 2
    upper = [n for n in ("UHW", "OBW", "KO", "UBW") if n in idx]
    if not upper:
        raise InputError("retargeting needs a spine or neck joint in the correspondence")
    up = src[:, idx[upper[0]]] - centre
    left = lh - rh
    up = up / up.norm(dim=-1, keepdim=True)
    left = left - (left * up).sum(-1, keepdim=True) * up
    left = left / left.norm(dim=-1, keepdim=True)
    front = torch.cross(left, up, dim=-1)
    Rw = torch.stack([up, front, left], -1)                 # columns: model t, n, b in world
    R = model.world_from_model.to(src).T @ Rw
    return torch.cat([centre, matrix_to_euler(R)], -1)


_SYMMETRIC = [(20, 25), (21, 26), (22, 27), (23, 28), (24, 29), (30, 37), (31, 38), (32, 39),
              (33, 40), (34, 41), (35, 42), (36, 43)]


def _length_ties(mean: torch.Tensor) -> torch.Tensor:
    """Index of the free scale factor of each length: left/right lengths share one."""
    tie = torch.arange(len(mean))
    for a, b in _SYMMETRIC:
        tie[b - 1] = a - 1
    return torch.unique(tie, return_inverse=True)[1]


class _PoseFitter:
    """Adam on full poses of given frames against the source joints, lengths fixed."""

    def __init__(self, model, space, src, mj, w, lr, batch):
        self.model, self.space, self.src, self.mj, self.w = model, space, src, mj, w
        self.lr, self.batch = lr, batch

    def frame_error(self, poses, frames=None) -> torch.Tensor:
        src = self.src if frames is None else self.src[frames]
        with torch.no_grad():
            return (self.model(poses).joints[:, self.mj] - src).norm(dim=-1).max(-1).values

    def __call__(self, init, frames, iters, progress) -> torch.Tensor:
        out = torch.empty_like(init)
        for b0 in tqdm(range(0, len(frames), self.batch), desc="retarget: poses",
                       disable=not progress, leave=False):
            sl = slice(b0, min(len(frames), b0 + self.batch))
            x = self.space.from_full(init[sl]).requires_grad_(True)
            opt = torch.optim.Adam([x], lr=self.lr)
            src = self.src[frames[sl]]
            for _ in range(iters):
                j = self.model(self.space.to_full(x)).joints[:, self.mj]
                loss = (self.w * ((j - src) ** 2).sum(-1)).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
                with torch.no_grad():
                    x.copy_(self.space.clamp(x))
            out[sl] = self.space.to_full(x.detach())
        return out


def retarget(source_positions, source_names, correspondence: Correspondence,
             model: BodyModel | None = None, *, shape_frames: int = 120, shape_iters: int = 600,
             pose_iters: int = 300, lr: float = 0.03, length_prior: float = 1e-3,
             batch: int = 2048, repair_rounds: int = 4, repair_threshold: float = 0.03,
             repair_ratio: float = 1.5, progress: bool = True) -> RetargetResult:
    """Fit lengths and full poses to ``source_positions (T, S, 3)`` (metres, z-up world).

    Args:
        source_names: the S source joint names.
        shape_frames: frames (evenly spread) used to fit the lengths.
        length_prior: weight pulling the lengths towards a scaled copy of the mean lengths.
        batch: frames per optimisation batch in stage 2.
        repair_rounds, repair_threshold, repair_ratio: frames whose worst joint is further than
            the threshold (m), or than ``repair_ratio`` times the median frame's worst joint where
            that is larger (a source whose joints sit further from ours everywhere, as CMU's BVH
            collar and neck do, 45-55 mm in every frame), are refitted from the pose of the
            nearest good frame, up to this many times.
    """
    model = model or BodyModel()
    X = torch.as_tensor(np.asarray(source_positions), dtype=torch.float64)
    if X.ndim != 3 or X.shape[-1] != 3:
        raise InputError(f"source positions must be (T, S, 3), got {tuple(X.shape)}")
    check_finite("source positions", X)
    names = list(source_names)
    missing = [s for s in correspondence.source_joints if s not in names]
    if missing:
        raise InputError(f"source skeleton lacks joints {missing} needed by correspondence "
                         f"{correspondence.name!r}; it has: {', '.join(names)}")
    unknown = [m for m in correspondence.model_joints if m not in model.joint_names]
    if unknown:
        raise InputError(f"unknown model joints {unknown} in correspondence {correspondence.name!r}")
    T = X.shape[0]
    src = X[:, [names.index(s) for s in correspondence.source_joints]]       # (T, K, 3)
    mj = torch.tensor([model.joint_names.index(m) for m in correspondence.model_joints])
    w = torch.tensor(correspondence.weights, dtype=torch.float64)
    idx = {m: k for k, m in enumerate(correspondence.model_joints)}
    space = PoseSpace(model.tables, load_dof_set(model.tables, "full"))
    init_full = torch.zeros(T, model.full_dim, dtype=torch.float64)
    init_full[:, :6] = _pelvis_init(model, src, idx)

    mean = model.lengths.clone()
    tie = _length_ties(mean)
    # stage 1: lengths + poses on a subset; the worst 20 % of frames do not shape the lengths
    sel = torch.linspace(0, T - 1, min(shape_frames, T)).round().long().unique()
    log_scale = torch.zeros(int(tie.max()) + 1, dtype=torch.float64, requires_grad=True)
    x1 = space.from_full(init_full[sel]).requires_grad_(True)
    opt = torch.optim.Adam([{"params": [x1], "lr": lr}, {"params": [log_scale], "lr": lr / 3}])
    bar = tqdm(range(shape_iters), desc="retarget: shape", disable=not progress, leave=False)
    for _ in bar:
        L = mean * torch.exp(log_scale[tie])
        j = model(space.to_full(x1), lengths=L).joints[:, mj]
        per_frame = (w * ((j - src[sel]) ** 2).sum(-1)).mean(-1)
        keep = per_frame.detach() <= torch.quantile(per_frame.detach(), 0.8)
        loss = per_frame.mean() + per_frame[keep].mean()
        loss = loss + length_prior * ((log_scale - log_scale.mean()) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        with torch.no_grad():
            x1.copy_(space.clamp(x1))
    with torch.no_grad():
        lengths = mean * torch.exp(log_scale[tie])
    fitted = BodyModel(model.tables, lengths)
    # stage 2: all frames, lengths fixed, initialised from the nearest stage-1 frame
    nearest = (torch.arange(T)[:, None] - sel[None]).abs().argmin(1)
    init = space.to_full(x1.detach())[nearest]
    init[:, :6] = init_full[:, :6]
    fit = _PoseFitter(fitted, space, src, mj, w, lr, batch)
    out = fit(init, torch.arange(T), pose_iters, progress)
    # repair: frames that fit badly restart from their best neighbour's pose
    for _ in range(repair_rounds):
        err = fit.frame_error(out)
        limit = max(repair_threshold, repair_ratio * float(err.median()))
        bad = torch.nonzero(err > limit).flatten()
        if len(bad) == 0:
            break
        good = err <= limit
        cand = []
        for t in bad.tolist():
            lo = next((u for u in range(t - 1, -1, -1) if good[u]), None)
            hi = next((u for u in range(t + 1, T) if good[u]), None)
            cand.append(min((u for u in (lo, hi) if u is not None), key=lambda u: abs(u - t),
                            default=t))
        trial_init = out[cand].clone()
        trial_init[:, :6] = out[bad, :6]
        trial = fit(trial_init, bad, pose_iters, False)
        better = fit.frame_error(trial, bad) < err[bad]
        out[bad[better]] = trial[better]
    with torch.no_grad():
        res = (fitted(out).joints[:, mj] - src).norm(dim=-1)
    return RetargetResult(out, lengths, res, correspondence.model_joints)
