"""Our ChArUco calibration of caliscope's real 4-camera session against caliscope's own result.

Data: ../shared/data/caliscope_4cam (extrinsic_videos/cam_0..3.mp4, 48 synchronised frames
each, 1280x720; charuco.toml; camera_array.toml, caliscope's calibration, whose world is camera
1's frame).  Runs `torchmocap calibrate` twice: with caliscope's intrinsics (extrinsics only) and
with intrinsics computed from these videos as well, reference camera cam_1.  Compares, in camera
1's frame, every camera's position (cm) and orientation (degrees) with caliscope's, and reports
our reprojection errors next to caliscope's stored per-camera error.  Neither calibration is
ground truth.  Writes benchmarks/results/calibration/{summary.md, summary.json, *.toml}.

Usage: python benchmarks/calibration_eval.py
"""
from __future__ import annotations

import json
import sys
import tomllib
from pathlib import Path

import numpy as np
from _results import write_summary

from torchmocap.calibrate.board import BoardSpec
from torchmocap.calibrate.solve import calibrate
from torchmocap.io.calibration import read_caliscope, write_toml_calibration

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "caliscope_4cam"
OUT = Path(__file__).resolve().parent / "results" / "calibration"


def relative_to(cams, ref: int):
    """Camera centres (m) and rotations expressed in camera ``ref``'s frame."""
    R0, t0 = cams[ref].R, cams[ref].t
    out = []
    for c in cams:
        Rrel = c.R @ R0.T                       # ref frame -> camera
        centre = R0 @ c.centre + t0             # camera centre in the ref frame
        out.append((centre, Rrel))
    return out


def main() -> None:
    if not (DATA / "camera_array.toml").exists():
        sys.exit(f"{DATA} not found: this comparison needs ../shared/data/caliscope_4cam")
    OUT.mkdir(parents=True, exist_ok=True)
    ref_cams = read_caliscope(DATA / "camera_array.toml")
    stored = tomllib.loads((DATA / "camera_array.toml").read_text())["cameras"]
    videos = [DATA / "extrinsic_videos" / f"cam_{i}.mp4" for i in range(4)]
    spec = BoardSpec.from_toml(DATA / "charuco.toml")
    ref_index = 1
    theirs = relative_to(ref_cams, ref_index)
    rows, summary = [], {}
    for label, intr in (("caliscope intrinsics", ref_cams), ("own intrinsics", None)):
        cams, report = calibrate(videos, spec, intrinsics=intr, reference=ref_index,
                                 names=[c.name for c in ref_cams])
        write_toml_calibration(OUT / f"{label.replace(' ', '_')}.toml", cams)
        ours = relative_to(cams, ref_index)
        per = []
        for i, ((c_o, R_o), (c_t, R_t)) in enumerate(zip(ours, theirs)):
            dpos = 100 * float(np.linalg.norm(c_o - c_t))
            cosang = (np.trace(R_o @ R_t.T) - 1) / 2
            dang = float(np.degrees(np.arccos(np.clip(cosang, -1, 1))))
            name = ref_cams[i].name
            per.append({"camera": name, "position_cm": dpos, "rotation_deg": dang,
                        "distance_to_ref_ours_m": float(np.linalg.norm(c_o)),
                        "distance_to_ref_caliscope_m": float(np.linalg.norm(c_t)),
                        "reprojection_rms_px": report.reprojection_rms[name],
                        "intrinsic_rms_px": report.intrinsic_rms[name],
                        "caliscope_error": stored[str(i)].get("error"),
                        "frames_with_board": report.frames_seen[name]})
            rows.append((label, per[-1]))
        summary[label] = {"cameras": per, "shared_frames": report.shared_frames, "notes": report.notes}
        print(label, json.dumps(per, indent=1), flush=True)
    lines = ["# ChArUco calibration of caliscope's 4-camera session vs caliscope's result", "",
             "World = camera cam_1's frame in both.  Neither calibration is ground truth.", "",
             "| intrinsics | camera | frames with board | position diff (cm) | rotation diff (deg) | "
             "distance to cam_1 ours / caliscope (m) | our reprojection RMS (px) | caliscope's stored intrinsic RMS (px) |",
             "|---|---|---|---|---|---|---|---|"]
    for label, r in rows:
        lines.append(f"| {label} | {r['camera']} | {r['frames_with_board']} | {r['position_cm']:.1f} | "
                     f"{r['rotation_deg']:.2f} | {r['distance_to_ref_ours_m']:.3f} / "
                     f"{r['distance_to_ref_caliscope_m']:.3f} | {r['reprojection_rms_px']:.2f} | "
                     f"{r['caliscope_error']} |")
    write_summary(OUT, lines, summary)


if __name__ == "__main__":
    main()
