"""Activity recognition: HMM routines against brute force, the recognizer on synthetic
labelled activities (known classes, an unseen class -> unknown, online = offline filtering),
reports, label files, and the CMU sessions with the mocap6 labels when present."""
from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from _activities import labelled_track
from scipy.special import logsumexp

from torchmocap.body import BodyModel
from torchmocap.errors import FormatError, InputError
from torchmocap.io.labels import labels_at_rate, read_frame_labels
from torchmocap.motion.index import brute_force_distances
from torchmocap.motion.snippets import motion_features
from torchmocap.recognize import hmm
from torchmocap.recognize.activity import UNKNOWN, ActivityRecognizer
from torchmocap.recognize.report import classification_report, plot_confusion

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


@pytest.fixture(scope="module")
def model():
    return BodyModel()


@pytest.fixture(scope="module")
def fitted(model):
    train = [labelled_track(model, [("step", 6, 0.0), ("wave", 6, 0.0), ("step", 4, 2.0)], name="train1"),
             labelled_track(model, [("wave", 5, 1.0), ("step", 5, 1.0)], heading=1.5, position=(1, 1), name="train2")]
    rec = ActivityRecognizer().fit([t for t, _ in train], [y for _, y in train])
    return rec


def _random_hmm(rng, T, S):
    log_e = rng.normal(size=(T, S))
    A = rng.random((S, S)) + np.eye(S) * 2
    log_a = np.log(A / A.sum(1, keepdims=True))
    log_s = np.log(np.full(S, 1.0 / S))
    return log_e, log_a, log_s


def _path_scores(log_e, log_a, log_s):
    T, S = log_e.shape
    paths = list(itertools.product(range(S), repeat=T))
    sc = [log_s[p[0]] + log_e[0, p[0]] + sum(log_a[p[t - 1], p[t]] + log_e[t, p[t]] for t in range(1, T)) for p in paths]
    return paths, np.array(sc)


def test_viterbi_and_posteriors_match_enumeration():
    rng = np.random.default_rng(0)
    log_e, log_a, log_s = _random_hmm(rng, 5, 3)
    paths, sc = _path_scores(log_e, log_a, log_s)
    assert tuple(hmm.viterbi(log_e, log_a, log_s)) == paths[int(np.argmax(sc))]
    post = hmm.posteriors(log_e, log_a, log_s)
    p = np.exp(sc - logsumexp(sc))
    ref = np.array([[p[[i for i, q in enumerate(paths) if q[t] == s]].sum() for s in range(3)] for t in range(5)])
    assert np.allclose(post, ref)
    # forward filtering = the marginal of the first t+1 emissions
    a = None
    for t in range(5):
        a = hmm.forward_step(a, log_e[t], log_a, log_s)
        _, sc_t = _path_scores(log_e[:t + 1], log_a, log_s)
        paths_t = list(itertools.product(range(3), repeat=t + 1))
        pt = np.exp(sc_t - logsumexp(sc_t))
        assert np.allclose(np.exp(a), [pt[[i for i, q in enumerate(paths_t) if q[-1] == s]].sum() for s in range(3)])


def test_transitions_follow_the_training_durations():
    y = [np.array([0] * 50 + [1] * 25 + [0] * 50)]
    dur, seg, follow = hmm.segment_statistics(y, 3, [25.0])
    assert np.allclose(dur, [4.0, 1.0, 0.0]) and seg.tolist() == [2, 1, 0] and follow[0, 1] == 1 and follow[1, 0] == 1
    A = np.exp(hmm.transition_matrix(dur, seg, follow, 25.0, unknown=2))
    assert np.allclose(A.sum(1), 1)
    assert abs(A[0, 0] - (1 - 1 / 50)) < 1e-9 and abs(A[1, 1] - (1 - 1 / 25)) < 1e-9
    assert A[0, 1] > A[0, 2] > 0                 # leaving 0: mostly to 1, a little to unknown


def test_recognizer_labels_known_activities_and_unseen_ones_as_unknown(model, fitted):
    test, truth = labelled_track(model, [("wave", 4, 0.5), ("step", 4, 0.3), ("bow", 4, 0.0), ("wave", 3, 2.0)],
                                 heading=-2.0, position=(-1, 0.5), noise=0.004, seed=3, name="test")
    assert fitted.classes_() == ["step", "wave", UNKNOWN]
    pred = fitted.predict(test)
    known = truth != "bow"
    assert (pred[known] == truth[known]).mean() > 0.9
    assert (pred[~known] == UNKNOWN).mean() > 0.5            # bowing was never trained (its upright phases look like standing)
    assert fitted.score(test, truth) > 0.85
    proba = fitted.predict_proba(test)
    assert proba.shape == (len(test), 3) and np.allclose(proba.sum(1), 1)
    raw = ActivityRecognizer(smoothing="none").fit(*zip(*[labelled_track(model, [("step", 6, 0.0), ("wave", 6, 0.0)])]))
    assert raw.predict(test).shape == (len(test),)


