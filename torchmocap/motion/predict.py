"""Informed prediction with a self-trained motion graph (thesis 6.1.2, Alg 6.1).

:class:`MotionPredictor` follows the tracker's estimates.  Each frame it

- decides whether anything moved, by frame differencing of the foreground masks: fewer than
  ``still_pixels`` changed pixels in every camera means *no motion* (the thesis's eps_pc = 30
  at 384x288 with eps_ad = 50 on grey images; masks differ by 0 or 255, so only eps_pc
  matters; it scales with the image area);
- otherwise looks up the snippet of the recent estimates (eqs 6.1-6.4, the last s poses that
  moved >= 2 cm) in the graph: every vertex within ``match_radius`` is a match; the poses of
  the nearest ``max_matches`` matches and of their ATN successors up to ``depth`` steps become
  predictions, aligned to the current estimate by eq 6.11 (``H'_p = H_c H_i^-1 H_p`` on the
  pelvis) and, by default, carrying the current joint angles plus the change from the match
  to the successor (the successor's own angles were 70 mm off the next pose on CMU 13_30,
  the change 21 mm; see checkpoints/README.md);
- after an uninformed frame, turns the new estimate (if it moved >= 2 cm) into a vertex,
  linked to the previously inserted vertex or, right after informed frames, to the vertex
  whose prediction won the last informed frame; new vertices wait ``delay`` seconds before
  they join the graph, so that a new motion is not matched with itself at once.

For ``--resume`` the predictor's state after a frame is plain data (:meth:`state`, kept with
the particle set), and every vertex it adds to the graph is appended to a log
(:meth:`MotionPredictor.__init__` ``log``: one JSON line per vertex, with the frame it was added
at); :meth:`restore` replays the log up to the last finished frame onto the graph the run
started from, which rebuilds the grown graph exactly.
"""
from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import torch

from ..body import BodyModel
from ..body.rotations import euler_to_matrix, matrix_to_euler
from ..errors import InputError
from .graph import MotionGraph
from .index import SnippetIndex
from .snippets import SnippetHistory, motion_features, null_pelvis_rotation, pelvis_offsets

MODES = ("uninformed", "informed", "still")
#: default match radius (m) of each kind of match features (PredictionSettings)
MATCH_RADIUS = {"motion": 0.05, "snippet": 0.10}
#: weight of the mean posture in the motion features that matches compare
MATCH_POSTURE_WEIGHT = 1.0


@dataclass(frozen=True)
class PredictionSettings:
    """depth: successors per match (3); max_matches: nearest matches used (8); delay: seconds
    before a new vertex joins the graph (2); still_pixels: changed mask pixels per camera below
    which a frame counts as no motion, at 384x288 (30; scaled with the image area);
    match_features: what the match compares, ``"motion"`` (default: the snippets'
    :func:`~.snippets.motion_features`, each joint's motion about its mean over the snippet plus
    that mean posture) or ``"snippet"`` (eq 6.5 on the raw snippets, the thesis);
    match_radius: metres within which a vertex matches the current snippet, in the distance of
    ``match_features`` (None: 0.05 = the thesis's eps_sn for ``"motion"``, 0.10 for
    ``"snippet"``).  Measured on CMU 13_30 with a graph of tracked 13_29: raw snippets within
    5 cm matched 0.2-2 % of the frames, within 10 cm 48-72 % (two tracks of 13_29); a
    prediction carries the current joint angles plus the successor's change (``joint_motion``),
    so a posture difference between the match and the current pose does not enter it, and
    motion features within 5 cm matched 86 % (README: informed prediction);
    joint_motion: the joint angles of a prediction are the current
    ones plus the change from the match to its successor (True), or the successor's own (False,
    the thesis: eq 6.11 moves the pelvis only)."""

    depth: int = 3
    max_matches: int = 8
    delay: float = 2.0
    still_pixels: float = 30.0
    match_features: str = "motion"
    match_radius: float | None = None
    joint_motion: bool = True

    def radius(self) -> float:
        """The match radius in use (``match_radius`` or the default of ``match_features``)."""
        if self.match_features not in MATCH_RADIUS:
            raise InputError(f"match_features must be one of {tuple(MATCH_RADIUS)}, got {self.match_features!r}")
        return MATCH_RADIUS[self.match_features] if self.match_radius is None else float(self.match_radius)


