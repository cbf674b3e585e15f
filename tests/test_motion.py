"""Motion snippets, the exact snippet index and spatio-temporal neighbourhood graphs (thesis
6.1.1) against obvious references."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from _activities import activity_poses, labelled_track

from torchmocap.body import BodyModel
from torchmocap.errors import FormatError, InputError
from torchmocap.motion.graph import GraphSettings, MotionGraph, load_graph
from torchmocap.motion.index import SnippetIndex, brute_force_distances
from torchmocap.motion.snippets import (JointTrack, load_joint_track, moving_frames, pelvis_offsets,
                                        pelvis_rotations, snippet_distance, snippet_rotations,
                                        track_snippets)


@pytest.fixture(scope="module")
def model():
    return BodyModel()


def test_pelvis_frames_from_joints_equal_the_kinematics(model):
    g = torch.Generator().manual_seed(0)
    poses = torch.zeros(20, 87, dtype=torch.float64)
    poses[:, :3] = torch.randn(20, 3, generator=g, dtype=torch.float64)
    poses[:, 3:6] = (torch.rand(20, 3, generator=g, dtype=torch.float64) - 0.5) * 2 * torch.pi
    poses[:, 6:] = (torch.rand(20, 81, generator=g, dtype=torch.float64) - 0.5) * 0.6
    kin = model(poses)
    R = pelvis_rotations(kin.translations.numpy(), pelvis_offsets(model))
    assert np.allclose(R, kin.rotations[:, 0].numpy(), atol=1e-9)


def test_snippets_ignore_where_and_which_way_the_motion_happens(model):
    a = JointTrack.from_poses(model, activity_poses(model, "wave", 60), 25.0)
    b = JointTrack.from_poses(model, activity_poses(model, "wave", 60, heading=2.0, position=(1.5, -0.7)), 25.0)
    _, sa, _ = track_snippets(a)
    _, sb, _ = track_snippets(b)
    assert sa.shape == sb.shape and sa.shape[1] == 7 * 28 * 3
    assert np.abs(sa - sb).max() < 1e-5


def test_heading_frame_is_the_pelvis_frame_turned_about_the_vertical(model):
    g = torch.Generator().manual_seed(3)
    poses = torch.zeros(12, 87, dtype=torch.float64)
    poses[:, :3] = torch.randn(12, 3, generator=g, dtype=torch.float64)
    poses[:, 3] = (torch.rand(12, generator=g, dtype=torch.float64) - 0.5) * 2 * torch.pi   # heading only
    pos = model(poses).translations.numpy()
    off = pelvis_offsets(model)
    # upright poses: the heading frame is the pelvis frame itself
    assert np.allclose(snippet_rotations(pos, off, "heading"), pelvis_rotations(pos, off), atol=1e-9)
    # a tilted pelvis: the heading frame keeps the null pose's vertical axis and stays a rotation
    poses[:, 4:6] = (torch.rand(12, 2, generator=g, dtype=torch.float64) - 0.5) * 0.8
    pos = model(poses).translations.numpy()
    H = snippet_rotations(pos, off, "heading")
    R0 = model(torch.zeros(1, 87, dtype=torch.float64)).rotations[0, 0].numpy()
    up0 = R0.T @ np.array([0.0, 0.0, 1.0])                   # world up in the null pelvis frame
    assert np.allclose(H @ up0, [0.0, 0.0, 1.0], atol=1e-9)
    assert np.allclose(np.einsum("tab,tac->tbc", H, H), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(H), 1.0)
    with pytest.raises(InputError, match="snippet frame"):
        snippet_rotations(pos, off, "hips")


def test_heading_snippets_are_less_sensitive_to_joint_noise(model):
    """Centimetre joint noise (as in tracked output) tilts the recovered pelvis frame, which the
    pelvis-frame snippet turns into large errors far from the pelvis; the heading frame does not."""
    clean = JointTrack.from_poses(model, activity_poses(model, "wave", 80), 25.0)
    rng = np.random.default_rng(4)
    noisy = JointTrack(clean.positions + rng.normal(0, 0.01, clean.positions.shape), 25.0)
    change = {}
    for frame in ("heading", "pelvis"):
        kept, a, _ = track_snippets(clean, min_move=0.0, frame=frame)
        _, b, _ = track_snippets(noisy, min_move=0.0, frame=frame)
        change[frame] = np.mean([snippet_distance(x, y) for x, y in zip(a, b)])
    assert change["heading"] < 0.7 * change["pelvis"]


def test_moving_frames_drop_poses_that_moved_less_than_2_cm():
    rng = np.random.default_rng(1)
    base = rng.normal(size=(28, 3))
    steps = np.array([0.0, 0.005, 0.012, 0.021, 0.03, 0.045, 0.045, 0.07])   # mean displacement (m)
    pos = np.stack([base + np.array([d, 0, 0]) for d in steps])
    assert moving_frames(pos).tolist() == [0, 3, 5, 7]       # 0.021 >= 0.02 from 0; 0.045 - 0.021; ...


def test_index_is_exact_against_brute_force_while_growing():
    rng = np.random.default_rng(2)
    X = np.cumsum(rng.normal(0, 0.01, (900, 84)), 0)
    ix = SnippetIndex(84, min_buffer=100, rebuild_fraction=0.2)
    for chunk in np.array_split(X, 9):               # grows through several rebuilds
        ix.add(chunk)
        n = len(ix)
        q = X[rng.integers(0, n, 5)] + rng.normal(0, 0.01, (5, 84))
        ref = brute_force_distances(q, X[:n])
        d, i = ix.kneighbors(q, k=7)
        assert np.allclose(d, np.sort(ref, 1)[:, :7])
        assert np.allclose(ref[np.arange(5)[:, None], i], d)
        r = float(np.median(ref[0]))
        idx, dist = ix.radius(q[0], r)
        assert sorted(idx.tolist()) == np.nonzero(ref[0] <= r)[0].tolist()
        assert np.allclose(dist, np.sort(ref[0][ref[0] <= r]))
    assert ix._n_tree < len(ix) or ix._n_tree == len(ix)
    assert abs(brute_force_distances(X[:1], X[1:2])[0, 0] - snippet_distance(X[0], X[1])) < 1e-12


def test_graph_links_repetitions_as_common_temporal_neighbours(model):
    st = GraphSettings()
    g = MotionGraph(st)
    a, _ = labelled_track(model, [("wave", 6.0, 0.0)], name="a")
    b, _ = labelled_track(model, [("wave", 6.0, 1.0)], heading=1.0, name="b")
    va = g.add_track(a)
    vb = g.add_track(b)
    atn = [(u, w) for u, w, e in g.g.edges(data=True) if e["kind"] == "atn"]
    assert len(atn) == len(va) - 1 + len(vb) - 1
    ctn = [(u, w) for u, w, e in g.g.edges(data=True) if e["kind"] == "ctn"]
    assert ctn and all(g.g.has_edge(w, u) for u, w in ctn)               # both directions
    data = g.index.data

    def is_ctn(u, w):           # w is a CTN of u by eqs 6.8-6.10, checked by brute force
        nu, nw = g.g.nodes[u], g.g.nodes[w]
        if nu["seq"] == nw["seq"] and abs(nu["frame"] - nw["frame"]) <= st.eps_tn:
            return False                                                              # (6.9)
        d = snippet_distance(data[u], data[w])
        same = [k for k in g.g.nodes if g.g.nodes[k]["seq"] == nw["seq"]
                and abs(g.g.nodes[k]["frame"] - nw["frame"]) <= st.eps_tn]
        return d <= st.eps_sn and all(d <= snippet_distance(data[u], data[k]) + 1e-9 for k in same)

    assert all(is_ctn(u, w) or is_ctn(w, u) for u, w in ctn)       # every CTN edge is one
    rng = np.random.default_rng(0)
    for u in rng.choice(vb, 12, replace=False):     # the CTNs of the last sequence's vertices
        assert all(g.g.has_edge(int(u), w) for w in g.g.nodes if w != u and is_ctn(int(u), w))
    # the periodic wave repeats inside each sequence too: some CTNs join a sequence to itself
    assert {(g.g.nodes[u]["seq"], g.g.nodes[w]["seq"]) for u, w in ctn} >= {(0, 1), (0, 0)}
    assert g.successors(va[0], 3) == va[1:4]


def test_graph_incremental_insertion_matches_its_definition(model):
    g = MotionGraph()
    t, _ = labelled_track(model, [("step", 8.0, 0.0)])
    kept, snips, _ = track_snippets(t)
    seq = g.new_sequence("online")
    for i, f in enumerate(kept):
        v = g.add_vertex(snips[i], t.positions[f], seq, int(f), {"label": "step"})
        expect = set(g.common_temporal_neighbours(v))
        assert {w for w in g.g.succ[v] if g.g.edges[v, w]["kind"] == "ctn"} == expect
    assert len(g) == len(kept) and g.g.number_of_edges() > len(kept) - 1


def test_graph_save_load_round_trip_and_corrupt_files(model, tmp_path):
    g = MotionGraph(GraphSettings(frame="heading"))
    t, lab = labelled_track(model, [("step", 3.0, 0.0), ("wave", 3.0, 0.0)])
    g.add_track(t, {"label": lab})
    path = tmp_path / "g.npz"
    g.save(path)
    h = load_graph(path)
    assert len(h) == len(g) and set(h.g.edges) == set(g.g.edges)
    assert np.allclose(h.index.data, g.index.data.astype(np.float32))
    assert h.labels_of(range(len(h)), "label") == g.labels_of(range(len(g)), "label")
    assert h.settings == g.settings and h.sequence_fps == [25.0] and h.settings.frame == "heading"
    # a graph written before snippet frames existed has pelvis-frame snippets
    d = dict(np.load(path))
    meta = json.loads(str(d["meta"]))
    del meta["settings"]["frame"]
    d["meta"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "old.npz", **d)
    assert load_graph(tmp_path / "old.npz").settings.frame == "pelvis"
    (tmp_path / "bad.npz").write_bytes(b"not a graph")
    with pytest.raises(FormatError, match="bad.npz"):
        load_graph(tmp_path / "bad.npz")
    d = dict(np.load(path))
    d["edges"] = d["edges"] + len(g)
    np.savez(tmp_path / "edges.npz", **d)
    with pytest.raises(FormatError, match="missing vertices"):
        load_graph(tmp_path / "edges.npz")


def test_joint_tracks_read_our_pose_bvh_and_csv_files(model, tmp_path):
    from torchmocap.io.poses import PoseSequence, export_bvh, export_kitchen_csv, save_pose_sequence
    poses = activity_poses(model, "step", 30)
    save_pose_sequence(tmp_path / "p.npz", PoseSequence(poses, model.lengths, 25.0))
    export_bvh(tmp_path / "p.bvh", model, poses, 25.0)
    export_kitchen_csv(tmp_path / "p.csv", model, poses, 25.0)
    ref = load_joint_track(tmp_path / "p.npz").positions
    for f in ("p.bvh", "p.csv"):
        t = load_joint_track(tmp_path / f)
        assert abs(t.fps - 25.0) < 1e-6
        assert np.abs(t.positions - ref).max() < 2e-4, f            # written with 0.01 mm / 1e-6 cm
    with pytest.raises(InputError, match="unknown pose file type"):
        load_joint_track(tmp_path / "p.txt") if (tmp_path / "p.txt").write_text("x") else None
    with pytest.raises(InputError, match="non-finite"):
        JointTrack(np.full((3, 28, 3), np.nan), 25.0, "nan track")


def _rigid(model, poses, heading, shift):
    """The same poses turned about the vertical by ``heading`` and moved by ``shift``."""
    from torchmocap.body.rotations import euler_to_matrix, matrix_to_euler
    B = model(torch.zeros(1, 87, dtype=torch.float64)).rotations[0, 0]
    Rz = euler_to_matrix(torch.tensor([0.0, 0.0, heading], dtype=torch.float64))
    out = poses.clone()
    out[:, :3] = poses[:, :3] @ Rz.T + torch.tensor(shift, dtype=torch.float64)
    E = euler_to_matrix(poses[:, 3:6])
    out[:, 3:6] = matrix_to_euler(B.T @ Rz @ B @ E)             # world R = B E  ->  Rz B E
    return out


def test_predictions_are_aligned_by_eq_6_11(model):
    from torchmocap.motion.predict import MotionPredictor
    poses = activity_poses(model, "step", 50)
    g = MotionGraph()
    g.add_track(JointTrack.from_poses(model, poses, 25.0))
    p = MotionPredictor(g, model, 25.0, learn=False)
    i, succ = 5, g.successors(5, 3)
    fi, fp = g.g.nodes[i]["frame"], g.g.nodes[succ[-1]]["frame"]
    assert torch.allclose(p.align(poses[fi], [i], [succ[-1]])[0], poses[fp], atol=1e-9)     # no motion to undo
    moved = _rigid(model, poses, 1.1, [0.7, -0.4, 0.0])
    aligned = p.align(moved[fi], [i], [succ[-1]])[0]
    assert torch.allclose(model(aligned[None]).translations, model(moved[fp:fp + 1]).translations, atol=1e-9)


def test_predictor_matches_known_motion_and_learns_new_motion(model):
    from torchmocap.motion.predict import MotionPredictor
    step = activity_poses(model, "step", 75)
    g = MotionGraph()
    g.add_track(JointTrack.from_poses(model, step, 25.0))
    p = MotionPredictor(g, model, 25.0, learn=True)
    for f in range(10):                                 # follow the known motion
        p.observe(f, step[f], "uninformed")
    poses, src = p.predict(step[9])
    assert len(poses) > 0 and len(src) == len(poses)
    n0 = len(g)
    wave = activity_poses(model, "wave", 100)
    for f in range(100):                                # a new motion: uninformed frames are learned
        p.observe(10 + f, wave[f], "uninformed")
    assert len(g) > n0                                   # committed after the 2 s delay ...
    waiting = len(p._pending)
    assert 0 < waiting
    p.finish()                                           # ... and the rest at the end
    assert len(g) > n0 and not p._pending
    new = [v for v in g.g.nodes if g.g.nodes[v]["seq"] == p.seq]
    assert all(g.g.has_edge(a, b) for a, b in zip(new, new[1:]))          # chained by ATN edges
    still = [np.zeros((20, 30), bool)]
    moved = [np.pad(np.ones((5, 5), bool), ((0, 15), (0, 25)))]
    assert p.is_still(still, still) and not p.is_still(moved, still)


def test_motion_matches_follow_the_growing_graph_and_ignore_posture(model):
    """match_features="motion": the matches are the vertices within the radius under eq 6.5 on
    motion_features (brute force), also after the graph grew; the same step with the trunk
    held 0.2 rad further forward still matches, where raw snippets within 10 cm do not."""
    from torchmocap.motion.index import brute_force_distances
    from torchmocap.motion.predict import MotionPredictor, PredictionSettings
    from torchmocap.motion.snippets import motion_features
    step = activity_poses(model, "step", 75)
    g = MotionGraph()
    g.add_track(JointTrack.from_poses(model, step, 25.0))
    lean = step.clone()
    for part in ("ULW", "OLW", "UBW", "OBW"):
        lean[:, 3 + 3 * model.tables.part_index(part) + 1] += 0.2
    found = {}
    for kind in ("motion", "snippet"):
        p = MotionPredictor(g, model, 25.0, learn=False, settings=PredictionSettings(match_features=kind))
        for f in range(30):
            p.observe(f, lean[f], "uninformed")
        found[kind] = len(p._matches(p._history.snippet())[0])
    assert found["motion"] > 0 and found["snippet"] == 0
    p = MotionPredictor(g, model, 25.0, learn=False)
    for f in range(30):
        p.observe(f, step[f], "uninformed")
    p._matches(p._history.snippet())                     # the motion index is built ...
    n0 = len(g)
    g.add_track(JointTrack.from_poses(model, activity_poses(model, "step", 75, phase=0.3), 25.0))   # ... then grows
    q = p._history.snippet()
    idx, dist = p._matches(q)
    d = brute_force_distances(motion_features(q[None], 7, 1.0), motion_features(g.index.data, 7, 1.0))[0]
    assert sorted(idx.tolist()) == sorted(np.nonzero(d <= 0.05)[0].tolist())
    assert idx.max() >= n0
    assert np.allclose(dist, np.sort(d[d <= 0.05]))


def test_neural_proposal_inverse_kinematics_and_candidates(model):
    """The next-pose checkpoint's proposals: IK recovers the joints of a known pose from a start
    0.1 rad away, and the proposals are poses of the d.o.f. set inside its limits."""
    from pathlib import Path

    from torchmocap.body import PoseSpace, load_dof_set
    from torchmocap.errors import InputError
    from torchmocap.motion.proposal import NeuralProposal
    from torchmocap.sim.motion import builtin_motion
    ckpt = Path(__file__).resolve().parents[1] / "checkpoints" / "next_pose_cmu13.pt"
    space = PoseSpace(model.tables, load_dof_set(model.tables, "tracking"))
    poses = space.clamp(space.from_full(builtin_motion(model, 20)))
    prop = NeuralProposal(ckpt, model, space, torch.zeros(model.full_dim, dtype=torch.float64))
    target = prop._joints(poses[10:11].numpy())[0]
    start = poses[10].numpy() + np.where(np.arange(space.dim) >= 6, 0.1, 0.0)
    start = np.clip(start, space.lower.numpy(), space.upper.numpy())
    err = [np.linalg.norm(prop._joints(prop.inverse_kinematics(start, target, k)[None])[0] - target, axis=1).mean()
           for k in (1, 3, 10)]
    assert err[0] > err[1] > err[2] and err[2] < 0.001          # converges (float32 FK: ~0.1 mm floor)
    assert len(prop.propose(poses[0])) == 0                    # nothing observed yet
    for x in poses[:10]:
        prop.observe(x)
    cand = prop.propose(poses[9])
    assert cand.shape == (2, space.dim)
    assert bool(((cand >= space.lower - 1e-9) & (cand <= space.upper + 1e-9)).all())
    with pytest.raises(InputError, match="next_pose"):
        NeuralProposal(ckpt.with_name("activity_cmu13.pt"), model, space, torch.zeros(model.full_dim))
