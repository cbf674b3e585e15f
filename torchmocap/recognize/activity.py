"""Activity recognition from motion snippets (thesis 6.1.3), scikit-learn style.

:class:`ActivityRecognizer` keeps a :class:`~torchmocap.motion.graph.MotionGraph` of labelled
training snippets.  A frame is described by the snippet of its recent motion; its label is the
label of the nearest training snippet if that is within ``relax x eps_sn``, else ``unknown``.

The distance (``features``): by default ``"motion"``, eq 6.5 over :func:`motion_features`:
every joint's positions relative to their mean over the snippet (the motion) and, at
``posture_weight``, that mean (the posture), with relax = 1 (5 cm in their unit).  The
thesis's eq 6.5 on the raw snippets (``"snippet"``, relax 2 = 10 cm; the thesis suggests 3)
adds a difference in posture (how a person carries the arms during a squat) into every one of
the s poses, so it is dominated by posture, which differs between people.  On the CMU exercise
sessions with the mocap6 labels (ground-truth joints, benchmarks/activity_eval.py): across
subjects (13_29 + 13_30 -> 14_14) the motion features label 82 % of the frames right, raw
snippets 49 %; on the same subject (13_29 -> 13_30) 93 % and 94 %, where 91 % and 98 % of the
frames of the activity missing from training (Jog) come out ``unknown``.  The unknown
threshold of the motion features is a narrow choice there: at relax 1.1 the Jog frames took a
known label, at 0.9 the accuracy across subjects fell to 76 %.  Raw snippets weigh a posture
difference (s + 1) / ``posture_weight`` times more, so they remain the option where posture
alone tells activities apart (an arm held up against down).

With ``smoothing="hmm"`` (default) the per-frame evidence feeds an HMM over the classes plus ``unknown`` whose transitions come
from the training label sequences (how long each activity lasts, which follows which): the
thesis's proposed extension.  Emission scores: ``exp(-d_c / temperature)`` with d_c the
distance to the nearest snippet of class c among the ``k`` nearest (``unknown`` scores as a
class at distance ``relax x eps_sn``), so without smoothing the rule above is the arg max.

Any number of label streams (e.g. left hand, right hand, trunk) share one graph.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin

from ..errors import InputError
from ..motion.graph import GraphSettings, MotionGraph
from ..motion.index import SnippetIndex
from ..motion.snippets import (
    JointTrack,
    SnippetHistory,
    motion_features,
    pelvis_offsets,
    track_snippets,
)
from . import hmm

UNKNOWN = "unknown"
SMOOTHING = ("hmm", "none")
FEATURES = ("snippet", "motion")
#: the unknown threshold (in eps_sn) of each kind of features when ``relax`` is not given
DEFAULT_RELAX = {"snippet": 2.0, "motion": 1.0}
DEFAULT_STREAM = "label"


def _as_streams(y, n: int, name: str) -> dict[str, np.ndarray]:
    """Per-frame labels as {stream: (n,) str array}; a plain sequence is the stream 'label'."""
    streams = dict(y) if isinstance(y, dict) else {DEFAULT_STREAM: y}
    out = {}
    for s, lab in streams.items():
        lab = np.asarray(lab).astype(str)
        if lab.shape != (n,):
            raise InputError(f"{name}: stream {s!r} has {lab.shape[0] if lab.ndim else 0} labels for {n} frames")
        if (lab == UNKNOWN).any():
            raise InputError(f"{name}: {UNKNOWN!r} is reserved for frames that match no training class")
        out[s] = lab
    return out


@dataclass
class _Stream:
    classes: list[str]          # known classes; state index = position, unknown = len(classes)
    dur: np.ndarray             # (S,) seconds of training frames per state
    seg: np.ndarray             # (S,) segments per state
    follow: np.ndarray          # (S, S) segment successions


class ActivityRecognizer(ClassifierMixin, BaseEstimator):
    """Per-frame activity labels from joint tracks.

    Args:
        s, min_move, eps_sn, eps_tn: snippet and graph settings (thesis: 7, 2 cm, 5 cm, 25).
        relax: frames whose nearest training snippet is farther than ``relax * eps_sn`` are
            ``unknown`` (default: 2 for ``features="snippet"``, 1 for ``"motion"``, see above).
        k: nearest snippets consulted per frame.
        smoothing: ``"hmm"`` or ``"none"``.
        temperature: metres; softness of the emission scores.
        unknown_share: probability of going to ``unknown`` when an activity ends.
        frame: snippet frame, ``"heading"`` (default) or the thesis's ``"pelvis"``
            (:mod:`torchmocap.motion.snippets`).
        features: ``"motion"`` (default, :func:`motion_features`) or ``"snippet"`` (eq 6.5 on
            the raw snippets, the thesis's distance).
        posture_weight: weight of the mean posture in the ``"motion"`` features.

    ``fit(X, y)``: X a list of :class:`JointTrack`, y per track a ``(T,)`` label sequence or a
    dict {stream: (T,) labels}.  ``predict(track)`` -> ``(T,)`` labels (``stream=`` picks one of
    several streams), ``predict_proba`` -> ``(T, n_classes + 1)`` with columns
    ``classes_(stream) + ["unknown"]``.  ``partial_fit`` adds sequences; ``update(positions)``
    labels one new frame online (forward filtering), ``reset()`` starts a new online sequence.
    """

    def __init__(self, s: int = 7, min_move: float = 0.02, eps_sn: float = 0.05, eps_tn: int = 25,
                 relax: float | None = None, k: int = 32, smoothing: str = "hmm", temperature: float = 0.02,
                 unknown_share: float = 0.1, frame: str = "heading", features: str = "motion",
                 posture_weight: float = 1.0):
        self.s = s
        self.min_move = min_move
        self.eps_sn = eps_sn
        self.eps_tn = eps_tn
        self.relax = relax
        self.k = k
        self.smoothing = smoothing
        self.temperature = temperature
        self.unknown_share = unknown_share
        self.frame = frame
        self.features = features
        self.posture_weight = posture_weight

    # -- training ---------------------------------------------------------------------------
    def fit(self, X: list[JointTrack], y: list) -> "ActivityRecognizer":
        if self.smoothing not in SMOOTHING:
            raise InputError(f"smoothing must be one of {SMOOTHING}, got {self.smoothing!r}")
        if self.features not in FEATURES:
            raise InputError(f"features must be one of {FEATURES}, got {self.features!r}")
        self.graph_ = MotionGraph(GraphSettings(self.s, self.min_move, self.eps_sn, self.eps_tn, self.frame))
        self.streams_: dict[str, _Stream] = {}
        self._fps: list[float] = []
        self._train_labels: dict[str, list[np.ndarray]] = {}
        return self.partial_fit(X, y)

    def partial_fit(self, X: list[JointTrack], y: list) -> "ActivityRecognizer":
        if not hasattr(self, "graph_"):
            return self.fit(X, y)
        if isinstance(X, JointTrack):
            X, y = [X], [y]
        if len(X) != len(y):
            raise InputError(f"{len(X)} tracks but {len(y)} label sets")
        for track, lab in zip(X, y):
            streams = _as_streams(lab, len(track), track.name)
            if self.streams_ and set(streams) != set(self.streams_):
                raise InputError(f"{track.name}: label streams {sorted(streams)} differ from the "
                                 f"training streams {sorted(self.streams_)}")
            self.graph_.add_track(track, streams)
            self._fps.append(track.fps)
            for s, lab_s in streams.items():
                self._train_labels.setdefault(s, []).append(lab_s)
        self._refresh()
        return self

    def _refresh(self) -> None:
        """Classes, HMM statistics and vertex labels from the training label sequences."""
        for s, seqs in self._train_labels.items():
            classes = sorted(set(np.concatenate(seqs)))
            ids = [np.searchsorted(classes, q) for q in seqs]
            self.streams_[s] = _Stream(classes, *hmm.segment_statistics(ids, len(classes) + 1, self._fps))
        self._vertex_labels = {s: np.searchsorted(self.streams_[s].classes,
                                                  np.array(self.graph_.labels_of(range(len(self.graph_)), s), dtype=str))
                               for s in self.streams_}
        self._offsets = pelvis_offsets()
        if self.features == "snippet":
            self._index = self.graph_.index
        else:
            self._index = SnippetIndex((self.s + 1) * 84)
            self._index.add(self._features(self.graph_.index.data))
        self.reset()

    @classmethod
    def from_graph(cls, graph: MotionGraph, **params) -> "ActivityRecognizer":
        """A recognizer over an existing labelled graph (e.g. from ``torchmocap learn``); the
        HMM statistics come from the labels of its vertices, each covering the frames up to
        the next vertex of its sequence."""
        st = graph.settings
        rec = cls(s=st.s, min_move=st.min_move, eps_sn=st.eps_sn, eps_tn=st.eps_tn, frame=st.frame, **params)
        if len(graph) == 0:
            raise InputError("the motion graph is empty")
        streams = sorted(graph.g.nodes[0]["labels"])
        if not streams:
            raise InputError("the motion graph has no labels: learn it with --labels")
        unlabelled = [v for v in graph.g.nodes if set(graph.g.nodes[v]["labels"]) != set(streams)]
        if unlabelled:
            raise InputError(f"{len(unlabelled)} graph vertices lack labels of the streams {streams} "
                             "(e.g. vertices learned online by track --learn); recognise with a graph "
                             "learned from labelled sequences")
        rec.graph_, rec.streams_, rec._fps, rec._train_labels = graph, {}, [], {s: [] for s in streams}
        seqs = np.array([graph.g.nodes[v]["seq"] for v in range(len(graph))])
        frames = np.array([graph.g.nodes[v]["frame"] for v in range(len(graph))])
        for q in np.unique(seqs):
            members = np.nonzero(seqs == q)[0]
            members = members[np.argsort(frames[members])]
            span = np.diff(np.r_[frames[members], frames[members[-1]] + 1])
            rec._fps.append(graph.sequence_fps[q])
            for s in streams:
                rec._train_labels[s].append(np.repeat(np.array(graph.labels_of(members, s), dtype=str), span))
        rec._refresh()
        return rec

    # -- inference --------------------------------------------------------------------------
    def classes_(self, stream: str | None = None) -> list[str]:
        """Known classes of a stream followed by ``"unknown"`` (the predict_proba columns)."""
        return self._stream(stream)[1].classes + [UNKNOWN]

    def _stream(self, stream):
        if not hasattr(self, "graph_"):
            raise InputError("the recognizer is not fitted")
        if stream is None:
            if len(self.streams_) != 1:
                raise InputError(f"several label streams {sorted(self.streams_)}: pass stream=")
            stream = next(iter(self.streams_))
        if stream not in self.streams_:
            raise InputError(f"unknown label stream {stream!r}; known: {sorted(self.streams_)}")
        return stream, self.streams_[stream]

    def _log_emissions(self, snippets: np.ndarray, stream: str) -> np.ndarray:
        """``(n, S)`` log emission scores of query snippets ``(n, d)``."""
        st = self.streams_[stream]
        C = len(st.classes)
        dist, idx = self._index.kneighbors(self._features(snippets), self.k)
        lab = self._vertex_labels[stream][idx]                       # (n, k)
        d_c = np.full((len(snippets), C + 1), np.inf)
        for c in range(C):
            d_c[:, c] = np.where(lab == c, dist, np.inf).min(1)
        d_c[:, C] = self.relax_ * self.eps_sn
        return -d_c / self.temperature

    @property
    def relax_(self) -> float:
        """The unknown threshold in use (``relax`` or the features' default)."""
        return DEFAULT_RELAX[self.features] if self.relax is None else float(self.relax)

    def _features(self, snippets: np.ndarray) -> np.ndarray:
        """Recognition features of flat snippets ``(n, s * 84)`` (the snippets themselves for
        ``features="snippet"``)."""
        if self.features == "snippet":
            return snippets
        return motion_features(snippets, self.s, self.posture_weight)

    def _hmm(self, stream: str, fps: float):
        st = self.streams_[stream]
        C = len(st.classes)
        log_a = hmm.transition_matrix(st.dur, st.seg, st.follow, fps, unknown=C,
                                      unknown_share=self.unknown_share)
        prior = st.dur + 1e-9
        prior[C] = prior.sum() * self.unknown_share
        return log_a, np.log(prior / prior.sum())

    def _frame_snippets(self, track: JointTrack) -> np.ndarray:
        _, snips, frame_vertex = track_snippets(track, self.s, self.min_move, frame=self.frame)
        return snips[frame_vertex]

    def predict_proba(self, track: JointTrack, stream: str | None = None) -> np.ndarray:
        stream, _ = self._stream(stream)
        log_e = self._log_emissions(self._frame_snippets(track), stream)
        if self.smoothing == "none":
            p = np.exp(log_e - log_e.max(1, keepdims=True))
            return p / p.sum(1, keepdims=True)
        return hmm.posteriors(log_e, *self._hmm(stream, track.fps))

    def predict(self, track: JointTrack, stream: str | None = None) -> np.ndarray:
        """``(T,)`` labels (Viterbi path with HMM smoothing)."""
        stream, st = self._stream(stream)
        log_e = self._log_emissions(self._frame_snippets(track), stream)
        states = log_e.argmax(1) if self.smoothing == "none" else hmm.viterbi(log_e, *self._hmm(stream, track.fps))
        return np.array(self.classes_(stream), dtype=object)[states].astype(str)

    def score(self, X, y, stream: str | None = None) -> float:
        """Frame accuracy over tracks ``X`` with labels ``y`` (classes absent from training count
        as correct when predicted ``unknown``)."""
        stream, st = self._stream(stream)
        hits = n = 0
        for track, lab in zip([X] if isinstance(X, JointTrack) else X, [y] if isinstance(X, JointTrack) else y):
            truth = _as_streams(lab, len(track), track.name)[stream]
            truth = np.where(np.isin(truth, st.classes), truth, UNKNOWN)
            hits += int((self.predict(track, stream) == truth).sum())
            n += len(truth)
        return hits / max(n, 1)

    # -- online -----------------------------------------------------------------------------
    def reset(self, fps: float = 25.0) -> None:
        """Start a new online sequence (frame rate ``fps``) for :meth:`update`."""
        self._online = {"history": SnippetHistory(self.s, self.min_move, self._offsets, self.frame), "alpha": {},
                        "hmm": {s: self._hmm(s, float(fps)) for s in self.streams_} if self.smoothing == "hmm" else {}}

    def update(self, positions: np.ndarray) -> dict[str, str]:
        """Label one new frame of joint positions ``(28, 3)`` online: {stream: label}."""
        on = self._online
        pos = np.asarray(positions, dtype=np.float64)
        if pos.shape != (28, 3):
            raise InputError(f"joint positions must be (28, 3), got {pos.shape}")
        on["history"].push(pos)
        q = on["history"].snippet()[None]
        out = {}
        for stream in self.streams_:
            log_e = self._log_emissions(q, stream)[0]
            if self.smoothing == "none":
                state = int(np.argmax(log_e))
            else:
                on["alpha"][stream] = hmm.forward_step(on["alpha"].get(stream), log_e, *on["hmm"][stream])
                state = int(np.argmax(on["alpha"][stream]))
            out[stream] = self.classes_(stream)[state]
        return out
