"""Sampler presets (``configs/tracking/samplers.yaml``) resolved against a d.o.f. set.

A preset becomes a :class:`SamplerConfig`: a tuple of stages, each an :class:`AnnealStage`
(an annealed particle filter over some reduced parameters) or a :class:`BranchStage` (parallel
partitioning schemes whose final particle sets are merged).  SIR, APF, PS, IHS and BIHS are all
expressed this way (see the YAML file's header).
"""
from __future__ import annotations

import fnmatch
import json
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import torch

from ..body.pose import PoseSpace, full_parameter_names
from ..config import config_dir, load_yaml
from ..errors import FormatError, InputError

DIFFUSION = ("constant", "variance", "covariance")
ESTIMATES = ("best", "mean")
MIN_PARTICLES = 20


@dataclass(frozen=True)
class AnnealStage:
    """An APF over ``params`` (reduced indices); afterwards ``estimates`` count as estimated.
    ``std``: the first layer's diffusion std in units of the motion model's sigma."""

    label: str
    params: tuple[int, ...]
    estimates: tuple[int, ...]
    layers: int
    particles: int
    std: float = 1.0

    @property
    def evaluations(self) -> int:
        return self.layers * self.particles


@dataclass(frozen=True)
class BranchStage:
    """Parallel partitioning schemes: every branch is a sequence of annealing stages over the
    same parameters; their final sets are merged and re-weighted together (thesis Fig 4.13)."""

    label: str
    branches: tuple[tuple[AnnealStage, ...], ...]

    @property
    def evaluations(self) -> int:
        return sum(s.evaluations for b in self.branches for s in b)


@dataclass(frozen=True)
class ProposalConfig:
    """Limb proposals for the second search (preset key ``proposals``, see
    :mod:`.limb_proposals`): ``limbs`` as (upper, lower) reduced indices; per limb ``draws``
    upper segments, each ranked with the best of ``probes`` lower draws made for it (0: by its
    own segment alone), of which the best ``keep`` draw ``lower_draws`` lower ones each, the
    best ``render`` candidates are rendered, and a share ``share`` of the particles takes the
    best where its shape error is below ``1 + tolerance`` times the estimate's.  With
    ``separate`` that set is searched on its own, after a search from the set without the
    candidates (the better fitting estimate stays); otherwise it is the second search's only
    start."""

    limbs: tuple[tuple[tuple[int, ...], tuple[int, ...]], ...]
    draws: int = 3000
    keep: int = 30
    lower_draws: int = 150
    render: int = 64
    share: float = 0.3
    probes: int = 0
    tolerance: float = 0.0
    separate: bool = False

    @property
    def evaluations(self) -> int:
        """Renders per searched frame."""
        return len(self.limbs) * self.render


