"""Silhouette rendering of the outer body: image ellipses, torch reference, numba kernels."""
