"""The human appearance model (thesis 5.1.2): one HLS colour distribution per surface triangle
of the body mesh, and the human appearance mask I_H it gives (thesis 5.2.1).

Colours are associated with triangles by a triangle-index z-buffer render of the body in a
known (first frame) or estimated pose (:func:`torchmocap.render.zbuffer.render_triangles`), so
only visible triangles take colours, and only those whose normal faces the camera
(``facing``, the cosine between the normal and the direction to the camera).  Each triangle
keeps the sums of its samples: hue as a circular quantity, luminance and saturation with their
squares.  Its distribution D_HLS is the bin interval ``mean +- spread * std`` per channel (at
least ``min_width`` bins each side).  A triangle shows one colour, so a luminance spread wider
than ``max_width[1]`` means samples of several -- of an object in front of the body, or of the
background at a rim -- and the triangle is left out, rather than claiming the colours between
them; hue and saturation spreads are capped at ``max_width`` (they are wide for dark and grey
colours, where the test colours' own dilation covers them anyway).  Triangles with fewer than
``min_samples`` samples are left out too, and so are triangles whose mean luminance or
saturation is an outlier within their body part (more than ``part_tolerance`` robust standard
deviations, plus one bin, from the part's median): a triangle hidden behind an object in the
only camera that saw it learns the object's colour, and the rest of its part tells.  Once a triangle has ``gate_after`` samples, a new sample
is only added when it lies within ``gate`` standard deviations of the current mean in every
channel (the thesis's "only add new colors when they are reasonably close to the current
cluster mean").  When refining from an *estimated* pose (``refine=True``) only triangles that
already count take samples, all through the gate: an estimate that is a little off would
otherwise teach the model the background or an object next to the body, and the errors would
feed on themselves (measured: with new triangles admitted, 17 % of a door's and a table's
pixels looked human after 75 frames of a kitchen scene, against 2 % before refinement).

The mesh is :func:`torchmocap.body.outer.body_mesh` (an icosphere per ellipsoid); its triangle
numbering is the same in every pose, so a model learned in one pose applies to any other.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..body.kinematics import BodyModel
from ..body.outer import Ellipsoids, body_mesh
from ..cameras.camera import Camera
from ..errors import FormatError, InputError
from ..render.colour import SurfaceColours
from ..render.zbuffer import render_triangles
from .colour import BINS, all_colour_bits, hls_bins, interval_bits, lookup, similar_lut

_TWO_PI = 2 * np.pi


@dataclass(frozen=True)
class AppearanceSettings:
    """spread: half-width of a distribution in standard deviations (2.5); min_width: least
    half-width in bins (1); max_width: greatest half-width per channel (hue, luminance,
    saturation: 4, 3, 4 bins; wider luminance leaves the triangle out); min_samples: samples a triangle needs to count (3); part_tolerance: outlier test of a
    triangle within its part (2.5 robust standard deviations); facing: least cosine between a triangle's normal and the direction
    to the camera for it to learn (0.5); gate / gate_after: outlier test for new samples (3
    standard deviations, once a triangle has 20 samples); luminance: luminance dilation of the
    test colours in bins (0); subdivisions: icosphere level of the mesh (1: 80 triangles per ellipsoid)."""

    spread: float = 2.5
    min_width: int = 1
    max_width: tuple[int, int, int] = (4, 3, 4)
    min_samples: int = 3
    part_tolerance: float = 2.5
    facing: float = 0.5
    gate: float = 3.0
    gate_after: int = 20
    luminance: int = 0
    subdivisions: int = 1

    def __post_init__(self):
        if self.spread <= 0 or self.min_width < 0 or not -1 <= self.facing < 1 or self.gate <= 0:
            raise InputError(f"invalid appearance settings {self}")


class AppearanceModel:
    """Per-triangle colour distributions of one body.

    Args:
        model: the body (its kinematics pose the mesh); ellipsoids: its outer shape.
    """

    def __init__(self, model: BodyModel, ellipsoids: Ellipsoids,
                 settings: AppearanceSettings | None = None):
        self.model = model
        self.ellipsoids = ellipsoids
        self.settings = settings or AppearanceSettings()
        mesh = self._mesh(torch.zeros(model.full_dim, dtype=torch.float64))
        self.faces = np.asarray(mesh.faces, np.int64)
        self.face_parts = np.asarray(mesh.metadata["face_parts"])
        self.sums = np.zeros((len(self.faces), 7))   # n, sum cos h, sum sin h, sum l, l^2, s, s^2
        self.version = 0                             # counts changes of the samples
        self._lut: np.ndarray | None = None
        self._colour_table: np.ndarray | None = None

    def _changed(self) -> None:
        self.version += 1
        self._lut = None

    # -- learning ---------------------------------------------------------------------------
    def _mesh(self, pose: torch.Tensor):
        with torch.no_grad():
            kin = self.model(pose.double().reshape(1, -1))
        return body_mesh(kin, self.ellipsoids, 0, self.settings.subdivisions)

    def samples(self, pose: torch.Tensor, images: list[np.ndarray], cameras: list[Camera],
                foreground: list[np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The colour samples of a frame: ``(P,)`` triangle indices and ``(P, 3)`` HLS bins of
        the pixels of visible, camera-facing triangles (inside ``foreground`` if given)."""
        mesh = self._mesh(pose)
        verts, normals = np.asarray(mesh.vertices), np.asarray(mesh.face_normals)
        centroids = verts[self.faces].mean(1)
        tri, hls = [], []
        for c, (cam, img) in enumerate(zip(cameras, images)):
            w, h = cam.size
            img = np.asarray(img)
            if img.shape != (h, w, 3) or img.dtype != np.uint8:
                raise InputError(f"camera {cam.name}: the image must be uint8 RGB of {w}x{h}, got "
                                 f"{img.dtype} {img.shape}")
            to_cam = cam.centre[None] - centroids
            cos = (normals * to_cam).sum(1) / np.linalg.norm(to_cam, axis=1)
            index = render_triangles(verts, self.faces, cam).index
            keep = index >= 0
            keep[keep] = cos[index[keep]] >= self.settings.facing
            if foreground is not None:
                keep &= np.asarray(foreground[c], bool)
            tri.append(index[keep])
            hls.append(hls_bins(img[keep]))
        return np.concatenate(tri).astype(np.int64), np.concatenate(hls).reshape(-1, 3)

    def observe(self, pose: torch.Tensor, images: list[np.ndarray], cameras: list[Camera],
                foreground: list[np.ndarray] | None = None, refine: bool = False) -> int:
        """Add a frame's samples (pose ``(87,)``, one RGB image per camera; ``refine``: the pose
        is an estimate, see the module docstring); returns how many passed the outlier gate."""
        tri, hls = self.samples(pose, images, cameras, foreground)
        if len(tri):
            ok = self._accept(tri, hls, refine)
            tri, hls = tri[ok], hls[ok].astype(float)
            ang = (hls[:, 0] + 0.5) * _TWO_PI / BINS
            cols = np.c_[np.ones(len(tri)), np.cos(ang), np.sin(ang), hls[:, 1], hls[:, 1] ** 2,
                         hls[:, 2], hls[:, 2] ** 2]
            np.add.at(self.sums, tri, cols)
            self._changed()
            return int(ok.sum())
        return 0

    def _accept(self, tri: np.ndarray, hls: np.ndarray, refine: bool) -> np.ndarray:
        mean, std = self.statistics()
        m, s = mean[tri], np.maximum(std[tri], 1.0)
        d = hls.astype(float) - m
        d[:, 0] = (d[:, 0] + BINS / 2) % BINS - BINS / 2
        inside = (np.abs(d) <= self.settings.gate * s).all(1)
        if not refine:
            return (self.sums[tri, 0] < self.settings.gate_after) | inside
        return (self.distributions() != 0).all(1)[tri] & inside

    # -- distributions ----------------------------------------------------------------------
    def statistics(self) -> tuple[np.ndarray, np.ndarray]:
        """``(F, 3)`` means and ``(F, 3)`` standard deviations in bins (hue circular; NaN for
        triangles without samples)."""
        n = self.sums[:, 0]
        with np.errstate(invalid="ignore", divide="ignore"):
            c, s = self.sums[:, 1] / n, self.sums[:, 2] / n
            hue = (np.arctan2(s, c) % _TWO_PI) * BINS / _TWO_PI - 0.5
            r = np.clip(np.hypot(c, s), 1e-12, 1.0)
            hue_std = np.sqrt(-2 * np.log(r)) * BINS / _TWO_PI
            lm, sm = self.sums[:, 3] / n, self.sums[:, 5] / n
            lsd = np.sqrt(np.maximum(self.sums[:, 4] / n - lm ** 2, 0))
            ssd = np.sqrt(np.maximum(self.sums[:, 6] / n - sm ** 2, 0))
        return np.c_[hue, lm, sm], np.c_[hue_std, lsd, ssd]

    def distributions(self) -> np.ndarray:
        """``(F, 3)`` uint32 D_HLS masks (all zero for triangles without samples)."""
        mean, std = self.statistics()
        cap = np.asarray(self.settings.max_width, float)
        half = np.maximum(self.settings.spread * np.nan_to_num(std), self.settings.min_width)
        seen = (self.sums[:, 0] >= self.settings.min_samples) & (half[:, 1] <= cap[1])
        seen &= self._typical_of_part(mean, seen)
        half = np.minimum(half, cap)
        lo = np.floor(np.nan_to_num(mean) - half + 0.5).astype(np.int64)
        hi = np.floor(np.nan_to_num(mean) + half + 0.5).astype(np.int64)
        out = np.zeros((len(mean), 3), np.uint32)
        out[:, 0] = interval_bits(lo[:, 0], hi[:, 0], circular=True)
        out[:, 1] = interval_bits(lo[:, 1], hi[:, 1])
        out[:, 2] = interval_bits(lo[:, 2], hi[:, 2])
        out[~seen] = 0
        return out

    def _typical_of_part(self, mean: np.ndarray, seen: np.ndarray) -> np.ndarray:
        """``(F,)`` bool: the triangle's mean luminance and saturation are within
        ``part_tolerance`` robust standard deviations (+1 bin) of its part's medians."""
        ok = np.ones(len(mean), bool)
        for part in np.unique(self.face_parts):
            sel = np.nonzero(seen & (self.face_parts == part))[0]
            if len(sel) < 3:
                continue
            for ch in (1, 2):
                x = mean[sel, ch]
                med = np.median(x)
                scale = 1.4826 * np.median(np.abs(x - med)) + 1.0
                ok[sel[np.abs(x - med) > self.settings.part_tolerance * scale]] = False
        return ok

    @property
    def observed(self) -> int:
        """Triangles that count (enough samples of one colour)."""
        return int((self.distributions() != 0).all(1).sum())

    def lut(self) -> np.ndarray:
        """``(32768,)`` bool: colour voxels similar to any triangle's distribution."""
        if self._lut is None:
            self._lut = similar_lut(self.distributions(), self.settings.luminance)
        return self._lut

    def human_mask(self, image: np.ndarray) -> np.ndarray:
        """I_H: ``(H, W)`` bool, pixels of the RGB image whose colour resembles the body's."""
        lut = self.lut()
        if not lut.any():                  # no triangle counts (a counting one matches its own colour)
            raise InputError("the appearance model has no samples yet; observe a frame with a known pose first")
        return lookup(lut, np.asarray(image, np.uint8))

    def surface_colours(self, ellipsoids) -> SurfaceColours:
        """The distributions of the given ellipsoids' triangles as latitude-longitude tables, for
        the per-particle appearance error (:mod:`torchmocap.render.colour`)."""
        import trimesh
        sphere = trimesh.creation.icosphere(subdivisions=self.settings.subdivisions)
        per = len(sphere.faces)
        return SurfaceColours.from_model(self.distributions(), per, sphere.vertices[sphere.faces].mean(1), ellipsoids)

    def test_colours(self, image: np.ndarray) -> np.ndarray:
        """``(H, W, 3)`` uint32 dilated colour masks C_I of an RGB image (by table look-up)."""
        if self._colour_table is None:
            self._colour_table = all_colour_bits(self.settings.luminance)
        return lookup(self._colour_table, np.asarray(image, np.uint8))

    # -- files ------------------------------------------------------------------------------
    def save(self, path: str | Path, frame: int = -1) -> Path:
        """Write the samples atomically, with the frame they were last learned from."""
        path = Path(path)
        tmp = path.with_name(path.stem + ".tmp.npz")
        np.savez(tmp, format="torchmocap-appearance", sums=self.sums, frame=int(frame),
                 subdivisions=self.settings.subdivisions)
        tmp.replace(path)
        return path

    def load(self, path: str | Path) -> int:
        """Read the samples saved by :meth:`save` into this model (same body and mesh);
        returns the frame they were last learned from."""
        path = Path(path)
        try:
            z = np.load(path)
            fmt, sums, frame = str(z["format"]), z["sums"], int(z["frame"])
        except FileNotFoundError:
            raise FormatError(path, "no such appearance model file") from None
        except Exception as e:  # noqa: BLE001 - any unreadable archive
            raise FormatError(path, f"not a readable appearance model ({type(e).__name__}: {e})") from None
        if fmt != "torchmocap-appearance":
            raise FormatError(path, f"format is {fmt!r}, expected 'torchmocap-appearance'", field="format")
        if sums.shape != self.sums.shape:
            raise FormatError(path, f"the model has {len(sums)} triangles, this body mesh {len(self.sums)} "
                              "(another mesh subdivision?)", field="sums")
        self.sums = sums.astype(float)
        self._changed()
        return frame
