"""Spatio-temporal neighbourhood graphs (thesis 6.1.1, eqs 6.6-6.10).

A :class:`MotionGraph` holds one vertex per kept pose of its training sequences (poses that
moved at least 2 cm since the last kept one), each with its motion snippet, joint positions,
labels, sequence id and frame.  Edges:

- adjacent temporal neighbours (ATN): each vertex -> its successor in its sequence;
- common temporal neighbours (CTN): ``v_k`` is a CTN of ``v_i`` when their snippets are within
  ``eps_sn`` (6.8), they are not temporal neighbours, i.e. not of the same sequence within
  ``eps_tn`` frames (6.9), and ``v_k`` is the closest to ``v_i`` of its own temporal
  neighbourhood (6.10); CTNs are joined by edges in both directions.

The graph is a :class:`networkx.DiGraph` (``graph.g``; vertex attributes ``seq``, ``frame``,
``labels``) kept in step with a :class:`~.index.SnippetIndex` (vertex id = index row).
Vertices can be inserted one at a time (:meth:`MotionGraph.add_vertex`), as the tracker does
when it learns online.  :meth:`save` / :func:`load_graph` write one ``.npz`` file.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import networkx as nx
import numpy as np

from ..errors import FormatError, InputError
from .index import SnippetIndex
from .snippets import FRAMES, N_JOINTS, JointTrack, track_snippets

FORMAT = "torchmocap-motion-graph-1"


@dataclass(frozen=True)
class GraphSettings:
    """s: poses per snippet (7); min_move: metres a pose must move to be kept (0.02);
    eps_sn: spatial neighbourhood threshold of eq 6.6 in metres (0.05); eps_tn: temporal
    neighbourhood in frames, eq 6.7 (25); frame: the snippet frame (the thesis's ``"pelvis"``,
    best for informed prediction, or ``"heading"``, best for recognising tracked motion; see
    :mod:`.snippets`)."""

    s: int = 7
    min_move: float = 0.02
    eps_sn: float = 0.05
    eps_tn: int = 25
    frame: str = "pelvis"

    def __post_init__(self):
        if self.s < 1 or self.min_move < 0 or self.eps_sn <= 0 or self.eps_tn < 0 or self.frame not in FRAMES:
            raise InputError(f"invalid graph settings {self}")

    @property
    def dim(self) -> int:
        return self.s * N_JOINTS * 3


class MotionGraph:
    """A spatio-temporal neighbourhood graph with an exact snippet index."""

    def __init__(self, settings: GraphSettings | None = None):
        self.settings = settings or GraphSettings()
        self.g = nx.DiGraph()
        self.index = SnippetIndex(self.settings.dim)
        self._pos = np.empty((0, N_JOINTS, 3), np.float32)         # capacity-doubling buffers
        self._poses = np.empty((0, 87))                             # full poses (NaN: unknown)
        self.sequences: list[str] = []                               # sequence names by id
        self.sequence_fps: list[float] = []                          # their frame rates
        self._last: dict[int, int] = {}                              # sequence id -> its newest vertex

    def __len__(self) -> int:
        return self.g.number_of_nodes()

    @property
    def positions(self) -> np.ndarray:
        """``(V, 28, 3)`` float32 world joint positions of every vertex's pose."""
        return self._pos[:len(self.index)]

    @property
    def poses(self) -> np.ndarray:
        """``(V, 87)`` full poses of the vertices (rows of NaN where the source had none)."""
        return self._poses[:len(self.index)]

    def _store(self, positions: np.ndarray, poses: np.ndarray | None) -> None:
        """Keep joints and poses of the vertices just added to the index (the last m)."""
        n, m = len(self.index), len(positions)
        if n > len(self._pos):
            cap = max(n, 2 * len(self._pos), 64)
            pos, full = np.empty((cap, N_JOINTS, 3), np.float32), np.empty((cap, 87))
            pos[:n - m], full[:n - m] = self._pos[:n - m], self._poses[:n - m]
            self._pos, self._poses = pos, full
        self._pos[n - m:n] = positions
        self._poses[n - m:n] = np.nan if poses is None else poses

    # -- construction -----------------------------------------------------------------------
    def new_sequence(self, name: str, fps: float = 25.0) -> int:
        """Register a sequence; returns its id."""
        self.sequences.append(str(name))
        self.sequence_fps.append(float(fps))
        return len(self.sequences) - 1

    def add_vertex(self, snippet: np.ndarray, positions: np.ndarray, seq: int, frame: int,
                   labels: dict[str, str] | None = None, predecessor: int | None = -1,
                   pose: np.ndarray | None = None) -> int:
        """Insert one vertex and its edges; returns its id.

        predecessor: the vertex the new one follows (ATN edge); ``-1`` = the newest vertex of
        ``seq``; ``None`` = none (e.g. the first vertex after a gap).  pose: its ``(87,)`` full
        pose (needed for predictions)."""
        v = self._insert(np.asarray(snippet)[None], np.asarray(positions)[None], seq, [frame], [labels],
                         predecessor, None if pose is None else np.asarray(pose)[None])[0]
        self._link_ctns([v])
        return v

    def _insert(self, snippets, positions, seq, frames, labels, predecessor, poses) -> list[int]:
        """Vertices and their ATN chain, without CTN edges."""
        if not 0 <= seq < len(self.sequences):
            raise InputError(f"unknown sequence id {seq}; call new_sequence() first")
        ids = [int(v) for v in self.index.add(snippets, rebuild=len(snippets) == 1)]
        self._store(np.asarray(positions, np.float32), poses)
        prev = self._last.get(seq) if predecessor == -1 else predecessor
        for v, f, lab in zip(ids, frames, labels):
            self.g.add_node(v, seq=int(seq), frame=int(f), labels=dict(lab or {}))
            if prev is not None:
                self.g.add_edge(prev, v, kind="atn")
            prev = v
        self._last[seq] = ids[-1]
        return ids

    def _link_ctns(self, vertices) -> None:
        for v in vertices:
            for k in self.common_temporal_neighbours(v):
                self.g.add_edge(v, k, kind="ctn")
                self.g.add_edge(k, v, kind="ctn")

    def add_track(self, track: JointTrack, labels: dict[str, np.ndarray] | None = None,
                  name: str | None = None) -> list[int]:
        """Add a whole sequence (its kept frames) in one batch; ``labels``: per stream, ``(T,)``
        per-frame labels of the track.  The CTNs of the new vertices are searched among all
        vertices, the new ones included.  Returns the new vertex ids."""
        st = self.settings
        if labels is not None:
            for stream, lab in labels.items():
                if len(lab) != len(track):
                    raise InputError(f"{track.name}: {len(lab)} labels in stream {stream!r} for "
                                     f"{len(track)} frames")
        kept, snips, _ = track_snippets(track, st.s, st.min_move, frame=st.frame)
        seq = self.new_sequence(name or track.name, track.fps)
        labs = [{s: str(v[f]) for s, v in labels.items()} if labels else None for f in kept]
        ids = self._insert(snips, np.asarray(track.positions)[kept], seq, kept.tolist(), labs, None,
                           None if track.poses is None else np.asarray(track.poses)[kept])
        self.index.rebuild()
        self._link_ctns(ids)
        return ids

    def common_temporal_neighbours(self, v: int) -> list[int]:
        """CTNs of vertex ``v`` (eqs 6.8-6.10) among the vertices already in the graph."""
        st = self.settings
        idx, dist = self.index.radius(self.index.data[v], st.eps_sn)
        node = self.g.nodes
        seq_v, frame_v = node[v]["seq"], node[v]["frame"]
        near = [(int(k), float(d)) for k, d in zip(idx, dist) if k != v]
        out = []
        for k, d in near:
            sk, fk = node[k]["seq"], node[k]["frame"]
            if sk == seq_v and abs(fk - frame_v) <= st.eps_tn:
                continue                                  # (6.9): a temporal neighbour of v
            # (6.10): no vertex of k's temporal neighbourhood is closer to v.  Vertices outside
            # the radius are farther than eps_sn >= d, so only those inside need checking.
            if all(d <= d2 for k2, d2 in near
                   if k2 != k and node[k2]["seq"] == sk and abs(node[k2]["frame"] - fk) <= st.eps_tn):
                out.append(k)
        return out

    # -- queries ----------------------------------------------------------------------------
    def labels_of(self, vertices, stream: str) -> list[str | None]:
        return [self.g.nodes[int(v)]["labels"].get(stream) for v in vertices]

    def successors(self, v: int, depth: int = 3) -> list[int]:
        """Vertices reachable from ``v`` along ATN edges within ``depth`` steps (nearest first)."""
        out, cur = [], [v]
        for _ in range(depth):
            nxt = [w for u in cur for w, e in self.g.succ[u].items() if e["kind"] == "atn"]
            out.extend(nxt)
            cur = nxt
        return out

    # -- persistence ------------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """Write the graph to one ``.npz`` file (snippets, joints, vertex table, edges, settings)."""
        path = Path(path)
        nodes = sorted(self.g.nodes)
        meta = {"format": FORMAT, "settings": self.settings.__dict__, "sequences": self.sequences,
                "sequence_fps": self.sequence_fps,
                "labels": [self.g.nodes[v]["labels"] for v in nodes],
                "last": {str(k): v for k, v in self._last.items()}}
        edges = [(u, w, 0 if e["kind"] == "atn" else 1) for u, w, e in self.g.edges(data=True)]
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez_compressed(tmp, snippets=self.index.data.astype(np.float32), positions=self.positions,
                            poses=self.poses,
                            seq=np.array([self.g.nodes[v]["seq"] for v in nodes], np.int64),
                            frame=np.array([self.g.nodes[v]["frame"] for v in nodes], np.int64),
                            edges=np.array(edges, np.int64).reshape(-1, 3), meta=np.array(json.dumps(meta)))
        tmp.replace(path)


