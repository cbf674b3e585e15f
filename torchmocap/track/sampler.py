"""One time step of a sampling strategy: annealing stages, partitions and branches (thesis
Algs 4.3-4.4, 4.4.2, 4.5) over a scoring function.

Every strategy is a sequence of stages (:mod:`.config`).  An annealing stage runs layers of
resample -> diffuse (only its parameters) -> score -> weight.  Scoring renders the body parts
whose pose is fixed by the parameters estimated so far (partial renders, 4.4.2).  A branch
stage runs several partitioning sequences from the same incoming set and merges their final
sets; they end on the same render set, so their errors are comparable and the merged set is
re-weighted with eq 4.27 over all of them (thesis Fig 4.13, the last per-branch update omitted).
"""
from __future__ import annotations

from typing import Callable

import numpy as np
import torch

from ..body.pose import PoseSpace
from ..errors import InputError
from ..render import kernels
from . import layer_kernels
from .config import MIN_PARTICLES, AnnealStage, BranchStage, SamplerConfig
from .particles import ParticleSet, gaussian_noise, weighted_covariance

#: ``score(x (N, D) float64, parts or None) -> (N,) float64 errors``.  A score function whose
#: errors may be relative to the batch it scores (the colour term, eq 5.4) says so with an
#: attribute ``batch_relative = True``; it is then also told the parameters the stage
#: estimates (``score(x, parts, params)``), and merged branches are scored again together
#: with ``params = ()``, which must give errors that compare across batches.  A score function
#: that is the plain shape error may also offer ``fused_args(parts)``, the scoring arguments of
#: :func:`.layer_kernels.anneal_branches` (None where it cannot), and ``count(n)``, told of the
#: n evaluations made there; without adaptive sample sets an annealing stage then runs all its
#: layers, and a branch stage all its stages, in one numba call.
ScoreFn = Callable[[torch.Tensor, "tuple[int, ...] | None"], torch.Tensor]


def own_parameters(space: PoseSpace, n_parts: int) -> list[set[int]]:
    """For every body part, the reduced parameters that rotate (or, for the pelvis, move) it."""
    own: list[set[int]] = [set() for _ in range(n_parts)]
    for i in range(space.dim):
        for p in space.parts_of([i]):
            own[p].add(i)
    return own


class RenderSets:
    """Which body parts to render once some parameters are estimated: a part is drawn when it
    and each of its ancestors either has no free parameter or has at least one estimated (so a
    thigh is drawn once its swing is estimated, even if its torsion belongs to the shank's
    partition, as in the thesis's partitioning)."""

    def __init__(self, space: PoseSpace, parents: list[int]):
        self.own = own_parameters(space, len(parents))
        self.parents = parents
        self._cache: dict[frozenset, tuple[int, ...] | None] = {}

    def __call__(self, estimated: frozenset[int]) -> tuple[int, ...] | None:
        """Parts to render (``None`` = the whole body)."""
        if estimated not in self._cache:
            ok = []
            for p in range(len(self.parents)):
                ready = not self.own[p] or bool(self.own[p] & estimated)
                ok.append(ready and (self.parents[p] < 0 or ok[self.parents[p]]))
            self._cache[estimated] = None if all(ok) else tuple(p for p, v in enumerate(ok) if v)
        return self._cache[estimated]