@dataclass(frozen=True)
class SamplerConfig:
    """A resolved sampling strategy (see ``configs/tracking/samplers.yaml``)."""

    name: str
    description: str
    stages: tuple[AnnealStage | BranchStage, ...]
    diffusion: str = "constant"
    final_std_ratio: float = 0.1
    beta: float = 8.0
    adaptive: bool = False
    estimate: str = "best"
    elitist: bool = True
    #: swivel jumps (preset key ``jumps``): in the first layer of every annealing stage that
    #: diffuses both parameters of some of the ``jump_pairs`` (reduced indices (upper, lower):
    #: an upper limb's torsion and the lower limb's), a share ``jump_fraction`` of the
    #: particles turns one such pair, picked at random, by +a and -a with a = +-``jump_size`` rad
    jump_pairs: tuple[tuple[int, int], ...] = ()
    jump_fraction: float = 0.0
    jump_size: float = 0.0
    #: re-searching badly fitting frames (preset key ``recover``): where an uninformed frame's
    #: relative shape error e_s / COUNT(I_F) exceeds ``recover_ratio`` (0: never) times the median
    #: of the last ``recover_window`` frames, the strategy runs once more on the frame from the set
    #: it ended with, every diffusion std times ``recover_std``, and the better fitting estimate stays
    recover_ratio: float = 0.0
    recover_window: int = 50
    recover_std: float = 2.0
    #: a second trigger of the same search (``recover.residual``): an uninformed frame whose
    #: estimate leaves a mismatch at least ``recover_width`` px thick in some camera more than
    #: ``recover_residual`` pixels larger than the smallest of the last ``recover_window``
    #: uninformed frames' (0: never; :func:`~..observe.masks.thick_residual`), plus
    #: ``recover_spread`` times how much larger their median is than that smallest (noisy masks
    #: leave a mismatch that varies by hundreds of pixels from frame to frame; clean masks mostly
    #: leave none, so that the median equals the smallest and the spread adds nothing)
    recover_residual: int = 0
    recover_width: int = 5
    recover_spread: float = 0.0
    #: after that second search, the strategy at its own diffusion runs up to ``recover_refine``
    #: more times on the frame from the better set, each kept while it fits better (``recover.refine``)
    recover_refine: int = 0
    #: the motion model's sigma of some parameters times a factor (preset key ``sigma``:
    #: {partition: factor}): (reduced index, factor) pairs, for every stage and every search
    sigma_scale: tuple[tuple[int, float], ...] = ()
    #: limb proposals for the second search (preset key ``proposals``), or None
    proposals: ProposalConfig | None = None

    @property
    def recovers(self) -> bool:
        """Whether some poorly fitting frames are searched again (preset key ``recover``)."""
        return self.recover_ratio > 0 or self.recover_residual > 0

    @property
    def evaluations(self) -> int:
        """Nominal particle evaluations per frame (fewer with adaptive sample sets)."""
        return sum(s.evaluations for s in self.stages)

    def motion_sigma(self, sigma: torch.Tensor) -> torch.Tensor:
        """``(D,)`` the motion model's per-frame sigma (eq 4.19) with the preset's ``sigma``
        factors applied (a copy)."""
        out = sigma.clone()
        for i, f in self.sigma_scale:
            out[i] = out[i] * f
        return out

    def scaled(self, factor: float, std: float = 1.0, layers: float = 1.0) -> "SamplerConfig":
        """The same strategy with every particle count multiplied by ``factor`` (>= 20 each),
        every diffusion std by ``std`` and the layer count of the first stage by ``layers``
        (>= 1): e.g. the low-variance tracking of informed prediction (thesis 6.2: 200 particles
        and 4 initial layers instead of 800 and 10, a quarter of the variance)."""
        def sc(s: AnnealStage, lay: float = 1.0) -> AnnealStage:
            return replace(s, particles=max(MIN_PARTICLES, int(round(s.particles * factor))), std=s.std * std,
                           layers=max(1, int(round(s.layers * lay))))
        first = self.stages[0]
        head = (sc(first, layers),) if isinstance(first, AnnealStage) else ()
        stages = head + tuple(sc(s) if isinstance(s, AnnealStage) else
                              replace(s, branches=tuple(tuple(sc(x) for x in b) for b in s.branches))
                              for s in self.stages[len(head):])
        return replace(self, stages=stages)

    def settings(self) -> dict:
        """Everything that decides what the strategy does (all fields but the name and the
        description), JSON-ready: ``--resume`` compares it, so that a run is not continued with a
        preset that was edited since it was written."""
        out = asdict(self)
        del out["name"], out["description"]
        return json.loads(json.dumps(out))

    def summary(self) -> str:
        lines = [f"{self.name}: {self.description}".rstrip(": "),
                 f"  diffusion {self.diffusion}, final std ratio {self.final_std_ratio:g}, beta "
                 f"{self.beta:g}, adaptive {self.adaptive}, estimate {self.estimate}; "
                 f"nominal {self.evaluations} evaluations per frame"]
        if self.jump_pairs and self.jump_fraction > 0:
            lines.append(f"  swivel jumps: {100 * self.jump_fraction:g} % of the first layer's particles, "
                         f"+-{self.jump_size:g} rad, over {len(self.jump_pairs)} limbs")
        if self.recovers:
            why = []
            if self.recover_ratio > 0:
                why.append(f"fitting {self.recover_ratio:g}x worse than the median of the last {self.recover_window}")
            if self.recover_residual > 0:
                spread = (f" plus {self.recover_spread:g}x the excess of their median over it"
                          if self.recover_spread else "")
                why.append(f"leaving over {self.recover_residual} px more mismatch {self.recover_width} px thick "
                           f"than the least of the last {self.recover_window}{spread}")
            refine = (f", then refined by up to {self.recover_refine} more run(s) of the strategy"
                      if self.recover_refine else "")
            lines.append(f"  recovery: frames {' or '.join(why)} are searched again at {self.recover_std:g}x the "
                         f"diffusion std{refine}")
        if self.proposals is not None:
            p = self.proposals
            probes = f" (each ranked with the best of {p.probes} lower draws)" if p.probes else ""
            tolerance = f", taken up to {100 * p.tolerance:g} % worse than the estimate" if p.tolerance else ""
            lines.append(f"  limb proposals in the second search: {len(p.limbs)} limbs, {p.draws} upper{probes} x "
                         f"{p.keep} kept x {p.lower_draws} lower draws, {p.render} rendered per limb "
                         f"({p.evaluations} per searched frame), share {p.share:g}{tolerance}"
                         + (", searched apart from the set without them" if p.separate else ""))
        if self.sigma_scale:
            factors = sorted({f for _, f in self.sigma_scale})
            lines.append(f"  motion model: the sigma of {len(self.sigma_scale)} parameters times "
                         f"{', '.join(f'{f:g}' for f in factors)}")
        for s in self.stages:
            if isinstance(s, AnnealStage):
                lines.append(f"  {s.label}: {len(s.params)} d.o.f., {s.layers} layers x {s.particles}")
            else:
                lines.append(f"  {s.label}: {len(s.branches)} branches")
                for b in s.branches:
                    lines.append("    " + " -> ".join(f"{x.label} ({len(x.params)}d, {x.layers}x{x.particles})"
                                                     for x in b))
        return "\n".join(lines)


