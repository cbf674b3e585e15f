"""Outer body shape: ellipsoids attached to body parts, and a triangle mesh made from them.

Ellipsoids are the outer primitives because their image is exact and cheap to rasterise
(NOTES §4: an ellipsoid projects to an ellipse).  Sizes are linear in the inner lengths
(``configs/body/outer_shape.yaml``) times an optional ``scale`` of the girths.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..config import config_dir, load_yaml
from ..errors import FormatError, check_shape
from .kinematics import Kinematics
from .tables import BodyTables, parse_linear_expression


@dataclass(frozen=True)
class Ellipsoids:
    """E ellipsoids in part coordinates.

    parts: ``(E,)`` body-part index; centres: ``(E, 3)`` (m); radii: ``(E, 3)`` semi-axes along
    the part's t, n, b axes (m); names: E names.
    """

    names: tuple[str, ...]
    parts: torch.Tensor
    centres: torch.Tensor
    radii: torch.Tensor

    def subset(self, part_indices) -> "Ellipsoids":
        """The ellipsoids attached to the given body parts (partial renders)."""
        keep = torch.isin(self.parts, torch.as_tensor(list(part_indices), dtype=torch.long))
        return Ellipsoids(tuple(n for n, k in zip(self.names, keep.tolist()) if k),
                          self.parts[keep], self.centres[keep], self.radii[keep])


class OuterShape:
    """Parsed outer-shape config: ellipsoid centres/radii as linear functions of the lengths."""

    def __init__(self, tables: BodyTables, path: str | Path | None = None):
        path = Path(path) if path else config_dir() / "body" / "outer_shape.yaml"
        data = load_yaml(path)
        names, parts, cc, rc = [], [], [], []
        try:
            entries = data["ellipsoids"]
        except (KeyError, TypeError):
            raise FormatError(path, "missing 'ellipsoids' list") from None
        for i, e in enumerate(entries):
            sides = ("L", "R") if "{S}" in e["part"] else ("",)
            for s in sides:
                field = f"ellipsoids[{i}]"
                part = e["part"].replace("{S}", s)
                try:
                    parts.append(tables.part_index(part))
                except KeyError as err:
                    raise FormatError(path, str(err), field=field) from None
                names.append(e["name"].replace("{S}", s))
                for key, dst in (("centre", cc), ("radii", rc)):
                    if len(e[key]) != 3:
                        raise FormatError(path, f"{key} needs 3 expressions", field=field)
                    dst.append([parse_linear_expression(x, path=path, field=field) for x in e[key]])
        self.tables = tables
        self.names = tuple(names)
        self.parts = torch.tensor(parts, dtype=torch.long)
        self._centre = torch.as_tensor(np.array(cc))   # (E, 3, 44), mm coefficients
        self._radii = torch.as_tensor(np.array(rc))

    def primitives(self, lengths: torch.Tensor, scale: float = 1.0) -> Ellipsoids:
        """Ellipsoids for ``(43,)`` lengths (m); ``scale`` multiplies every semi-axis."""
        check_shape("lengths", lengths, (43,))
        L = torch.cat([lengths.double() * 1000.0, torch.ones(1, dtype=torch.float64)])
        centres = self._centre @ L / 1000.0
        radii = self._radii @ L / 1000.0 * scale
        if bool((radii <= 0).any()):
            raise FormatError(None, "outer shape gives a non-positive semi-axis for these lengths")
        return Ellipsoids(self.names, self.parts, centres, radii)


def world_ellipsoids(kin: Kinematics, ell: Ellipsoids) -> tuple[torch.Tensor, torch.Tensor]:
    """Posed ellipsoids: centres ``(N, E, 3)`` and axes ``(N, E, 3, 3)`` whose columns are the
    semi-axis vectors in world coordinates (``x = c + A u`` for ``|u| <= 1``)."""
    R = kin.rotations[:, ell.parts]
    c = ell.centres.to(R)
    centres = kin.translations[:, ell.parts] + (R @ c[..., None])[..., 0]
    axes = R * ell.radii.to(R)[None, :, None, :]
    return centres, axes


def body_mesh(kin: Kinematics, ell: Ellipsoids, index: int = 0, subdivisions: int = 2):
    """A ``trimesh.Trimesh`` of pose ``index``: the union of the ellipsoid surfaces.

    ``mesh.metadata['face_parts']`` holds the body-part index of every face and
    ``mesh.metadata['face_ellipsoid']`` the ellipsoid index (for per-triangle models).
    """
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    centres, axes = world_ellipsoids(kin, ell)
    c = centres[index].detach().double().cpu().numpy()
    A = axes[index].detach().double().cpu().numpy()
    unit = sphere.vertices
    verts = np.concatenate([c[e] + unit @ A[e].T for e in range(len(c))])
    nv = len(unit)
    faces = np.concatenate([sphere.faces + e * nv for e in range(len(c))])
    mesh = trimesh.Trimesh(verts, faces, process=False)
    mesh.metadata["face_ellipsoid"] = np.repeat(np.arange(len(c)), len(sphere.faces))
    mesh.metadata["face_parts"] = ell.parts.numpy()[mesh.metadata["face_ellipsoid"]]
    return mesh