class Sampler:
    """Runs a :class:`SamplerConfig` for one frame.

    Args:
        config: the strategy.
        space: the d.o.f. set (limits, wrapping of pelvis rotations).
        parents: ``(J,)`` parent part indices of the body model (for partial renders).
        sigma: ``(D,)`` motion-model standard deviations per frame (eq 4.19).
    """

    def __init__(self, config: SamplerConfig, space: PoseSpace, parents: list[int], sigma: torch.Tensor):
        self.config = config
        self.space = space
        self.sigma = sigma.double()
        self.render_sets = RenderSets(space, list(parents))
        self.wrap = space.is_pelvis_rotation.clone()
        self.wrap_np = self.wrap.numpy().astype(np.bool_)
        self.lower = space.lower.double().numpy().copy()
        self.upper = space.upper.double().numpy().copy()
        self._plans: dict[int, tuple] = {}

    def step(self, prev: ParticleSet, score: ScoreFn, generator: torch.Generator) -> ParticleSet:
        """Particle set of the new frame from the previous frame's set."""
        cur = prev
        estimated: frozenset[int] = frozenset()
        for stage in self.config.stages:
            if isinstance(stage, AnnealStage):
                cur = self._anneal(cur, stage, estimated, score, generator)
                estimated = estimated | set(stage.estimates)
            else:
                cur, estimated = self._branches(cur, stage, estimated, score, generator)
        return cur

    def estimate(self, final: ParticleSet) -> torch.Tensor:
        """``(D,)`` the frame's estimate: best particle or weighted mean (config ``estimate``)."""
        if self.config.estimate == "mean":
            return self.space.clamp(final.mean(self.wrap)[None])[0]
        return final.best()

    def _branches(self, cur, stage: BranchStage, estimated, score, generator):
        fused = self._fused_args(score)
        if fused is not None:
            out = self._branches_fused(cur, stage, estimated, fused, score, generator)
            if out is not None:
                return out
        outs = []
        for branch in stage.branches:
            b_cur, b_est = cur, estimated
            for s in branch:
                b_cur = self._anneal(b_cur, s, b_est, score, generator)
                b_est = b_est | set(s.estimates)
            outs.append(b_cur)
        merged = ParticleSet.concat(outs)
        errors = merged.errors
        if getattr(score, "batch_relative", False):     # errors of separate batches do not compare
            errors = score(merged.x, self.render_sets(b_est), ())
        return self.weigh(merged.x.numpy(), errors), b_est

    def weigh(self, x: np.ndarray, errors: torch.Tensor) -> ParticleSet:
        """The particle set of poses ``x`` scored ``errors``, weighted by eqs 4.27 and 4.29."""
        e = errors.double().numpy()
        log_w = np.empty(len(e))
        if not layer_kernels.power_log_weights(e, float(self.config.beta), log_w):
            raise InputError("shape errors must be finite")
        return ParticleSet(torch.from_numpy(x), errors.double(), torch.from_numpy(log_w))

    def _plan(self, stage: AnnealStage) -> tuple:
        """A stage's constants, computed once: ``(idx, cols, sig, shrink, scales, jumps)`` with
        ``scales (M, d)`` the constant diffusion's stds per layer and ``jumps (P, 2)`` the
        positions in ``cols`` of the stage's swivel pairs (config ``jump_pairs``; not those with
        a parameter of sigma 0, which no diffusion moves)."""
        plan = self._plans.get(id(stage))            # stages live as long as the config holds them
        if plan is None:
            cfg = self.config
            idx = torch.tensor(stage.params)
            sig = self.sigma[idx] * stage.std
            M, r = stage.layers, cfg.final_std_ratio
            shrink = r ** (1.0 / (M - 1)) if M > 1 else 1.0
            if cfg.adaptive:
                shrink = r ** (1.0 / M)                                       # eq 4.42
            scales = np.stack([(sig * shrink ** k).numpy() for k in range(M)])
            pos = {i: j for j, i in enumerate(stage.params)}
            moves = {i for i in stage.params if self.sigma[i] > 0}     # sigma-0 parameters stay put
            jumps = np.array([(pos[a], pos[b]) for a, b in cfg.jump_pairs if a in moves and b in moves],
                             np.int64).reshape(-1, 2)
            plan = self._plans[id(stage)] = (idx, idx.numpy().astype(np.int64), sig, shrink, scales, jumps)
        return plan

    def _jump(self, noise: torch.Tensor, stage: AnnealStage, generator: torch.Generator) -> None:
        """Swivel jumps, added in place to the ``(N, d)`` first-layer noise of ``stage``: a share
        ``jump_fraction`` of the particles turns one of the stage's jump pairs, picked at
        random, by +a (the upper limb's torsion) and -a (the lower limb's), a = +-``jump_size``
        rad (before clamping to the limits).  A straight limb keeps its shape and its hand or
        foot; a bent one swings its lower part about the upper part's axis.  A straight limb's
        bending plane is invisible in silhouettes and drifts; when the elbow or knee bends again,
        the true plane may lie further than the diffusion reaches.  Draws nothing for stages
        without jump pairs."""
        cfg = self.config
        _, _, _, _, scales, jumps = self._plan(stage)
        if not len(jumps) or cfg.jump_fraction <= 0:
            return
        n = noise.shape[0]
        pick = torch.rand(n, generator=generator, dtype=torch.float64) < cfg.jump_fraction
        which = torch.randint(len(jumps), (n,), generator=generator)
        sign = torch.randint(2, (n,), generator=generator).double() * 2 - 1
        rows = pick.nonzero()[:, 0]
        pair = torch.from_numpy(jumps)[which[rows]]                      # (k, 2) columns
        std = torch.from_numpy(scales[0])
        turn = sign[rows] * cfg.jump_size
        noise[rows, pair[:, 0]] += turn / std[pair[:, 0]]
        noise[rows, pair[:, 1]] -= turn / std[pair[:, 1]]

    def _anneal(self, cur: ParticleSet, stage: AnnealStage, estimated, score, generator) -> ParticleSet:
        cfg = self.config
        idx, cols, sig, shrink, scales, _ = self._plan(stage)
        parts = self.render_sets(estimated | set(stage.params))
        M, N = stage.layers, stage.particles
        r = cfg.final_std_ratio
        d = len(stage.params)
        fused = self._fused_args(score)
        if fused is not None:
            args = fused(parts)
            if args is not None:
                x, e, log_w = self._run_fused(cur, [(0, stage)], [args], score, generator)
                return ParticleSet(torch.from_numpy(x), torch.from_numpy(e), torch.from_numpy(log_w))
        for k in range(M):
            n = N
            cov = None
            if k > 0 and (cfg.adaptive or cfg.diffusion != "constant"):
                cov = weighted_covariance(cur.x[:, idx], cur.log_w, self.wrap[idx])
            if cfg.adaptive and k > 0:
                mv = sig > 0                          # parameters of sigma 0 have no resolution to reach
                z_lam = torch.linalg.eigvalsh(cov[mv][:, mv] / (sig[mv, None] * sig[None, mv])).clamp(min=0)
                spread = float(z_lam.sqrt().mean())                          # eq 4.45 / N
                if spread < r:                                                # aspired resolution
                    break
                n = max(MIN_PARTICLES, int(round(0.5 * (shrink ** k + spread) * N)))   # 4.43-4.46
            u0 = float(torch.rand(1, generator=generator, dtype=torch.float64))   # systematic resampling
            if k == 0 or cfg.diffusion == "constant":
                noise, scale = torch.randn(n, d, generator=generator, dtype=torch.float64), sig * shrink ** k
                if k == 0:
                    self._jump(noise, stage, generator)
            else:
                # Alg 4.4 line 6 with Sigma replaced by the set's (co)variance: alpha_m Sigma_{t,m+1}
                # on the same schedule as the constant diffusion, plus a floor of (r sigma / 2)^2 so
                # that a collapsed set keeps searching at the finest resolution; parameters of
                # sigma 0 stay put, as they do under constant diffusion
                cov = cov * shrink ** (2 * k) + torch.diag((0.5 * r * sig) ** 2)
                still = sig == 0
                cov[still] = 0.0
                cov[:, still] = 0.0
                if cfg.diffusion == "variance":
                    noise, scale = torch.randn(n, d, generator=generator, dtype=torch.float64), cov.diagonal().sqrt()
                else:
                    noise, scale = gaussian_noise(n, cov, generator), torch.ones(d, dtype=torch.float64)
            elite = int(cur.errors.numpy().argmin()) if cfg.elitist else -1   # re-evaluated undisturbed
            x = np.empty((n, self.space.dim))
            layer_kernels.propagate(cur.x.numpy(), cur.log_w.numpy(), u0, noise.numpy(), cols,
                                    scale.numpy(), elite, self.lower, self.upper, self.wrap_np, x)
            xs = torch.from_numpy(x)
            cur = self.weigh(x, score(xs, parts, stage.params) if getattr(score, "batch_relative", False)
                             else score(xs, parts))
        return cur

    def _fused_args(self, score):
        """``score.fused_args`` where this strategy can run fused (fixed sample sets, any
        diffusion) and the score function offers it, else None."""
        if self.config.adaptive:
            return None
        return getattr(score, "fused_args", None)

    def _branches_fused(self, cur: ParticleSet, stage: BranchStage, estimated, fused, score, generator):
        """:meth:`_branches` in one :func:`.layer_kernels.anneal_branches` call (fixed sample
        sets, a score function that offers ``fused_args``), drawing the random numbers in
        the order the stage-by-stage path draws them; None where a stage cannot be fused."""
        runs, est = [], estimated               # (branch, stage, its render set) in run order
        for b, branch in enumerate(stage.branches):
            est = estimated
            for s in branch:
                runs.append((b, s, self.render_sets(est | set(s.params))))
                est = est | set(s.estimates)
        args = [fused(parts) for _, _, parts in runs]
        if any(a is None for a in args):
            return None
        x, e, _ = self._run_fused(cur, [(b, s) for b, s, _ in runs], args, score, generator)
        return self.weigh(x, torch.from_numpy(e)), est

    def _run_fused(self, cur: ParticleSet, runs: list, args: list, score, generator):
        """Stages ``runs`` ([(branch, stage)], a branch's stages consecutive) with their scoring
        arguments ``args`` (``fused_args``) in one :func:`.layer_kernels.anneal_branches` call,
        drawing the random numbers in the order the layer-by-layer path draws them; returns the
        branches' final sets one after the other as ``(x, errors, log_w)`` arrays."""
        plan = np.empty((len(runs), len(layer_kernels.PLAN_COLUMNS)), np.int64)
        cols, scales, shrinks, u0, noise, parts, cl, rad = [], [], [], [], [], [], [], []
        offs = np.zeros(5, np.int64)                 # cols, scales, noise, u0, ellipsoids
        n_out = 0
        for i, ((b, s), a) in enumerate(zip(runs, args)):
            _, c, _, shrink, sc, _ = self._plan(s)
            M, N, d, E = s.layers, s.particles, len(c), len(a[1])
            plan[i] = (b, M, N, offs[0], d, offs[1], offs[2], offs[3], offs[4], E, kernels.block_size(N))
            offs += (d, M * d, M * N * d, M, E)
            cols.append(c)
            scales.append(sc.reshape(-1))
            shrinks.append(shrink)
            for k in range(M):
                u0.append(float(torch.rand(1, generator=generator, dtype=torch.float64)))
                z = torch.randn(N, d, generator=generator, dtype=torch.float64)
                if k == 0:
                    self._jump(z, s, generator)
                noise.append(z.numpy().reshape(-1))
            parts.append(a[1])
            cl.append(a[2])
            rad.append(a[3])
            if i == len(runs) - 1 or runs[i + 1][0] != b:
                n_out += N
        fk, frame = args[0][0], args[0][4:]
        x, e, log_w = np.empty((n_out, self.space.dim)), np.empty(n_out), np.empty(n_out)
        ok = layer_kernels.anneal_branches(
            np.ascontiguousarray(cur.x.double().numpy()), np.ascontiguousarray(cur.log_w.double().numpy()),
            np.ascontiguousarray(cur.errors.double().numpy()), plan, np.concatenate(cols), np.concatenate(scales),
            np.array(u0), np.concatenate(noise), np.concatenate(parts), np.concatenate(cl), np.concatenate(rad),
            layer_kernels.DIFFUSION_MODES.index(self.config.diffusion), np.array(shrinks, np.float64),
            0.5 * self.config.final_std_ratio, bool(self.config.elitist), self.lower, self.upper, self.wrap_np,
            float(self.config.beta), fk, *frame, x, e, log_w)
        if not ok:
            raise InputError("shape errors must be finite")
        score.count(int((plan[:, 1] * plan[:, 2]).sum()))
        return x, e, log_w