def test_online_updates_match_offline_filtering(model, fitted):
    test, _ = labelled_track(model, [("step", 3, 0.5), ("wave", 3, 0.0)], name="online")
    fitted.reset(test.fps)
    online = [fitted.update(p)["label"] for p in test.positions]
    log_e = fitted._log_emissions(fitted._frame_snippets(test), "label")
    log_a, log_s = fitted._hmm("label", test.fps)
    a, filt = None, []
    for t in range(len(test)):
        a = hmm.forward_step(a, log_e[t], log_a, log_s)
        filt.append(fitted.classes_()[int(np.argmax(a))])
    assert online == filt


def test_motion_features_split_each_joint_into_motion_and_mean_posture():
    """Eq 6.5 over motion_features is (sum_t |dc_t| + w |dm|) / (s + 1) per joint, computed here
    the obvious way; a constant offset of one joint (a posture) moves only the posture part."""
    rng = np.random.default_rng(3)
    s, w = 7, 1.5
    a, b = rng.normal(size=(2, s, 28, 3))
    fa, fb = motion_features(np.stack([a.ravel(), b.ravel()]), s, w)
    ca, cb = a - a.mean(0), b - b.mean(0)
    per_joint = (np.linalg.norm(ca - cb, axis=-1).sum(0) + w * np.linalg.norm(a.mean(0) - b.mean(0), axis=-1)) / (s + 1)
    assert brute_force_distances(fa[None], fb[None])[0, 0] == pytest.approx(per_joint.mean(), rel=1e-12)
    shifted = a.copy()
    shifted[:, 5] += [0.1, -0.2, 0.05]
    (f2,) = motion_features(shifted.ravel()[None], s, w)
    moved = np.nonzero(~np.isclose(f2, fa, atol=1e-12))[0]
    assert np.array_equal(moved, np.arange(s * 84 + 15, s * 84 + 18))
    assert f2[moved] - fa[moved] == pytest.approx(w * np.array([0.1, -0.2, 0.05]))


def test_motion_features_recognise_the_same_motion_in_another_posture(model):
    """A trunk held 0.15 rad further forward throughout (another person's posture): eq 6.5 on
    raw snippets loses most frames to other classes or unknown, the motion features label them
    as well as without the lean."""
    import torch
    from _activities import activity_poses

    from torchmocap.motion.snippets import JointTrack

    def track(order, lean, heading):
        poses = torch.cat([activity_poses(model, k, 75, heading=heading) for k in order])
        for part in ("ULW", "OLW", "UBW", "OBW"):
            poses[:, 3 + 3 * model.tables.part_index(part) + 1] += lean
        return JointTrack.from_poses(model, poses, 25.0), np.repeat(order, 75)

    train = track(("step", "wave", "bow"), 0.0, 0.0)
    upright, leaning = track(("wave", "bow", "step"), 0.0, 1.0), track(("wave", "bow", "step"), 0.15, 1.0)
    acc = {f: [ActivityRecognizer(features=f).fit([train[0]], [train[1]]).score(*t) for t in (upright, leaning)]
           for f in ("snippet", "motion")}
    assert acc["motion"][1] > 0.75 and acc["motion"][1] == pytest.approx(acc["motion"][0], abs=0.03)
    assert acc["snippet"][1] < 0.5 < acc["snippet"][0]


def test_partial_fit_adds_a_class_and_streams_must_agree(model):
    a, ya = labelled_track(model, [("step", 5, 0.0)])
    b, yb = labelled_track(model, [("wave", 5, 0.0)])
    rec = ActivityRecognizer().fit([a], [ya])
    assert rec.classes_() == ["step", UNKNOWN]
    rec.partial_fit([b], [yb])
    assert rec.classes_() == ["step", "wave", UNKNOWN]
    with pytest.raises(InputError, match="streams"):
        rec.partial_fit([b], [{"left": yb, "right": yb}])
    with pytest.raises(InputError, match="labels for"):
        ActivityRecognizer().fit([a], [ya[:-3]])
    with pytest.raises(InputError, match="reserved"):
        ActivityRecognizer().fit([a], [np.full(len(a), UNKNOWN)])
    multi = ActivityRecognizer().fit([a], [{"trunk": ya, "hand": np.where(np.arange(len(a)) < 60, "up", "down")}])
    with pytest.raises(InputError, match="stream="):
        multi.predict(a)
    assert set(multi.predict(a, stream="hand")) <= {"up", "down", UNKNOWN}


