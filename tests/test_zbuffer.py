"""Z-buffer renders: part labels by ray casting, triangle indices by the numba rasteriser."""
from __future__ import annotations

import numpy as np

from torchmocap.body.outer import OuterShape, body_mesh
from torchmocap.cameras.camera import Camera
from torchmocap.cameras.rigs import circle_rig, intrinsics
from torchmocap.render.silhouette import SilhouetteRenderer
from torchmocap.render.zbuffer import render_parts, render_triangles, silhouette_of
from torchmocap.sim.motion import builtin_motion


def test_part_labels_agree_with_rasteriser(model):
    cams = circle_rig(3, size=(96, 72))
    ell = OuterShape(model.tables).primitives(model.lengths)
    kin = model(builtin_motion(model, 8)[3:4])
    masks = SilhouetteRenderer(cams, ell).render(kin)[0]
    labels = render_parts(kin, ell, cams)
    for c, lab in enumerate(labels):
        sil = silhouette_of(lab)
        assert int((sil ^ masks[c]).sum()) <= 2           # grazing rays only
        assert set(np.unique(lab.index)) - {-1} <= set(ell.parts.tolist())
        assert np.isfinite(lab.depth[lab.index >= 0]).all() and np.isinf(lab.depth[lab.index < 0]).all()
    # the head is nearer to a camera in front than the pelvis behind it is
    assert labels[0].depth[labels[0].index >= 0].min() > 3.0


def test_triangle_zbuffer_by_hand():
    cam = Camera("c", intrinsics((20, 20), 90.0), np.zeros(5), np.eye(3), np.zeros(3), (20, 20))
    near = [[-1, -1, 2], [1, -1, 2], [0, 1, 2]]        # covers the centre at depth 2
    far = [[-3, -3, 4], [3, -3, 4], [0, 3, 4]]         # larger, behind it
    lab = render_triangles(np.array(far + near, float), np.array([[0, 1, 2], [3, 4, 5]]), cam)
    assert lab.index[10, 10] == 1 and abs(lab.depth[10, 10] - 2.0) < 1e-9
    assert lab.index[2, 10] == -1 or lab.index[2, 10] == 0
    assert (lab.index == 0).sum() > 0 and (lab.index == 1).sum() > 0
    assert np.allclose(lab.depth[lab.index == 0], 4.0)


def test_body_mesh_triangles_follow_parts(model):
    cam = circle_rig(1, size=(128, 96))[0]
    ell = OuterShape(model.tables).primitives(model.lengths)
    kin = model(builtin_motion(model, 4)[:1])
    mesh = body_mesh(kin, ell, subdivisions=2)
    lab = render_triangles(np.asarray(mesh.vertices), np.asarray(mesh.faces), cam)
    sil = lab.index >= 0
    ref = render_parts(kin, ell, [cam])[0]
    # the inscribed polyhedron is a little smaller than the ellipsoids
    assert sil.sum() > 0.85 * (ref.index >= 0).sum() and not (sil & (ref.index < 0)).any()
    parts = mesh.metadata["face_parts"][lab.index[sil]]
    assert (parts == ref.index[sil]).mean() > 0.95
