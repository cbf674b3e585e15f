"""Recognition evaluation over a directory of sequences in the TUM-kitchen layout (thesis
6.2.3): every sub-folder with ``poses.csv`` and ``labels.csv`` is a sequence.

Each test sequence is one work unit: fit an :class:`~.activity.ActivityRecognizer` on the
training sequences (by default all others: leave one sequence out), label the test sequence,
score it.  Units run through an engine with one code path: ``"local"`` (a process pool on this
machine, the default) or ``"dask"`` (a Dask distributed client: a ``LocalCluster`` of
``workers`` processes, or an existing scheduler at ``scheduler``).  The results are written as
they arrive (``results/<sequence>.json``), so an interrupted run keeps them and a re-run with
the same training set and settings skips them, then merged into one report: per stream a
confusion matrix (PNG), precision / recall tables and per-sequence accuracies (``report.md``,
``summary.json``).

With ``track`` (tracking options, see :class:`torchmocap.track.run.TrackOptions`) the sequences
are video sequences -- scene or mask folders (``cameras.toml``, ``masks/``, optionally colour
images) holding a ``labels.csv`` -- and each is first *tracked* as a work unit of the same
engine into ``tracks/<sequence>/``, which becomes a TUM-layout sequence of the tracked
``poses.csv`` and the labels: recognition then trains and tests on the tracker's output, as
the thesis's kitchen evaluation does.  A re-run resumes unfinished tracks and reuses finished
ones; the report adds per sequence the tracking time and, for scenes, the joint error.
"""
from __future__ import annotations

import json
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from ..errors import InputError
from .activity import UNKNOWN, ActivityRecognizer
from .report import classification_report, plot_confusion

ENGINES = ("local", "dask")