def presets_path() -> Path:
    return config_dir() / "tracking" / "samplers.yaml"


def available_presets(path: str | Path | None = None) -> list[str]:
    return list(_load(path)[1])


def _load(path) -> tuple[dict, dict, Path]:
    path = Path(path) if path is not None else presets_path()
    data = load_yaml(path)
    if not isinstance(data, dict) or "presets" not in data or "partitions" not in data:
        raise FormatError(path, "expected the keys 'partitions' and 'presets'")
    return data["partitions"], data["presets"], path


def load_sampler(name: str, space: PoseSpace, path: str | Path | None = None) -> SamplerConfig:
    """Resolve preset ``name`` of the presets file (default ``configs/tracking/samplers.yaml``)
    against the parameters of ``space``.  Raises :class:`FormatError` naming the file and field."""
    partitions, presets, path = _load(path)
    if name not in presets:
        raise InputError(f"unknown sampler preset {name!r}; {path} defines: {', '.join(presets)}")
    p = presets[name]
    where = f"presets.{name}"

    def fail(msg: str, field: str):
        raise FormatError(path, msg, field=f"{where}.{field}")

    def resolve(expr, field) -> tuple[int, ...]:
        """Partition expression(s) -> sorted reduced indices ("all", "a+b", or a list of them)."""
        if expr == "all":
            return tuple(range(space.dim))
        items = expr if isinstance(expr, list) else [expr]
        out = set()
        for item in items:
            for part in str(item).split("+"):
                if part not in partitions:
                    fail(f"unknown partition {part!r}; defined: {', '.join(partitions)}", field)
                for pat in partitions[part]:
                    out.update(i for i, n in enumerate(space.names) if fnmatch.fnmatchcase(n, pat))
        return tuple(sorted(out))

    def count(value, d, bf, field, kind) -> int:
        """An integer, "auto" (eqs 4.40-4.41) or "auto x F" (F times the auto value)."""
        text = str(value).replace(" ", "")
        if text.startswith("auto"):
            try:
                factor = float(text[5:]) if text.startswith("autox") else 1.0 if text == "auto" else None
            except ValueError:
                factor = None
            if factor is None or factor <= 0:
                fail(f"{kind} must be a positive integer, 'auto' or 'auto x F', got {value!r}", field)
            if kind == "layers":
                return max(1, math.floor(factor * 2 * math.sqrt(d)))
            return max(MIN_PARTICLES, math.ceil(factor * 20 * d / bf))
        try:
            v = int(value)
        except (TypeError, ValueError):
            fail(f"{kind} must be a positive integer, 'auto' or 'auto x F', got {value!r}", field)
        if v < 1:
            fail(f"{kind} must be positive, got {v}", field)
        return v if kind == "layers" else max(MIN_PARTICLES, math.ceil(v / bf))

    def stage(label, params, estimates, spec, bf, field) -> AnnealStage | None:
        if not params:
            return None
        std = spec.get("std", 1.0)
        if not isinstance(std, (int, float)) or not std > 0:
            fail(f"std must be a positive number, got {std!r}", field)
        return AnnealStage(label, params, estimates, count(spec.get("layers", 1), len(params), bf, field, "layers"),
                           count(spec.get("particles", 100), len(params), bf, field, "particles"), float(std))

    def sequence(items, spec, bf, field) -> tuple[AnnealStage, ...]:
        out = []
        for k, item in enumerate(items):
            params = resolve(item, f"{field}[{k}]")
            s = stage(str(item), params, params, spec, bf, f"{field}[{k}]")
            if s is not None:
                out.append(s)
        return tuple(out)

    stages: list[AnnealStage | BranchStage] = []
    specs = p.get("stages")
    if not isinstance(specs, list) or not specs:
        fail("a preset needs a non-empty list of stages", "stages")
    for i, spec in enumerate(specs):
        field = f"stages[{i}]"
        if not isinstance(spec, dict):
            fail("a stage must be a mapping", field)
        if "branches" in spec:
            bf = len(spec["branches"])
            branches = tuple(b for b in (sequence(seq, spec, bf, f"{field}.branches[{k}]")
                                         for k, seq in enumerate(spec["branches"])) if b)
            covered = {frozenset(i for s in b for i in s.params) for b in branches}
            if len(covered) > 1:
                fail("every branch must estimate the same parameters", field)
            if branches:
                stages.append(BranchStage(f"branches {i}", branches))
        elif "sequence" in spec:
            stages.extend(sequence(spec["sequence"], spec, 1, f"{field}.sequence"))
        elif "params" in spec:
            params = resolve(spec["params"], f"{field}.params")
            est = resolve(spec["estimates"], f"{field}.estimates") if "estimates" in spec else params
            label = "all" if spec["params"] == "all" else "+".join(map(str, spec["params"])) \
                if isinstance(spec["params"], list) else str(spec["params"])
            s = stage(label, params, est, spec, 1, field)
            if s is not None:
                stages.append(s)
        else:
            fail("a stage needs 'params', 'sequence' or 'branches'", field)
    jumps = p.get("jumps", {})
    if not isinstance(jumps, dict) or set(jumps) - {"pairs", "fraction", "size"}:
        fail("jumps must be a mapping with the keys pairs, fraction and size", "jumps")
    pairs = jumps.get("pairs", [])
    if not isinstance(pairs, list) or not all(isinstance(q, list) and len(q) == 2 and all(isinstance(n, str) for n in q)
                                              for q in pairs):
        fail("jumps.pairs must be a list of [upper, lower] parameter names (e.g. ['OAL.rt', 'UAL.rt'])", "jumps.pairs")
    known = set(full_parameter_names(space.tables)) | set(space.names)
    unknown = sorted({n for q in pairs for n in q} - known)
    if unknown:
        fail(f"unknown parameter names {unknown} (e.g. 'OAL.rt')", "jumps.pairs")
    # pairs outside the active d.o.f. set (e.g. torsions it locks) are left out
    jump_pairs = tuple((space.names.index(a), space.names.index(b)) for a, b in pairs
                       if a in space.names and b in space.names)
    fraction, size = jumps.get("fraction", 0.0), jumps.get("size", 0.0)
    if not isinstance(fraction, (int, float)) or not 0 <= fraction < 1:
        fail(f"the share of jumping particles must be in [0, 1), got {fraction!r}", "jumps.fraction")
    if not isinstance(size, (int, float)) or size < 0 or (fraction > 0 and size == 0):
        fail(f"the jump must be a positive angle in rad, got {size!r}", "jumps.size")
    recover = p.get("recover", {})
    keys = ("ratio", "window", "std", "residual", "width", "spread", "refine")
    if not isinstance(recover, dict) or set(recover) - set(keys):
        fail(f"recover must be a mapping with the keys {', '.join(keys)}", "recover")
    ratio, window, rstd = recover.get("ratio", 0.0), recover.get("window", 50), recover.get("std", 2.0)
    if not isinstance(ratio, (int, float)) or isinstance(ratio, bool) or not (ratio == 0 or ratio >= 1):
        fail(f"recover.ratio must be 0 (off) or >= 1, got {ratio!r}", "recover.ratio")
    if not isinstance(window, int) or isinstance(window, bool) or window < 1:
        fail(f"recover.window must be a positive number of frames, got {window!r}", "recover.window")
    if not isinstance(rstd, (int, float)) or isinstance(rstd, bool) or not rstd > 0:
        fail(f"recover.std must be a positive factor, got {rstd!r}", "recover.std")
    residual, width = recover.get("residual", 0), recover.get("width", 5)
    if not isinstance(residual, int) or isinstance(residual, bool) or residual < 0:
        fail(f"recover.residual must be an area in pixels (0: off), got {residual!r}", "recover.residual")
    if not isinstance(width, int) or isinstance(width, bool) or width < 2:
        fail(f"recover.width must be a thickness in pixels (>= 2), got {width!r}", "recover.width")
    spread = recover.get("spread", 0.0)
    if not isinstance(spread, (int, float)) or isinstance(spread, bool) or spread < 0:
        fail(f"recover.spread must be a factor >= 0 (0: off), got {spread!r}", "recover.spread")
    refine = recover.get("refine", 0)
    if not isinstance(refine, int) or isinstance(refine, bool) or refine < 0:
        fail(f"recover.refine must be a number of runs (0: off), got {refine!r}", "recover.refine")
    scale = p.get("sigma", {})
    if not isinstance(scale, dict):
        fail("sigma must be a mapping of partition names to factors (e.g. {spine: 2})", "sigma")
    sigma_scale = {}
    for part, f in scale.items():
        if not isinstance(f, (int, float)) or isinstance(f, bool) or not f > 0:
            fail(f"the factor of {part!r} must be a positive number, got {f!r}", f"sigma.{part}")
        for i in resolve(part, f"sigma.{part}"):
            sigma_scale[i] = sigma_scale.get(i, 1.0) * float(f)
    proposals = p.get("proposals")
    if proposals is not None:
        proposals = _proposals(proposals, resolve, fail)
        if not (ratio > 0 or residual > 0):
            fail("limb proposals feed the second search: they need recover (ratio or residual)", "proposals")
    cfg = SamplerConfig(name, str(p.get("description", "")).strip(), tuple(stages),
                        diffusion=str(p.get("diffusion", "constant")),
                        final_std_ratio=float(p.get("final_std_ratio", 0.1)), beta=float(p.get("beta", 8.0)),
                        adaptive=bool(p.get("adaptive", False)), estimate=str(p.get("estimate", "best")),
                        elitist=bool(p.get("elitist", True)), jump_pairs=jump_pairs,
                        jump_fraction=float(fraction), jump_size=float(size), recover_ratio=float(ratio),
                        recover_window=int(window), recover_std=float(rstd), recover_residual=int(residual),
                        recover_width=int(width), recover_spread=float(spread), recover_refine=int(refine),
                        sigma_scale=tuple(sorted(sigma_scale.items())),
                        proposals=proposals)
    if cfg.diffusion not in DIFFUSION:
        fail(f"diffusion must be one of {DIFFUSION}, got {cfg.diffusion!r}", "diffusion")
    if cfg.estimate not in ESTIMATES:
        fail(f"estimate must be one of {ESTIMATES}, got {cfg.estimate!r}", "estimate")
    if not 0 < cfg.final_std_ratio <= 1:
        fail(f"final_std_ratio must be in (0, 1], got {cfg.final_std_ratio}", "final_std_ratio")
    estimated = set()
    for s in cfg.stages:
        if isinstance(s, AnnealStage):
            estimated.update(s.estimates)
        else:
            estimated.update(i for x in s.branches[0] for i in x.params)
    missing = [space.names[i] for i in range(space.dim) if i not in estimated]
    if missing:
        fail(f"no stage estimates {', '.join(missing)}", "stages")
    return cfg