class MotionPredictor:
    """Predictions from, and online learning of, a motion graph for one tracked sequence.

    Args:
        graph: the motion graph (may be empty; it grows when ``learn`` is true).
        model: the tracking body (forward kinematics of the estimates).
        fps: frame rate of the sequence; learn: insert uninformed estimates into the graph.
    """

    def __init__(self, graph: MotionGraph, model: BodyModel, fps: float, *, learn: bool = True,
                 settings: PredictionSettings | None = None, name: str = "tracked", log=None):
        if len(graph) and np.isnan(graph.poses).any():
            raise InputError("the motion graph holds vertices without poses (learned from joint "
                             "positions only, e.g. TUM-kitchen CSV); predictions need pose files")
        self.graph = graph
        self.model = model
        self.fps = float(fps)
        self.learn = bool(learn)
        self.settings = settings or PredictionSettings()
        self._radius = self.settings.radius()
        self._motion_index: SnippetIndex | None = None   # motion features of the graph's vertices
        self.seq = graph.new_sequence(name, fps) if learn else None
        null = null_pelvis_rotation(model)          # the rest orientation B of the pelvis
        self._base = torch.from_numpy(null)
        st = graph.settings
        self._history = SnippetHistory(st.s, st.min_move, pelvis_offsets(model), st.frame, null)  # recent estimates
        self._pending: list[dict] = []             # vertices waiting for the delay
        self._last_vertex: int | None = None       # the vertex a new one links to
        self._previous_mode = "uninformed"
        self._winner: int | None = None
        self.log = log                             # a text file: one JSON line per added vertex

    # -- frame differencing -----------------------------------------------------------------
    def is_still(self, foreground, previous) -> bool:
        """No motion between two frames' masks (lists of ``(H, W)`` arrays, one per camera)."""
        for a, b in zip(foreground, previous):
            a, b = np.asarray(a, bool), np.asarray(b, bool)
            limit = self.settings.still_pixels * a.size / (384 * 288)
            if np.count_nonzero(a != b) >= limit:
                return False
        return True

    # -- prediction -------------------------------------------------------------------------
    def _joints(self, full: torch.Tensor) -> np.ndarray:
        with torch.no_grad():
            return self.model(full.double()[None]).translations[0].numpy()

    def predict(self, current: torch.Tensor) -> tuple[torch.Tensor, np.ndarray]:
        """``(P, 87)`` predicted full poses for the frame after the estimate ``current (87,)``
        and ``(P,)`` the vertices they came from (empty if nothing matches)."""
        q = self._history.snippet()
        empty = (torch.empty(0, 87, dtype=torch.float64), np.empty(0, np.int64))
        if q is None or len(self.graph) == 0:
            return empty
        idx, _ = self._matches(q)
        if len(idx) == 0:
            return empty
        match, src = [], []
        for v in idx[:self.settings.max_matches]:
            for w in [int(v)] + self.graph.successors(int(v), self.settings.depth):
                match.append(int(v))
                src.append(w)
        return self.align(current, np.array(match), np.array(src)), np.array(src, np.int64)

    def _matches(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(index, dist)`` of the vertices within the match radius of snippet ``q``, nearest
        first; the motion-feature index follows the graph as it grows."""
        if self.settings.match_features == "snippet":
            return self.graph.index.radius(q, self._radius)
        s, n = self.graph.settings.s, len(self.graph)
        if self._motion_index is None:
            self._motion_index = SnippetIndex((s + 1) * q.size // s)
        have = len(self._motion_index)
        if have < n:
            self._motion_index.add(motion_features(self.graph.index.data[have:n], s, MATCH_POSTURE_WEIGHT),
                                   rebuild=n - have == 1)
            if n - have > 1:
                self._motion_index.rebuild()
        return self._motion_index.radius(motion_features(q[None], s, MATCH_POSTURE_WEIGHT)[0], self._radius)

    def align(self, current: torch.Tensor, match: np.ndarray, target: np.ndarray) -> torch.Tensor:
        """Eq 6.11: ``(P, 87)`` the poses of the vertices ``target (P,)`` moved by the pelvis
        transforms that take the poses of the vertices ``match (P,)`` onto ``current (87,)``.
        World pelvis rotations are ``B E(angles)`` (B the rest orientation), so the angles
        compose as ``E' = E_c E_i^T E_p``.  With ``joint_motion`` the joint angles are
        ``current + (target - match)``."""
        i = torch.from_numpy(self.graph.poses[np.asarray(match)])
        p = torch.from_numpy(self.graph.poses[np.asarray(target)])
        c = current.double()
        Ec = euler_to_matrix(c[3:6])
        Ei, Ep = euler_to_matrix(i[:, 3:6]), euler_to_matrix(p[:, 3:6])
        B = self._base
        rel = Ec @ Ei.transpose(-1, -2)                                  # (P, 3, 3)
        out = c + (p - i) if self.settings.joint_motion else p.clone()
        out[:, 3:6] = matrix_to_euler(rel @ Ep)
        out[:, :3] = c[:3] + ((B @ rel @ B.T) @ (p[:, :3] - i[:, :3])[..., None])[..., 0]
        return out

    # -- learning ---------------------------------------------------------------------------
    def observe(self, frame: int, estimate: torch.Tensor, mode: str, winner: int | None = None,
                joints: np.ndarray | None = None) -> None:
        """Record the frame's estimate ``(87,)`` and how it was tracked (one of :data:`MODES`);
        ``winner``: the vertex whose prediction won an informed frame; ``joints``: ``(J, 3)``
        the estimate's part origins where the caller has them (the tracker's float32 forward
        kinematics, within 1e-6 m of the model's), else they are computed."""
        if mode not in MODES:
            raise InputError(f"unknown tracking mode {mode!r}")
        joints = self._joints(estimate) if joints is None else np.asarray(joints, np.float64)
        moved = self._history.push(joints)
        if mode == "informed":
            self._winner = winner
        elif mode == "uninformed" and self.learn and moved:
            link = ("vertex", self._winner) if self._previous_mode == "informed" and self._winner is not None \
                else ("previous", None)
            self._pending.append({"frame": frame, "snippet": self._history.snippet(), "joints": joints,
                                  "pose": estimate.double().numpy().copy(), "link": link})
        if mode != "still":
            self._previous_mode = mode
        self._commit(frame)

    def _commit(self, frame: int, everything: bool = False) -> None:
        while self._pending and (everything or frame - self._pending[0]["frame"] >= self.settings.delay * self.fps):
            p = self._pending.pop(0)
            pred = p["link"][1] if p["link"][0] == "vertex" else self._last_vertex
            self._add(p, pred)
            if self.log is not None:
                self.log.write(json.dumps({"at": frame, "pending": _plain(p), "predecessor": pred}) + "\n")
                self.log.flush()

    def _add(self, p: dict, predecessor: int | None) -> None:
        self._last_vertex = self.graph.add_vertex(p["snippet"], p["joints"], self.seq, p["frame"],
                                                  predecessor=predecessor, pose=p["pose"])

    def finish(self) -> None:
        """Insert the vertices still waiting for their delay (end of the sequence)."""
        self._commit(0, everything=True)

    # -- resuming ---------------------------------------------------------------------------
    def state(self) -> str:
        """The online state after the last observed frame, as a JSON string."""
        return json.dumps({"kept": [k.tolist() for k in self._history.kept],
                           "pending": [_plain(p) for p in self._pending], "last_vertex": self._last_vertex,
                           "previous_mode": self._previous_mode, "winner": self._winner})

    def restore(self, state: str, log_lines: list[str], last_frame: int) -> None:
        """Continue after ``last_frame``: replay the logged vertices added up to it onto the
        graph (the one the run started from), then take the saved ``state``."""
        for line in log_lines:
            e = json.loads(line)
            if e["at"] <= last_frame:
                self._add(_unplain(e["pending"]), e["predecessor"])
        st = json.loads(state)
        self._history.kept = [np.asarray(k, np.float64) for k in st["kept"]]
        self._pending = [_unplain(p) for p in st["pending"]]
        self._last_vertex, self._previous_mode, self._winner = st["last_vertex"], st["previous_mode"], st["winner"]


def _plain(p: dict) -> dict:
    """A pending vertex as JSON data (floats round-trip exactly through ``repr``)."""
    return {"frame": p["frame"], "snippet": np.asarray(p["snippet"], np.float64).tolist(),
            "joints": np.asarray(p["joints"]).tolist(), "pose": np.asarray(p["pose"]).tolist(),
            "link": list(p["link"])}


def _unplain(d: dict) -> dict:
    return {"frame": int(d["frame"]), "snippet": np.asarray(d["snippet"], np.float32),
            "joints": np.asarray(d["joints"], np.float64), "pose": np.asarray(d["pose"], np.float64),
            "link": tuple(d["link"])}