def load_graph(path: str | Path) -> MotionGraph:
    """Read a graph written by :meth:`MotionGraph.save`; raises :class:`FormatError` naming the
    file if it is not one or is inconsistent."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"motion graph {path} not found")
    try:
        d = np.load(path, allow_pickle=False)
        meta = json.loads(str(d["meta"]))
        snippets, positions, poses, seq, frame, edges = (d[k] for k in ("snippets", "positions", "poses", "seq",
                                                                      "frame", "edges"))
    except (OSError, ValueError, KeyError, json.JSONDecodeError) as e:
        raise FormatError(path, f"not a torchmocap motion graph ({type(e).__name__}: {e})") from None
    if meta.get("format") != FORMAT:
        raise FormatError(path, f"format {meta.get('format')!r}, expected {FORMAT!r}")
    try:
        settings = GraphSettings(**meta["settings"])   # files without "frame" predate it: pelvis
    except TypeError as e:
        raise FormatError(path, f"bad settings: {e}") from None
    V = len(seq)
    if (snippets.shape != (V, settings.dim) or positions.shape != (V, N_JOINTS, 3) or len(frame) != V
            or poses.shape != (V, 87)
            or len(meta["labels"]) != V or (len(edges) and (edges[:, :2].min() < 0 or edges[:, :2].max() >= V))
            or (V and (seq.min() < 0 or seq.max() >= len(meta["sequences"])))):
        raise FormatError(path, "arrays of the graph disagree in size or refer to missing vertices")
    if not np.isfinite(snippets).all():
        raise FormatError(path, "non-finite snippet values")
    g = MotionGraph(settings)
    g.sequences = list(meta["sequences"])
    g.sequence_fps = [float(f) for f in meta.get("sequence_fps", [25.0] * len(g.sequences))]
    g.index.add(snippets, rebuild=False)
    g.index.rebuild()
    g._store(positions.astype(np.float32), poses)
    for v in range(V):
        g.g.add_node(v, seq=int(seq[v]), frame=int(frame[v]), labels=dict(meta["labels"][v]))
    for u, w, kind in edges:
        g.g.add_edge(int(u), int(w), kind="atn" if kind == 0 else "ctn")
    g._last = {int(k): int(v) for k, v in meta["last"].items()}
    return g