def _proposals(spec, resolve, fail) -> ProposalConfig | None:
    """The preset key ``proposals`` (see :class:`ProposalConfig`); limbs of which the d.o.f. set
    lacks the upper or the lower parameters are left out (None if all are)."""
    keys = ("limbs", "draws", "keep", "lower_draws", "render", "share", "probes", "tolerance", "separate")
    if not isinstance(spec, dict) or set(spec) - set(keys) or "limbs" not in spec:
        fail(f"proposals must be a mapping with the key limbs and optionally {', '.join(keys[1:])}", "proposals")
    items = spec["limbs"]
    if not isinstance(items, list) or not items or not all(isinstance(q, list) and len(q) == 2 for q in items):
        fail("proposals.limbs must be a list of [upper, lower] partitions (e.g. [upper_arm_L, forearm_L])",
             "proposals.limbs")
    limbs = []
    for k, (up, low) in enumerate(items):
        upper, lower = resolve(up, f"proposals.limbs[{k}]"), resolve(low, f"proposals.limbs[{k}]")
        if set(upper) & set(lower):
            fail(f"the partitions {up!r} and {low!r} share parameters", f"proposals.limbs[{k}]")
        if upper and lower:
            limbs.append((upper, lower))
    counts = {}
    defaults = ProposalConfig(())
    for key in keys[1:5]:
        v = spec.get(key, getattr(defaults, key))
        if not isinstance(v, int) or isinstance(v, bool) or v < 1:
            fail(f"proposals.{key} must be a positive integer, got {v!r}", f"proposals.{key}")
        counts[key] = v
    if counts["keep"] > counts["draws"]:
        fail(f"proposals.keep ({counts['keep']}) cannot exceed proposals.draws ({counts['draws']})", "proposals.keep")
    if counts["render"] > counts["keep"] * counts["lower_draws"]:
        fail(f"proposals.render ({counts['render']}) cannot exceed keep x lower_draws "
             f"({counts['keep'] * counts['lower_draws']})", "proposals.render")
    probes = spec.get("probes", defaults.probes)
    if not isinstance(probes, int) or isinstance(probes, bool) or probes < 0:
        fail(f"proposals.probes must be an integer >= 0, got {probes!r}", "proposals.probes")
    tolerance = spec.get("tolerance", defaults.tolerance)
    if not isinstance(tolerance, (int, float)) or isinstance(tolerance, bool) or tolerance < 0:
        fail(f"proposals.tolerance must be a number >= 0, got {tolerance!r}", "proposals.tolerance")
    share = spec.get("share", defaults.share)
    if not isinstance(share, (int, float)) or isinstance(share, bool) or not 0 < share <= 1:
        fail(f"proposals.share must be in (0, 1], got {share!r}", "proposals.share")
    separate = spec.get("separate", defaults.separate)
    if not isinstance(separate, bool):
        fail(f"proposals.separate must be true or false, got {separate!r}", "proposals.separate")
    return ProposalConfig(tuple(limbs), share=float(share), probes=probes, tolerance=float(tolerance),
                          separate=separate, **counts) if limbs else None
