"""Exact nearest-neighbour search over motion snippets under the distance of eq 6.5.

Eq 6.5 (the mean of per-joint Euclidean distances) is a metric, but not one of the Minkowski
family, so no coordinate transform turns it into a metric a KD-tree knows.  The index is a
scikit-learn :class:`~sklearn.neighbors.BallTree` built with eq 6.5 itself (a compiled numba
function; a ball tree only needs the triangle inequality, so its answers are exact), plus a
buffer of recently added snippets searched by brute force, so that a growing graph can add
vertices one at a time; the tree is rebuilt over everything when the buffer outgrows
``rebuild_fraction`` of the tree.  Every query merges both parts: results are exactly those of a
brute-force search (the tests check this).
"""
from __future__ import annotations

import numba as nb
import numpy as np
from sklearn.neighbors import BallTree

from ..errors import InputError


@nb.njit(cache=True, fastmath=False)
def snippet_metric(a, b):  # pragma: no cover - compiled
    """Eq 6.5 for two flat ``(s * 28 * 3,)`` snippets: mean over joints of ``||a_j - b_j||``."""
    n = a.shape[0] // 3
    s = 0.0
    for j in range(n):
        x = a[3 * j] - b[3 * j]
        y = a[3 * j + 1] - b[3 * j + 1]
        z = a[3 * j + 2] - b[3 * j + 2]
        s += np.sqrt(x * x + y * y + z * z)
    return s / n


@nb.njit(cache=True, parallel=True)
def _distances(q, X, out):  # pragma: no cover - compiled
    """``out[i, k]`` = eq 6.5 between ``q[i]`` and ``X[k]`` (brute force)."""
    for k in nb.prange(X.shape[0]):
        for i in range(q.shape[0]):
            out[i, k] = snippet_metric(q[i], X[k])


def brute_force_distances(q: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``(m, n)`` eq 6.5 distances of queries ``q (m, d)`` to snippets ``X (n, d)``."""
    q = np.ascontiguousarray(q, dtype=np.float64)
    X = np.ascontiguousarray(X, dtype=np.float64)
    out = np.empty((len(q), len(X)))
    if len(X) and len(q):
        _distances(q, X, out)
    return out


class SnippetIndex:
    """Exact k-nearest and radius queries over a growing set of snippets (rows of ``(n, d)``).

    Args:
        dim: snippet length d (``s * 28 * 3``).
        leaf_size: leaf size of the ball tree.
        rebuild_fraction: the brute-force buffer of new snippets is merged into a rebuilt tree
            once it holds more than this fraction of the tree (and more than ``min_buffer``).
    """

    def __init__(self, dim: int, *, leaf_size: int = 40, rebuild_fraction: float = 0.05,
                 min_buffer: int = 256):
        if dim < 3 or dim % 3:
            raise InputError(f"snippet length must be a positive multiple of 3, got {dim}")
        self.dim = int(dim)
        self.leaf_size = int(leaf_size)
        self.rebuild_fraction = float(rebuild_fraction)
        self.min_buffer = int(min_buffer)
        self._buf = np.empty((0, dim))           # every snippet, float64 (what the tree holds)
        self._n = 0                               # rows of _buf in use (capacity doubles)
        self._tree: BallTree | None = None
        self._n_tree = 0                          # rows inside the tree (the rest: brute force)

    def __len__(self) -> int:
        return self._n

    @property
    def _data(self) -> np.ndarray:
        return self._buf[:self._n]

    @property
    def data(self) -> np.ndarray:
        """``(n, d)`` float64 all snippets, in insertion order (row = vertex index); read only."""
        v = self._data.view()
        v.flags.writeable = False
        return v

    def add(self, X: np.ndarray, rebuild: bool = True) -> np.ndarray:
        """Append snippets ``X (m, d)``; returns their indices.  ``rebuild=False`` leaves them
        in the brute-force buffer (call :meth:`rebuild` after a batch)."""
        X = np.asarray(X, dtype=np.float64).reshape(-1, self.dim)
        if not np.isfinite(X).all():
            raise InputError("snippets must be finite")
        first, need = self._n, self._n + len(X)
        if need > len(self._buf):
            buf = np.empty((max(need, 2 * len(self._buf), 64), self.dim))
            buf[:first] = self._buf[:first]
            self._buf = buf
        self._buf[first:need] = X
        self._n = need
        if rebuild and need - self._n_tree > max(self.min_buffer, self.rebuild_fraction * self._n_tree):
            self.rebuild()
        return np.arange(first, need)

    def rebuild(self) -> None:
        """Put every snippet into the ball tree (empties the brute-force buffer)."""
        if self._n:
            self._tree = BallTree(self._data, leaf_size=self.leaf_size, metric=snippet_metric)
        self._n_tree = self._n

    def _check(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=np.float64)
        q = q.reshape(1, -1) if q.ndim == 1 else q
        if q.shape[1] != self.dim:
            raise InputError(f"query snippets have length {q.shape[1]}, the index holds {self.dim}")
        return q

    def kneighbors(self, q: np.ndarray, k: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """``(dist (m, k'), index (m, k'))`` of the k' = min(k, n) nearest snippets of every
        query row ``q (m, d)``, nearest first (eq 6.5, metres)."""
        q = self._check(q)
        if len(self._data) == 0:
            raise InputError("the snippet index is empty")
        k = min(int(k), len(self._data))
        parts_d, parts_i = [], []
        if self._tree is not None and self._n_tree:
            d, i = self._tree.query(q, k=min(k, self._n_tree))
            parts_d.append(d)
            parts_i.append(i)
        if len(self._data) > self._n_tree:
            d = brute_force_distances(q, self._data[self._n_tree:])
            parts_d.append(d)
            parts_i.append(np.broadcast_to(np.arange(self._n_tree, len(self._data)), d.shape))
        d = np.concatenate(parts_d, 1)
        i = np.concatenate(parts_i, 1)
        order = np.argsort(d, axis=1, kind="stable")[:, :k]
        return np.take_along_axis(d, order, 1), np.take_along_axis(i, order, 1)

    def radius(self, q: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
        """``(index (n_r,), dist (n_r,))`` of every snippet within ``r`` (inclusive) of the
        single query ``q (d,)``, nearest first."""
        q = self._check(q)
        if len(q) != 1:
            raise InputError("radius() takes one query snippet")
        idx, dist = [np.empty(0, np.int64)], [np.empty(0)]
        if self._tree is not None and self._n_tree:
            i, d = self._tree.query_radius(q, r=r, return_distance=True)
            idx.append(i[0].astype(np.int64))
            dist.append(d[0])
        if len(self._data) > self._n_tree:
            d = brute_force_distances(q, self._data[self._n_tree:])[0]
            m = d <= r
            idx.append(np.nonzero(m)[0] + self._n_tree)
            dist.append(d[m])
        idx, dist = np.concatenate(idx), np.concatenate(dist)
        order = np.argsort(dist, kind="stable")
        return idx[order], dist[order]
