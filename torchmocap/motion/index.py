"""Exact nearest-neighbour search over motion snippets under the distance of eq 6.5.

Eq 6.5 (the mean of per-joint Euclidean distances) is a metric, but not one of the Minkowski
family, so no KD-tree knows it, and a scikit-learn ball tree that calls it as a Python metric
takes ~45 ms per query at 10^5 snippets.  The index is therefore a pivot table (LAESA): the
exact distances of every snippet to P pivot snippets, ``phi(x) = (d(x, p_1), ..., d(x, p_P))``,
held in a scikit-learn :class:`~sklearn.neighbors.KDTree` with the Chebyshev metric.  By the
triangle inequality ``max_k |d(q, p_k) - d(x, p_k)| <= d(q, x)``, so the Chebyshev distance in
pivot space is a lower bound of eq 6.5 and

- a radius query takes the tree's candidates within r and keeps those whose exact distance
  is <= r;
- a k-nearest query takes the k candidates with the smallest bounds, lets d_k be the k-th
  smallest of their exact distances, and then checks every candidate whose bound is <= d_k.

Both are exact (the tests compare them with brute force).  Snippets added since the last
rebuild sit in a buffer searched by brute force; the pivots (farthest-first from a sample)
and the tree are rebuilt when the buffer outgrows ``rebuild_fraction`` of the tree.
"""
from __future__ import annotations

import numba as nb
import numpy as np
from sklearn.neighbors import KDTree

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


#: slack (metres) on the pivot bounds against rounding in the triangle inequality
_SLACK = 1e-9


def _farthest_first(X: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of k well-spread rows of X (greedy farthest-first from a random start)."""
    chosen = [int(rng.integers(len(X)))]
    d = brute_force_distances(X[chosen], X)[0]
    for _ in range(1, min(k, len(X))):
        chosen.append(int(np.argmax(d)))
        d = np.minimum(d, brute_force_distances(X[chosen[-1:]], X)[0])
    return np.array(chosen)


class SnippetIndex:
    """Exact k-nearest and radius queries (eq 6.5) over a growing set of snippets (rows of
    ``(n, d)``).

    Args:
        dim: snippet length d (``s * 28 * 3``).
        pivots: number of pivot snippets P.
        leaf_size: leaf size of the KD-tree over the pivot distances.
        rebuild_fraction: the brute-force buffer of new snippets is merged into a rebuilt index
            once it holds more than this fraction of the tree (and more than ``min_buffer``).
    """

    def __init__(self, dim: int, *, pivots: int = 40, leaf_size: int = 40, rebuild_fraction: float = 0.05,
                 min_buffer: int = 256):
        if dim < 3 or dim % 3:
            raise InputError(f"snippet length must be a positive multiple of 3, got {dim}")
        self.dim = int(dim)
        self.n_pivots = int(pivots)
        self.leaf_size = int(leaf_size)
        self.rebuild_fraction = float(rebuild_fraction)
        self.min_buffer = int(min_buffer)
        self._buf = np.empty((0, dim))           # every snippet, float64
        self._n = 0                               # rows of _buf in use (capacity doubles)
        self._pivots = np.empty((0, dim))
        self._tree: KDTree | None = None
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
        """Choose pivots and put every snippet into the tree (empties the brute-force buffer)."""
        if self._n:
            rng = np.random.default_rng(self._n)
            sample = rng.choice(self._n, min(self._n, 4096), replace=False)
            self._pivots = self._data[sample[_farthest_first(self._data[sample], self.n_pivots, rng)]].copy()
            phi = brute_force_distances(self._data, self._pivots)          # (n, P)
            self._tree = KDTree(phi, leaf_size=self.leaf_size, metric="chebyshev")
        self._n_tree = self._n

    def _check(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=np.float64)
        q = q.reshape(1, -1) if q.ndim == 1 else q
        if q.shape[1] != self.dim:
            raise InputError(f"query snippets have length {q.shape[1]}, the index holds {self.dim}")
        return q

    def _exact(self, q: np.ndarray, idx: np.ndarray) -> np.ndarray:
        return brute_force_distances(q[None], self._buf[idx])[0] if len(idx) else np.empty(0)

    def _tree_knn(self, q: np.ndarray, phi: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Exact k nearest of one query among the tree's snippets."""
        _, first = self._tree.query(phi[None], k=min(k, self._n_tree))
        d_first = self._exact(q, first[0])
        d_k = np.sort(d_first)[min(k, len(d_first)) - 1]
        cand = self._tree.query_radius(phi[None], r=d_k + _SLACK)[0]
        d = self._exact(q, cand)
        order = np.argsort(d, kind="stable")[:k]
        return d[order], cand[order].astype(np.int64)

    def kneighbors(self, q: np.ndarray, k: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """``(dist (m, k'), index (m, k'))`` of the k' = min(k, n) nearest snippets of every
        query row ``q (m, d)``, nearest first (eq 6.5, metres)."""
        q = self._check(q)
        if self._n == 0:
            raise InputError("the snippet index is empty")
        k = min(int(k), self._n)
        phis = brute_force_distances(q, self._pivots) if self._n_tree else None
        buf_d = brute_force_distances(q, self._data[self._n_tree:]) if self._n > self._n_tree else None
        out_d, out_i = np.empty((len(q), k)), np.empty((len(q), k), np.int64)
        for j in range(len(q)):
            ds, ids = [np.empty(0)], [np.empty(0, np.int64)]
            if self._n_tree:
                d, i = self._tree_knn(q[j], phis[j], k)
                ds.append(d)
                ids.append(i)
            if buf_d is not None:
                ds.append(buf_d[j])
                ids.append(np.arange(self._n_tree, self._n))
            d, i = np.concatenate(ds), np.concatenate(ids)
            order = np.argsort(d, kind="stable")[:k]
            out_d[j], out_i[j] = d[order], i[order]
        return out_d, out_i

    def radius(self, q: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
        """``(index (n_r,), dist (n_r,))`` of every snippet within ``r`` (inclusive) of the
        single query ``q (d,)``, nearest first."""
        q = self._check(q)
        if len(q) != 1:
            raise InputError("radius() takes one query snippet")
        idx, dist = [np.empty(0, np.int64)], [np.empty(0)]
        if self._n_tree:
            phi = brute_force_distances(q, self._pivots)
            cand = self._tree.query_radius(phi, r=r + _SLACK)[0].astype(np.int64)
            d = self._exact(q[0], cand)
            m = d <= r
            idx.append(cand[m])
            dist.append(d[m])
        if self._n > self._n_tree:
            d = brute_force_distances(q, self._data[self._n_tree:])[0]
            m = d <= r
            idx.append(np.nonzero(m)[0] + self._n_tree)
            dist.append(d[m])
        idx, dist = np.concatenate(idx), np.concatenate(dist)
        order = np.argsort(dist, kind="stable")
        return idx[order], dist[order]
