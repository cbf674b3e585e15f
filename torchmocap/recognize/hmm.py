"""A small discrete-state HMM in log space: transitions learned from label sequences, Viterbi
decoding, forward-backward posteriors and online forward filtering (the temporal smoothing of
activity labels the thesis proposes in 6.1.3)."""
from __future__ import annotations

import numpy as np
from scipy.special import logsumexp

from ..errors import InputError


def segment_statistics(sequences: list[np.ndarray], n_states: int, fps: list[float]):
    """From integer label sequences: ``(durations (S,) seconds summed, segments (S,),
    follow (S, S) counts of segment c followed by c')``."""
    dur = np.zeros(n_states)
    seg = np.zeros(n_states)
    follow = np.zeros((n_states, n_states))
    for y, f in zip(sequences, fps):
        y = np.asarray(y)
        if len(y) == 0:
            continue
        cut = np.nonzero(np.diff(y))[0] + 1
        starts = np.r_[0, cut]
        ends = np.r_[cut, len(y)]
        for a, b in zip(starts, ends):
            dur[y[a]] += (b - a) / f
            seg[y[a]] += 1
        for a, b in zip(y[starts[:-1]], y[starts[1:]]):
            follow[a, b] += 1
    return dur, seg, follow


def transition_matrix(dur: np.ndarray, seg: np.ndarray, follow: np.ndarray, fps: float, *,
                      unknown: int, unknown_duration: float = 1.0, unknown_share: float = 0.1) -> np.ndarray:
    """``(S, S)`` log transition probabilities per frame at ``fps``.

    A state stays with probability ``1 - 1 / (mean duration * fps)``; when it leaves it goes to
    the states that followed it in training (add-one smoothed over the known states) or, with
    probability ``unknown_share``, to the state ``unknown`` (which lasts ``unknown_duration``
    seconds on average and is left for any known state alike)."""
    S = len(dur)
    if fps <= 0:
        raise InputError(f"frame rate must be positive, got {fps}")
    known = np.array([s for s in range(S) if s != unknown], dtype=int)
    mean_dur = np.where(seg > 0, dur / np.maximum(seg, 1), unknown_duration)
    mean_dur[unknown] = unknown_duration
    stay = np.clip(1.0 - 1.0 / np.maximum(mean_dur * fps, 1.0 + 1e-9), 0.0, 1.0 - 1e-9)
    A = np.zeros((S, S))
    for c in range(S):
        if c == unknown:
            A[c, known] = (1.0 - stay[c]) / max(len(known), 1)
        else:
            f = follow[c, known] + 1.0
            f[known == c] = 0.0
            out = f / f.sum() if f.sum() > 0 else np.zeros(len(known))
            A[c, known] = (1.0 - stay[c]) * (1.0 - unknown_share) * out
            A[c, unknown] = (1.0 - stay[c]) * unknown_share
        A[c, c] = stay[c]
    A /= A.sum(1, keepdims=True)
    with np.errstate(divide="ignore"):
        return np.log(A)


def viterbi(log_e: np.ndarray, log_a: np.ndarray, log_start: np.ndarray) -> np.ndarray:
    """``(T,)`` most probable state path for emissions ``log_e (T, S)``."""
    T, S = log_e.shape
    back = np.zeros((T, S), dtype=np.int64)
    delta = log_start + log_e[0]
    for t in range(1, T):
        cand = delta[:, None] + log_a                 # (from, to)
        back[t] = np.argmax(cand, 0)
        delta = cand[back[t], np.arange(S)] + log_e[t]
    path = np.empty(T, dtype=np.int64)
    path[-1] = int(np.argmax(delta))
    for t in range(T - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    return path


def forward_step(log_alpha: np.ndarray | None, log_e_t: np.ndarray, log_a: np.ndarray,
                 log_start: np.ndarray) -> np.ndarray:
    """One step of forward filtering: normalised ``log p(state_t | emissions up to t)``."""
    prior = log_start if log_alpha is None else logsumexp(log_alpha[:, None] + log_a, axis=0)
    a = prior + log_e_t
    return a - logsumexp(a)


def posteriors(log_e: np.ndarray, log_a: np.ndarray, log_start: np.ndarray) -> np.ndarray:
    """``(T, S)`` state posteriors given all emissions (forward-backward)."""
    T, S = log_e.shape
    fwd = np.empty((T, S))
    a = None
    for t in range(T):
        a = forward_step(a, log_e[t], log_a, log_start)
        fwd[t] = a
    bwd = np.zeros((T, S))
    for t in range(T - 2, -1, -1):
        b = logsumexp(log_a + (log_e[t + 1] + bwd[t + 1])[None, :], axis=1)
        bwd[t] = b - logsumexp(b)
    p = fwd + bwd
    p -= logsumexp(p, axis=1, keepdims=True)
    return np.exp(p)