def find_sequences(root: str | Path, video: bool = False) -> list[Path]:
    """Sequence folders under ``root``, sorted: holding ``poses.csv`` and ``labels.csv``, or
    with ``video`` ``cameras.toml``, ``masks/`` and ``labels.csv``."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root} is not a directory of sequences")
    need = ("cameras.toml", "masks", "labels.csv") if video else ("poses.csv", "labels.csv")
    seqs = sorted(p for p in root.iterdir() if all((p / n).exists() for n in need))
    if len(seqs) < 2:
        raise InputError(f"{root}: found {len(seqs)} sequence folders with {', '.join(need)}; need >= 2")
    return seqs


def track_sequence(folder: str, out: str, options: dict) -> dict:
    """One tracking unit: track the video sequence ``folder`` into ``out`` (resuming an
    unfinished run) and make ``out`` a TUM-layout sequence (its labels.csv copied); returns
    plain data on the run."""
    import shutil

    from ..track.run import TrackOptions, track
    opts, out = TrackOptions(**options), Path(out)
    meta = json.loads((out / "track.json").read_text()) if (out / "track.json").exists() else {}
    if not (meta.get("complete") and meta.get("options") == opts.to_json() and (out / "summary.json").exists()):
        track(folder, out, opts, resume=True, progress=False)          # new or unfinished
    shutil.copyfile(Path(folder) / "labels.csv", out / "labels.csv")
    s = json.loads((out / "summary.json").read_text())
    errors = s.get("joint_errors_mm")
    return {"sequence": Path(folder).name, "frames": s["frames"], "seconds_per_frame": s["seconds_per_frame_median"],
            "mean_joint_error_mm": None if errors is None else errors["mean"]}


def _load(folder: Path):
    from ..io.kitchen import read_kitchen_sequence
    from ..motion.snippets import JointTrack, kitchen_joint_track
    poses, labels = read_kitchen_sequence(folder)         # checks that the instances agree
    track = kitchen_joint_track(poses, folder / "poses.csv")
    return JointTrack(track.positions, track.fps, folder.name), {s: np.array(v) for s, v in labels.items()}


def evaluate_sequence(test: str, train: list[str], params: dict) -> dict:
    """One work unit: fit on ``train`` folders, label ``test``; returns per-stream truth,
    predictions, classes and timings (plain data, so any engine can ship it back)."""
    t0 = time.perf_counter()
    tracks, labels = zip(*[_load(Path(p)) for p in train])
    rec = ActivityRecognizer(**params).fit(list(tracks), list(labels))
    t1 = time.perf_counter()
    track, truth = _load(Path(test))
    out = {"sequence": Path(test).name, "train": sorted(Path(p).name for p in train), "params": params,
           "frames": len(track), "fit_s": t1 - t0, "streams": {}}
    for s in rec.streams_:
        if s not in truth:
            raise InputError(f"{test}: no labels for stream {s!r}")
        pred = rec.predict(track, s)
        out["streams"][s] = {"truth": truth[s].tolist(), "pred": pred.tolist(), "classes": rec.classes_(s)}
    out["predict_s"] = time.perf_counter() - t1
    return out


def _run_units(fn, units: list[tuple], engine: str, workers: int, scheduler: str | None, done) -> None:
    """Run ``fn(*unit)`` for every unit; ``done(result)`` as each finishes."""
    if not units:
        return
    if engine == "local":
        # spawn: forking a process that runs numba / torch thread pools can deadlock the children
        with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [pool.submit(fn, *u) for u in units]
            for f in futures:
                done(f.result())
    elif engine == "dask":
        from distributed import Client, LocalCluster, as_completed
        cluster = None if scheduler else LocalCluster(n_workers=workers, threads_per_worker=1,
                                                      processes=True, dashboard_address=None)
        with Client(scheduler or cluster) as client:
            futures = [client.submit(fn, *u, pure=False) for u in units]
            for f in as_completed(futures):
                done(f.result())
        if cluster is not None:
            cluster.close()
    else:
        raise InputError(f"unknown engine {engine!r}; choose one of {ENGINES}")


def run_kitchen(root: str | Path, out: str | Path, *, train: list[str] | None = None, engine: str = "local",
                workers: int = 2, scheduler: str | None = None, relax: float | None = None,
                features: str = "motion", smoothing: str = "hmm", track: dict | None = None) -> dict:
    """Evaluate recognition over the sequences under ``root``; ``train``: names of the
    training sequences (the others are tested), default leave-one-sequence-out; ``track``:
    track the video sequences first with these tracking options (module docstring).
    Returns the summary written to ``out/summary.json``."""
    out = Path(out)
    tracking = None
    if track is not None:
        videos = find_sequences(root, video=True)
        tracking = {}
        _run_units(track_sequence, [(str(v), str(out / "tracks" / v.name), track) for v in videos],
                   engine, workers, scheduler, lambda r: tracking.__setitem__(r["sequence"], r))
        root = out / "tracks"
    seqs = find_sequences(root)
    names = [p.name for p in seqs]
    (out / "results").mkdir(parents=True, exist_ok=True)
    params = {"relax": relax, "features": features, "smoothing": smoothing}
    if train:
        missing = sorted(set(train) - set(names))
        if missing:
            raise InputError(f"{root}: no sequences named {missing}; found {names}")
        units = [(str(p), [str(q) for q in seqs if q.name in train], params) for p in seqs if p.name not in train]
    else:
        units = [(str(p), [str(q) for q in seqs if q != p], params) for p in seqs]
    results = {}
    todo = []
    for u in units:
        cached = out / "results" / f"{Path(u[0]).name}.json"
        old = json.loads(cached.read_text()) if cached.exists() else None
        if old and old.get("train") == sorted(Path(p).name for p in u[1]) and old.get("params") == params:
            results[Path(u[0]).name] = old          # same training set and settings: reuse
        else:
            todo.append(u)

    def done(r):
        path = out / "results" / f"{r['sequence']}.json"
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(r))
        tmp.replace(path)
        results[r["sequence"]] = r

    _run_units(evaluate_sequence, todo, engine, workers, scheduler, done)
    return _report(out, [results[Path(u[0]).name] for u in units], engine, tracking)


def _report(out: Path, results: list[dict], engine: str, tracking: dict | None = None) -> dict:
    streams = sorted(results[0]["streams"])
    lines = [f"# Activity recognition over {len(results)} test sequences ({engine} engine)", ""]
    summary = {"sequences": [r["sequence"] for r in results], "streams": {}, "tracking": tracking}
    if tracking:
        lines += ["Recognition on the tracker's output (`tracks/<sequence>/`).", "",
                  "| sequence | frames tracked | s/frame | mean joint error (mm) |", "|---|---|---|---|"]
        lines += [f"| {k} | {v['frames']} | {v['seconds_per_frame']:.3f} | "
                  + ("-" if v["mean_joint_error_mm"] is None else f"{v['mean_joint_error_mm']:.1f}") + " |"
                  for k, v in sorted(tracking.items())]
        lines.append("")
    for s in streams:
        truth = np.concatenate([r["streams"][s]["truth"] for r in results])
        pred = np.concatenate([r["streams"][s]["pred"] for r in results])
        classes = sorted(set().union(*[r["streams"][s]["classes"] for r in results]) - {UNKNOWN}) + [UNKNOWN]
        rep = classification_report(truth, pred, classes)
        plot_confusion(out / f"confusion_{s}.png", rep, f"stream {s}, {len(results)} test sequences")
        per_seq = {r["sequence"]: classification_report(r["streams"][s]["truth"], r["streams"][s]["pred"],
                                                        r["streams"][s]["classes"]).accuracy for r in results}
        summary["streams"][s] = {**rep.summary(), "per_sequence_accuracy": per_seq}
        lines += [rep.markdown(f"stream {s}"), "", f"![confusion](confusion_{s}.png)", "",
                  "| sequence | frames | accuracy | fit (s) | predict (s) |", "|---|---|---|---|---|"]
        lines += [f"| {r['sequence']} | {r['frames']} | {100 * per_seq[r['sequence']]:.1f} % | {r['fit_s']:.1f} | "
                  f"{r['predict_s']:.1f} |" for r in results]
        lines.append("")
    (out / "report.md").write_text("\n".join(lines) + "\n")
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
