"""Multi-camera calibration from synchronised videos of a ChArUco board.

1. ChArUco corners in every frame of every camera (:class:`~.board.BoardDetector`).
2. Intrinsics per camera with ``cv2.calibrateCamera`` over its detections (k1, k2, p1, p2;
   k3 is held at 0: a board waved in front of the cameras rarely reaches the image corners, and
   a free k3 then overfits), unless given.
3. The board's pose in every detection (``cv2.solvePnP``, IPPE for the planar board).
4. Extrinsics: the world is the reference camera's frame.  Cameras are added breadth-first
   over the graph of cameras that saw the board in the same frames; each new camera's pose is
   the candidate (one per shared frame) that best reprojects all shared frames.
5. Bundle adjustment (``scipy.optimize.least_squares``, soft-L1 loss, sparse Jacobian) of
   the camera poses and the board pose of every frame seen by two or more cameras, intrinsics
   fixed; reported per camera as the RMS reprojection error (pixels).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from itertools import islice
from pathlib import Path

import cv2
import networkx as nx
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from ..cameras.camera import Camera
from ..errors import InputError
from ..io.video import FrameSource
from .board import BoardDetector, BoardSpec

#: a detection: (corner ids (n,), pixels (n, 2))
Detection = tuple[np.ndarray, np.ndarray]


@dataclass
class CalibrationReport:
    """Per camera: frames with the board, intrinsic RMS (px, None when intrinsics were given),
    RMS reprojection error of the bundle adjustment (px); and the frames used jointly."""

    frames_seen: dict[str, int]
    intrinsic_rms: dict[str, float | None]
    reprojection_rms: dict[str, float]
    shared_frames: int
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def detect_videos(videos: list, spec: BoardSpec, step: int = 1, progress: bool = True):
    """``(detections, sizes)``: per camera (a video file or image folder,
    :class:`~torchmocap.io.video.FrameSource`) a list over its every ``step``-th frame of
    :data:`Detection` or None, and its image size (width, height)."""
    from tqdm import tqdm
    sources = [FrameSource(p) for p in videos]
    n = {s.frames for s in sources}
    if len(n) > 1:
        raise InputError(f"the videos have different frame counts {sorted(n)}; they must be synchronised")
    det = BoardDetector(spec)
    out = [[det(img) for img in tqdm(islice(src.read(), 0, None, step), desc=f"board in {src.path.name}",
                                      unit="frame", disable=not progress)] for src in sources]
    return out, [src.size for src in sources]


def calibrate_intrinsics(spec: BoardSpec, dets: list, size) -> tuple[np.ndarray, np.ndarray, float]:
    """``(K, dist (5,), rms px)`` of one camera from its detections (k3 = 0)."""
    corners = spec.corners.astype(np.float32)
    obj = [corners[d[0]] for d in dets if d is not None and len(d[0]) >= 6]
    img = [d[1].astype(np.float32) for d in dets if d is not None and len(d[0]) >= 6]
    if len(obj) < 4:
        raise InputError(f"the board was found in only {len(obj)} frames; intrinsics need at least 4")
    rms, K, dist, _, _ = cv2.calibrateCamera(obj, img, tuple(size), None, None, flags=cv2.CALIB_FIX_K3)
    return K, dist.reshape(-1)[:5], float(rms)


def _pose(spec, det, K, dist):
    ok, rvec, tvec = cv2.solvePnP(spec.corners[det[0]], det[1], K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        return None
    return cv2.Rodrigues(rvec)[0], tvec.reshape(3)


def _project(points, R, t, K, dist):
    """``(n, 2)`` pixels of world points (x_cam = R x + t), OpenCV 5-coefficient distortion."""
    pc = points @ R.T + t
    x, y = pc[:, 0] / pc[:, 2], pc[:, 1] / pc[:, 2]
    k1, k2, p1, p2, k3 = dist[:5]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 ** 3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.c_[K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[1, 1] * yd + K[1, 2]]


def _rms(res) -> float:
    return float(np.sqrt(np.mean(np.sum(np.asarray(res).reshape(-1, 2) ** 2, 1)))) if len(res) else float("nan")


def calibrate(videos: list, spec: BoardSpec, *, intrinsics: list[Camera] | None = None, reference: int = 0,
              names: list[str] | None = None, step: int = 1, progress: bool = True
              ) -> tuple[list[Camera], CalibrationReport]:
    """Calibrate the cameras of synchronised ``videos`` (see the module docstring).
    ``intrinsics``: cameras (in video order) whose K and distortion to keep."""
    C = len(videos)
    if C < 2:
        raise InputError("calibration needs at least two synchronised videos")
    if not 0 <= reference < C:
        raise InputError(f"reference camera {reference} is not one of the {C} videos")
    names = names or [Path(v).stem for v in videos]
    if intrinsics is not None and len(intrinsics) != C:
        raise InputError(f"{len(intrinsics)} cameras given for intrinsics but {C} videos")
    dets, sizes = detect_videos(videos, spec, step, progress)
    seen = {names[c]: sum(d is not None for d in dets[c]) for c in range(C)}
    Ks, dists, irms = [], [], {}
    for c in range(C):
        if intrinsics is not None:
            if tuple(intrinsics[c].size) != tuple(sizes[c]):
                raise InputError(f"{videos[c]}: frames are {sizes[c][0]}x{sizes[c][1]} but the given camera "
                                 f"{intrinsics[c].name!r} is {intrinsics[c].size[0]}x{intrinsics[c].size[1]}")
            Ks.append(intrinsics[c].K)
            dists.append(intrinsics[c].dist[:5])
            irms[names[c]] = None
        else:
            try:
                K, d, r = calibrate_intrinsics(spec, dets[c], sizes[c])
            except InputError as e:
                raise InputError(f"{videos[c]}: {e}") from None
            Ks.append(K)
            dists.append(d)
            irms[names[c]] = r
    poses = [{f: p for f, d in enumerate(dets[c]) if d is not None and (p := _pose(spec, d, Ks[c], dists[c]))}
             for c in range(C)]
    # --- initial extrinsics, breadth-first over cameras sharing frames
    G = nx.Graph()
    G.add_nodes_from(range(C))
    for a in range(C):
        for b in range(a + 1, C):
            shared = sorted(set(poses[a]) & set(poses[b]))
            if shared:
                G.add_edge(a, b, frames=shared)
    if not nx.is_connected(G):
        lonely = [names[c] for c in range(C) if not nx.has_path(G, reference, c)]
        raise InputError(f"cameras {lonely} never saw the board in the same frame as the reference "
                         f"camera {names[reference]} or a camera linked to it")
    R = {reference: np.eye(3)}
    T = {reference: np.zeros(3)}
    for a, b in nx.bfs_edges(G, reference):
        shared = G.edges[a, b]["frames"]
        best, best_err = None, np.inf
        for f in shared:                       # candidate: board pose seen by both in frame f
            Ra, ta = poses[a][f]
            Rb, tb = poses[b][f]
            Rab = Rb @ Ra.T                    # camera a -> camera b
            tab = tb - Rab @ ta
            Rc, tc = Rab @ R[a], Rab @ T[a] + tab
            err = []
            for g in shared:
                Rw = R[a].T @ poses[a][g][0]   # board -> world through camera a
                tw = R[a].T @ (poses[a][g][1] - T[a])
                ids, px = dets[b][g]
                pts = spec.corners[ids] @ Rw.T + tw
                err.append(_project(pts, Rc, tc, Ks[b], dists[b]) - px)
            e = _rms(np.concatenate(err))
            if e < best_err:
                best, best_err = (Rc, tc), e
        R[b], T[b] = best
    # --- bundle adjustment over camera poses and the board poses of shared frames
    frames = sorted(f for f in set().union(*[set(p) for p in poses])
                    if sum(f in p for p in poses) >= 2)
    if not frames:
        raise InputError("no frame shows the board to two cameras")
    obs = [(c, fi, f) for fi, f in enumerate(frames) for c in range(C) if f in poses[c]]
    cams = [c for c in range(C) if c != reference]
    cam_col = {c: 6 * i for i, c in enumerate(cams)}
    nb = 6 * len(cams)
    x0 = []
    for c in cams:
        x0 += list(cv2.Rodrigues(R[c])[0].reshape(3)) + list(T[c])
    for f in frames:
        c = next(c for c in [reference] + cams if f in poses[c])
        Rw = R[c].T @ poses[c][f][0]
        tw = R[c].T @ (poses[c][f][1] - T[c])
        x0 += list(cv2.Rodrigues(Rw)[0].reshape(3)) + list(tw)
    x0 = np.array(x0)
    sizes_obs = [len(dets[c][f][0]) for c, _, f in obs]

    def residuals(x):
        out = []
        for c, fi, f in obs:
            if c == reference:
                Rc, tc = np.eye(3), np.zeros(3)
            else:
                Rc, tc = cv2.Rodrigues(x[cam_col[c]:cam_col[c] + 3])[0], x[cam_col[c] + 3:cam_col[c] + 6]
            o = nb + 6 * fi
            Rb, tb = cv2.Rodrigues(x[o:o + 3])[0], x[o + 3:o + 6]
            ids, px = dets[c][f]
            out.append((_project(spec.corners[ids] @ Rb.T + tb, Rc, tc, Ks[c], dists[c]) - px).ravel())
        return np.concatenate(out)

    sparsity = lil_matrix((2 * sum(sizes_obs), len(x0)), dtype=int)
    row = 0
    for (c, fi, f), n in zip(obs, sizes_obs):
        if c != reference:
            sparsity[row:row + 2 * n, cam_col[c]:cam_col[c] + 6] = 1
        sparsity[row:row + 2 * n, nb + 6 * fi:nb + 6 * fi + 6] = 1
        row += 2 * n
    sol = least_squares(residuals, x0, jac_sparsity=sparsity, loss="soft_l1", f_scale=2.0, x_scale="jac")
    res = residuals(sol.x)
    rms, row = {}, 0
    per_cam: dict[int, list] = {c: [] for c in range(C)}
    for (c, fi, f), n in zip(obs, sizes_obs):
        per_cam[c].append(res[row:row + 2 * n])
        row += 2 * n
    for c in range(C):
        rms[names[c]] = _rms(np.concatenate(per_cam[c])) if per_cam[c] else float("nan")
    cameras = []
    for c in range(C):
        if c == reference:
            Rc, tc = np.eye(3), np.zeros(3)
        else:
            Rc, tc = cv2.Rodrigues(sol.x[cam_col[c]:cam_col[c] + 3])[0], sol.x[cam_col[c] + 3:cam_col[c] + 6]
        cameras.append(Camera(names[c], Ks[c], dists[c], Rc, tc, sizes[c]))
    report = CalibrationReport(seen, irms, rms, len(frames))
    if intrinsics is None and min(seen.values()) < 15:
        report.notes.append("some camera saw the board in fewer than 15 frames: its intrinsics (above all "
                            "the distortion) are uncertain; calibrate intrinsics from a dedicated video")
    return cameras, report