def test_report_counts_and_precision_recall(tmp_path):
    truth = ["a", "a", "b", "b", "c", "c"]
    pred = ["a", "b", "b", "b", UNKNOWN, "a"]
    rep = classification_report(truth, pred, ["a", "b", UNKNOWN])
    assert rep.rows == ["a", "b", "c"] and rep.confusion.tolist() == [[1, 1, 0], [0, 2, 0], [1, 0, 1]]
    assert rep.accuracy == pytest.approx(4 / 6) and rep.known_accuracy == pytest.approx(3 / 4)
    assert rep.absent_as_unknown == pytest.approx(0.5)
    pr = rep.precision_recall()
    assert pr["a"] == (0.5, 0.5, 2) and pr["b"] == (pytest.approx(2 / 3), 1.0, 2) and pr[UNKNOWN] == (1.0, 0.5, 2)
    plot_confusion(tmp_path / "c.png", rep, "test")
    assert (tmp_path / "c.png").stat().st_size > 1000
    assert "| b | 66.7 % | 100.0 % | 2 |" in rep.markdown("t")


def test_frame_label_files(tmp_path):
    p = tmp_path / "l.csv"
    p.write_text("frame,label\n" + "".join(f"{i},{'A' if i <= 60 else 'B'}\n" for i in range(1, 121)))
    frames, lab = read_frame_labels(p)
    assert len(frames) == 120
    out = labels_at_rate(frames, lab, 120.0, 25.0, 25)
    assert out[0] == "A" and out[12] == "A" and out[13] == "B"    # 12/25 s -> frame 58.6 -> 59
    with pytest.raises(FormatError, match="l.csv.*no label for source frame"):
        labels_at_rate(frames, lab, 120.0, 25.0, 26, path=p)
    p.write_text("frame,label\n2,A\n1,B\n")
    with pytest.raises(FormatError, match="must increase"):
        read_frame_labels(p)
    p.write_text("time,label\n")
    with pytest.raises(FormatError, match="header"):
        read_frame_labels(p)


@pytest.mark.skipif(not (DATA / "mocap6" / "13_29_labels.csv").exists(),
                    reason="needs ../shared/data/mocap6 (CMU activity labels)")
def test_mocap6_labels_cover_the_cmu_sessions():
    for s, n_amc in (("13_29", 4592), ("13_30", 2465), ("14_14", 4653)):
        frames, lab = read_frame_labels(DATA / "mocap6" / f"{s}_labels.csv")
        assert frames[0] == 1 and len(frames) == n_amc
        n25 = int((n_amc - 1) / 120 * 25) + 1
        assert len(labels_at_rate(frames, lab, 120.0, 25.0, n25)) == n25


def test_from_graph_refuses_unlabelled_or_empty_graphs(model):
    from torchmocap.motion.graph import MotionGraph
    with pytest.raises(InputError, match="empty"):
        ActivityRecognizer.from_graph(MotionGraph())
    g = MotionGraph()
    a, ya = labelled_track(model, [("step", 4, 0.0)])
    g.add_track(a, {"label": ya})
    g.add_track(a)                                   # e.g. vertices learned online, no labels
    with pytest.raises(InputError, match="lack labels"):
        ActivityRecognizer.from_graph(g)


def _kitchen_dataset(model, root):
    from torchmocap.io.kitchen import write_kitchen_labels, write_kitchen_poses
    specs = {"seq1": ([("step", 5, 0.0), ("wave", 5, 0.0)], 0.0), "seq2": ([("wave", 4, 1.0), ("step", 4, 0.5)], 1.5),
             "seq3": ([("step", 3, 2.0), ("wave", 3, 1.0), ("step", 3, 0.0)], -1.0)}
    for name, (segs, heading) in specs.items():
        track, lab = labelled_track(model, segs, heading=heading)
        d = root / name
        d.mkdir(parents=True)
        write_kitchen_poses(d / "poses.csv", model.tables.part_names, track.positions, 25.0)
        hand = np.where(lab == "wave", "Reaching", "CarryingWhileLocomoting")
        write_kitchen_labels(d / "labels.csv", np.arange(len(lab)), {"trunk": list(lab), "righthand": list(hand)})


def test_kitchen_evaluation_local_and_dask_agree(model, tmp_path):
    """Leave-one-sequence-out recognition over a TUM-layout directory written by the package,
    on a local process pool and on a Dask LocalCluster of 2 workers: same labels, one report."""
    from torchmocap.recognize.kitchen import run_kitchen
    _kitchen_dataset(model, tmp_path / "data")
    local = run_kitchen(tmp_path / "data", tmp_path / "local", engine="local", workers=2)
    dask = run_kitchen(tmp_path / "data", tmp_path / "dask", engine="dask", workers=2)
    assert local["sequences"] == ["seq1", "seq2", "seq3"]
    for s in ("trunk", "righthand"):
        assert local["streams"][s]["accuracy"] == dask["streams"][s]["accuracy"] > 0.8
        assert (tmp_path / "dask" / f"confusion_{s}.png").exists()
    assert "| seq2 |" in (tmp_path / "local" / "report.md").read_text()
    import json
    kept = tmp_path / "local" / "results" / "seq2.json"
    r = json.loads(kept.read_text())
    r["streams"]["trunk"]["pred"] = ["wave"] * len(r["streams"]["trunk"]["pred"])
    kept.write_text(json.dumps(r))                      # a kept result is reused, not recomputed ...
    assert run_kitchen(tmp_path / "data", tmp_path / "local")["streams"]["trunk"]["accuracy"] < local["streams"]["trunk"]["accuracy"]
    again = run_kitchen(tmp_path / "data", tmp_path / "local", engine="local", train=["seq1", "seq2"])
    assert again["sequences"] == ["seq3"]               # ... unless its training set differs
    assert json.loads((tmp_path / "local" / "results" / "seq3.json").read_text())["train"] == ["seq1", "seq2"]
    with pytest.raises(InputError, match="no sequences named"):
        run_kitchen(tmp_path / "data", tmp_path / "x", train=["nope"])


def test_kitchen_tracks_video_sequences_first(model, tmp_path):
    """`kitchen --track`: two labelled synthetic scenes are tracked as work units (local pool),
    then recognised leave-one-out on the tracked poses; a re-run reuses the finished tracks."""
    import torch
    from _activities import activity_poses

    from torchmocap.recognize.kitchen import run_kitchen
    from torchmocap.sim.motion import Motion
    from torchmocap.sim.scene import SceneOptions, write_scene
    for name, order in (("a", ("step", "wave")), ("b", ("wave", "step"))):
        poses = torch.cat([activity_poses(model, k, 40, heading=0.5 * (name == "b")) for k in order])
        kernel = torch.ones(1, 1, 9, dtype=torch.float64) / 9   # a smooth change of activity, not a jump
        poses = torch.nn.functional.conv1d(torch.nn.functional.pad(poses.T[:, None], (4, 4), mode="replicate"),
                                           kernel)[:, 0].T.contiguous()
        motion = Motion(poses, model.lengths, 25.0, name).restricted("tracking")
        write_scene(tmp_path / "data" / name, motion, SceneOptions(size=(192, 144)), sheet=False, progress=False,
                    labels={"trunk": [k for k in order for _ in range(40)]})
    opts = {"preset": "bihs_fast", "particles_scale": 0.5}
    # 40 frames per activity leave step 6 snippets: too few to match its motion in another phase,
    # while the posture (arms down or up) tells the two apart, so these tiny sequences use eq 6.5
    res = run_kitchen(tmp_path / "data", tmp_path / "out", engine="local", workers=2, track=opts, features="snippet")
    assert sorted(res["tracking"]) == ["a", "b"] and all(v["frames"] == 80 for v in res["tracking"].values())
    assert all(v["mean_joint_error_mm"] < 40 for v in res["tracking"].values())
    assert (tmp_path / "out" / "tracks" / "a" / "labels.csv").exists()
    truth = run_kitchen(tmp_path / "data", tmp_path / "gt", engine="local", workers=1,
                        features="snippet")                                   # on the scenes' poses.csv
    assert res["streams"]["trunk"]["accuracy"] > truth["streams"]["trunk"]["accuracy"] - 0.25 > 0.5
    assert "mean joint error (mm)" in (tmp_path / "out" / "report.md").read_text()
    mtime = (tmp_path / "out" / "tracks" / "a" / "frames.jsonl").stat().st_mtime_ns
    run_kitchen(tmp_path / "data", tmp_path / "out", engine="local", workers=2, track=opts)
    assert (tmp_path / "out" / "tracks" / "a" / "frames.jsonl").stat().st_mtime_ns == mtime
    with pytest.raises(InputError, match="cameras.toml, masks, labels.csv"):
        run_kitchen(tmp_path / "out" / "tracks", tmp_path / "x", track=opts)
