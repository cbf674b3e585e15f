"""Command line: ``torchmocap <command> --help`` explains every option."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .config import DEFAULT_PRESET
from .errors import InputError, TorchmocapError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="torchmocap", description=(
        "Markerless multi-camera motion capture with the RAMSIS-style anthropometric body model "
        "(Bandouch 2010).  Commands: demo, info, retarget, convert, calib, calibrate, rig, mesh, scene, "
        "segment, track, overlay, view, learn, recognize, kitchen."))
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demo", help="pose the body through a built-in motion and write results",
                       description="Runs on built-in data only: poses the mean male body through a "
                       "short motion, writes pose file, BVH, TUM-kitchen CSV, a GLB mesh, a "
                       "contact sheet of the body seen from a virtual 3-camera rig and a synthetic "
                       "scene (foreground masks + ground truth), checks that the ground truth "
                       "scores zero shape error, tracks the scene with the default preset of `track` (a BIHS "
                       "variant; overlay video, BVH, "
                       "error plot) and prints forward-kinematics and particle-scoring throughput, "
                       "tracking speed and joint errors.")
    d.add_argument("--out", default="demo_output", help="output folder (default: %(default)s)")
    d.add_argument("--frames", type=int, default=75, help="frames of the built-in motion (default: %(default)s)")
    d.add_argument("--fps", type=float, default=25.0, help="frame rate (default: %(default)s)")
    d.add_argument("--cameras", type=int, default=3, help="cameras in the virtual rig (default: %(default)s)")

    sub.add_parser("info", help="summarise the body model and its d.o.f. sets",
                   description="Prints parts, endpoints, d.o.f. set sizes and the outer shape.")

    r = sub.add_parser("retarget", help="fit our body to CMU AMC/ASF or BVH mocap or TRC keypoints",
                       description="Fits inner lengths and per-frame poses of our body model to "
                       "the joints of another skeleton and writes a native pose file (.npz).")
    r.add_argument("source", help="mocap file: .amc (with --asf or an ASF next to it), .bvh, or a .trc of "
                   "Pose2Sim's keypoints (in its calibration's world frame: the fit can initialise `track --init`)")
    r.add_argument("--out", required=True, help="output pose file (.npz)")
    r.add_argument("--asf", help="ASF skeleton for an AMC file (default: <subject>.asf next to it)")
    r.add_argument("--correspondence", help="joint correspondence: cmu_asf, cmu_bvh, pose2sim or a YAML "
                   "file (default: by file type)")
    r.add_argument("--stride", type=int, default=1, help="use every n-th frame (default: %(default)s)")
    r.add_argument("--bvh-unit", type=float, default=0.01,
                   help="metres per BVH length unit (default: %(default)s, centimetres)")
    r.add_argument("--bvh", help="also write the fitted poses as BVH")
    r.add_argument("--csv", help="also write TUM-kitchen poses.csv")
    r.add_argument("--report", help="write the per-joint residual table to this file")
    r.add_argument("--shape-frames", type=int, default=120,
                   help="frames used to fit the lengths (default: %(default)s)")
    r.add_argument("--pose-iters", type=int, default=300,
                   help="Adam iterations per frame batch (default: %(default)s)")

    c = sub.add_parser("convert", help="convert a native pose file to BVH or TUM-kitchen CSV",
                       description="The output format follows the extension (.bvh or .csv).")
    c.add_argument("source", help="native pose file (.npz)")
    c.add_argument("out", help="output .bvh or .csv")

    k = sub.add_parser("calib", help="convert camera calibration files",
                       description="Reads aniposelib/Pose2Sim TOML, caliscope camera_array.toml, "
                       "Qualisys .qca.txt or OpenCV YAML/XML; writes TOML, caliscope or OpenCV.")
    k.add_argument("source", help="calibration file to read")
    k.add_argument("out", help="calibration file to write")
    k.add_argument("--format", choices=["toml", "caliscope", "opencv"],
                   help="output format (default: from the extension)")

    cb = sub.add_parser("calibrate", help="calibrate cameras from synchronised videos of a ChArUco board",
                        description="Detects the ChArUco board (also its mirrored back, for double-sided "
                        "boards) in every frame, computes each camera's intrinsics (unless --intrinsics), "
                        "the board poses, chains the cameras breadth-first from the reference camera "
                        "(the world frame) and bundle-adjusts all poses.  Writes the calibration and "
                        "OUT.report.json (frames with the board, reprojection RMS per camera).")
    cb.add_argument("videos", nargs="+", help="one synchronised video file or image folder per camera")
    cb.add_argument("--board", required=True, help="board definition (caliscope charuco.toml: columns, "
                    "rows, square_size_override_cm or board_width + units, aruco_scale, dictionary, inverted)")
    cb.add_argument("--out", required=True, help="calibration file to write (.toml: aniposelib/Pose2Sim)")
    cb.add_argument("--format", choices=["toml", "caliscope", "opencv"],
                    help="output format (default: from the extension)")
    cb.add_argument("--intrinsics", help="calibration file whose cameras (in video order) supply K and "
                    "distortion; only the extrinsics are solved")
    cb.add_argument("--reference", type=int, default=0,
                    help="index of the camera whose frame is the world (default: %(default)s)")
    cb.add_argument("--names", nargs="+", help="camera names (default: the video file names)")
    cb.add_argument("--step", type=int, default=1, help="use every STEP-th frame (default: %(default)s)")

    sg = sub.add_parser("segment", help="foreground masks from camera footage (a mask folder for track)",
                        description="Learns a background model per camera (the codebook model of Kim et al., "
                        "or OpenCV's MOG2) from empty-scene recordings (--background) or from the first "
                        "--learn-frames frames of the footage, segments every frame, suppresses cast "
                        "shadows, cleans the masks (opening, closing, small components) and writes "
                        "OUT/cameras.toml + OUT/masks/<cam>/NNNNNN.png.  Masks already written with the "
                        "same settings are kept (a re-run only fills in what is missing).  Footage without an "
                        "empty-scene recording whose subject stands still for long: segment, track, then "
                        "segment again into a new folder with --exclude-track of that track, and track again.")
    sg.add_argument("videos", nargs="+", help="one synchronised video file or image folder per camera, "
                    "in the order of the calibration's cameras")
    sg.add_argument("--calibration", required=True, help="calibration of the cameras at the footage's resolution")
    sg.add_argument("--out", required=True, help="mask folder to write")
    sg.add_argument("--method", choices=["codebook", "mog2"], default="codebook",
                    help="background model (default: %(default)s)")
    sg.add_argument("--background", nargs="+", help="empty-scene recordings, one per camera (default: "
                    "learn from the footage's first frames; the subject must move through them)")
    sg.add_argument("--learn-frames", type=int, default=50, help="frames to learn from (default: %(default)s)")
    sg.add_argument("--frames", help="frame range START:STOP of the footage (after the offsets)")
    sg.add_argument("--offsets", nargs="+", type=int, help="per camera: frames to skip to synchronise it")
    sg.add_argument("--scale", type=float, default=1.0,
                    help="resize factor: masks and calibration at this fraction of the footage's size")
    sg.add_argument("--no-shadows", action="store_true", help="keep shadow-like pixels as foreground")
    sg.add_argument("--open-px", type=int, default=3, metavar="PX",
                    help="clean-up: diameter of the morphological opening that removes speckle (default: "
                    "%(default)s; 0 or 1: none)")
    sg.add_argument("--close-px", type=int, default=7, metavar="PX",
                    help="clean-up: diameter of the morphological closing that fills small gaps (default: "
                    "%(default)s; 0 or 1: none).  It also fills a silhouette's concave outline: at a low --scale a "
                    "smaller closing keeps the masks closer to the body (on Pose2Sim's demo at 1/4 size, 3 px in "
                    "the last segmentation left the tracked joints 2 mm nearer Pose2Sim's keypoints; README)")
    sg.add_argument("--min-area", type=int, default=50,
                    help="drop foreground components smaller than this many pixels (default: %(default)s)")
    sg.add_argument("--cropped-frames", action="store_true",
                    help="accept frames up to 16 px narrower/shorter than the calibration as the calibrated "
                    "image cropped at its right/bottom edge (H.264 codes 1080 px as 1088 and crops 8; "
                    "Pose2Sim's demo cam01/cam02 need it); without it a size mismatch is an error")
    sg.add_argument("--eps", type=float, default=15.0,
                    help="codebook: colour distortion a background pixel may show (grey levels; learning uses "
                    "2/3 of it; default: %(default)s).  Lower separates a subject from a background of similar "
                    "colour (skin in front of a beige wall)")
    sg.add_argument("--brightness", type=float, nargs=2, default=(0.6, 1.25), metavar=("LOW", "HIGH"),
                    help="codebook: brightness range, relative to a codeword's, that still matches it (default: "
                    "0.6 1.25); narrower (e.g. 0.8 1.15) finds more of a subject close to the background's hue")
    sg.add_argument("--exclude-track", metavar="RUN",
                    help="footage without an empty plate whose subject stays in places: a track (result folder) "
                    "of an earlier segmentation of the same inputs; the tracked body's silhouette is cut out of "
                    "every learning frame, so the model learns only what the body did not cover")
    sg.add_argument("--exclude-margin", type=int, default=10, metavar="PX",
                    help="with --exclude-track: dilation of the tracked silhouette (default: %(default)s).  "
                    "Pixels the dilated body covers in every learning frame are never learned and stay "
                    "foreground; once a track covers the whole body, segment again around it with a thin "
                    "margin (1 px on Pose2Sim's demo at 1/4 size)")

    ov = sub.add_parser("overlay", help="video of a tracked model over the camera footage it came from",
                        description="For a track of a mask folder written by torchmocap segment: reads the "
                        "footage named in its segment.json (same offsets, frames, undistortion and scale) and "
                        "draws the tracked model's silhouette, tinted and outlined, over every camera, tiled.")
    ov.add_argument("run", help="result folder of torchmocap track")
    ov.add_argument("--out", help="video to write (default: RUN/overlay_footage.mp4)")

    vw = sub.add_parser("view", help="3-D view of a pose file (flat-shaded body over a floor grid)",
                        description="Renders the outer body of every frame of a native pose file (e.g. a "
                        "track's poses.npz) from a virtual camera that follows the pelvis: left parts blue, "
                        "right parts red.  Writes an MP4 (--out) and/or PNG frames (--png).")
    vw.add_argument("poses", help="native pose file (.npz)")
    vw.add_argument("--out", help="MP4 to write")
    vw.add_argument("--png", help="folder for PNG frames")
    vw.add_argument("--frames", help="frame range START:STOP")
    vw.add_argument("--size", default="480x480", help="image size WxH (default: %(default)s)")
    vw.add_argument("--distance", type=float, default=4.0, help="camera distance, m (default: %(default)s)")
    vw.add_argument("--azimuth", type=float, default=30.0, help="camera azimuth, degrees (default: %(default)s)")
    vw.add_argument("--orbit", type=float, default=0.0, help="orbit speed, degrees per second (default: 0)")
    vw.add_argument("--scale", type=float, default=1.0, help="girth scale of the outer shape (default: 1)")

    g = sub.add_parser("rig", help="write a virtual camera rig as a calibration file",
                       description="Cameras on a circle at ground level (>= 30 deg apart, none "
                       "opposite) or in the ceiling corners of a room, aimed at the subject.")
    g.add_argument("out", help="calibration file to write (.toml or .yml)")
    g.add_argument("--kind", choices=["circle", "ceiling"], default="circle", help="layout (default: %(default)s)")
    g.add_argument("-n", type=int, default=3, help="number of cameras (default: %(default)s)")
    g.add_argument("--width", type=int, default=384, help="image width (default: %(default)s)")
    g.add_argument("--height", type=int, default=288, help="image height (default: %(default)s)")
    g.add_argument("--format", choices=["toml", "caliscope", "opencv"], help="output format")

    m = sub.add_parser("mesh", help="export the posed body of one frame as a mesh",
                       description="Writes OBJ, PLY or GLB (by extension) of the ellipsoid body.")
    m.add_argument("poses", help="native pose file (.npz)")
    m.add_argument("out", help="mesh file (.obj, .ply, .glb)")
    m.add_argument("--frame", type=int, default=0, help="frame index (default: %(default)s)")
    m.add_argument("--scale", type=float, default=1.0, help="girth scale of the outer shape (default: %(default)s)")
    s = sub.add_parser("scene", help="render a synthetic multi-camera scene with ground truth",
                       description="Renders foreground masks of a body performing a motion as seen "
                       "by a virtual rig (thesis 4.6.1) and stores masks (PNG per frame and camera), "
                       "cameras, ground-truth poses and joints as a scene folder the tracker and "
                       "evaluation scripts read.  Without --source the built-in motion is used (no "
                       "data needed).  Every realism control is off by default.")
    s.add_argument("out", help="scene folder to write")
    s.add_argument("--source", help="mocap file (.amc with its .asf next to it or --asf, or .bvh); "
                   "it is resampled to --fps and retargeted to our body; a first frame that is a "
                   "reference pose, not motion (no joint can move that far in one frame: CMU's BVH "
                   "files begin with the T-pose), and the blend from it into the motion are left "
                   "out, and --start counts from the first frame of motion")
    s.add_argument("--asf", help="ASF skeleton of an AMC source")
    s.add_argument("--start", type=float, default=0.0, help="clip start in the source, seconds (default: %(default)s)")
    s.add_argument("--duration", type=float, help="clip length in seconds (default: all of it)")
    s.add_argument("--frames", type=int, default=75, help="frames of the built-in motion (default: %(default)s)")
    s.add_argument("--fps", type=float, default=25.0, help="scene frame rate (default: %(default)s)")
    s.add_argument("--rig", choices=["circle", "ceiling"], default="circle",
                   help="ground-level circle or ceiling corners (default: %(default)s)")
    s.add_argument("--cameras", type=int, default=3, help="number of cameras, 1-6 (ceiling: 1-4) (default: %(default)s)")
    s.add_argument("--size", default="384x288", help="image size WIDTHxHEIGHT (default: %(default)s)")
    s.add_argument("--radius", default="4.0", type=_radius,
                   help="circle rig: the cameras' distance from the rig's centre in m, or 'fit': the "
                   "smallest of 4, 4.5, ... 12 m at which every joint stays in every camera's image in "
                   "every frame (a walk or a kick otherwise leaves the images) (default: %(default)s)")
    s.add_argument("--jitter", type=float, default=0.0, help="boundary jitter, px std (default: off)")
    s.add_argument("--holes", type=float, default=0.0, help="mean holes per mask (default: off)")
    s.add_argument("--blobs", type=float, default=0.0, help="mean spurious blobs per mask (default: off)")
    s.add_argument("--shadows", action="store_true", help="add shadow-like regions next to the feet")
    s.add_argument("--length-error", type=float, default=0.0,
                   help="tracking body's inner lengths differ by +-this percent (default: 0)")
    s.add_argument("--scale-error", type=float, default=0.0,
                   help="tracking body's outer scale differs by this percent (default: 0)")
    s.add_argument("--occluder", action="store_true",
                   help="add a static table-like occluder in front of the subject (blocking layer)")
    s.add_argument("--dynamic-objects", type=int, default=0,
                   help="number of moving non-human foreground objects (default: 0)")
    s.add_argument("--door", action="store_true",
                   help="add a cupboard door beside the subject that swings open between 1 and 2.5 s (a "
                   "dynamic object: where it moves to and where it moved from become foreground); its closed "
                   "position is marked in the blocking layer, as you would mark a cupboard that may hide the "
                   "person")
    s.add_argument("--colour", action="store_true",
                   help="also render colour camera images (images/<cam>/NNNNNN.png: a clothed, shaded body in "
                   "a tiled room) for the appearance model and `track --environment`")
    s.add_argument("--kitchen", action="store_true",
                   help="the synthetic kitchen: 4 ceiling-corner cameras, a counter hiding the lower legs in two "
                   "views, the cupboard door of --door, colour images (overrides --rig, --cameras)")
    s.add_argument("--labels", type=Path, default=None,
                   help="activity labels of the source (TUM labels.csv or a frame,label file such as the mocap6 "
                   "CMU labels) to write as the scene's TUM-kitchen labels.csv (the scene always has poses.csv)")
    s.add_argument("--second-person", type=Path, default=None, metavar="SRC",
                   help="mocap file (.amc/.bvh) of a second person over the same time span, in other clothes "
                   "and with its own ground truth (track it with `track --person 1`)")
    s.add_argument("--second-offset", default="-0.9,-0.5", metavar="X,Y",
                   help="where the second person is moved to, metres (default: %(default)s)")
    s.add_argument("--label-fps", type=float, default=120.0,
                   help="frame rate of a frame,label file (default: %(default)s, the CMU capture rate)")
    s.add_argument("--dof-set", default="full",
                   help="project the motion onto this d.o.f. set first, so that a tracker of that "
                   "set can represent the ground truth exactly, e.g. tracking (default: %(default)s = as is)")
    s.add_argument("--seed", type=int, default=0, help="random seed of every realism control (default: %(default)s)")
    s.add_argument("--video", action="store_true", help="also write one mask video per camera")
    s.add_argument("--centre", action="store_true",
                   help="move the source's motion on the floor so that its path is centred in the rig "
                   "(for a motion that travels, e.g. a run-up: the rigs look at the origin, and the "
                   "command warns when the body leaves a camera's image)")
    s.add_argument("--no-sheet", action="store_true", help="do not write contact_sheet.png")
    s.add_argument("--resume", action="store_true", help="keep the frames an interrupted run wrote")

    t = sub.add_parser("track", help="track poses in a dataset (synthetic scene or mask folder)",
                       description="Particle-filter pose tracking against multi-camera foreground "
                       "masks (thesis ch. 4).  DATASET is a scene folder of `torchmocap scene` or a "
                       "folder with cameras.toml and masks/<camera>/NNNNNN.png.  Writes poses "
                       "(native .npz, BVH, TUM-kitchen CSV), per-frame statistics, joint errors "
                       "against ground truth when the dataset has it, and optionally an overlay "
                       "video.  Results are written frame by frame: after a crash or Ctrl-C, "
                       "--resume continues from the last finished frame with the same result.")
    t.add_argument("dataset", help="scene folder or mask folder")
    t.add_argument("out", help="result folder")
    t.add_argument("--preset", default=DEFAULT_PRESET,
                   help="sampler preset of configs/tracking/samplers.yaml: sir, apf, apf_vsd, apf_csd, "
                   "ps, ihs, bihs, bihs_swivel, bihs_robust (bihs with swivel jumps, a final pass over the "
                   "whole state, twice the motion model's sigma for the spine and neck, and a second "
                   "search of poorly fitting frames that starts from limbs found in the silhouettes, "
                   "flagged retried/proposed/recovered in stats.csv; on real footage bihs does better), "
                   "bihs_refine (bihs_robust with one more run on each frame searched again, flagged "
                   "refined: lower mean errors at up to a third more evaluations), bihs_csd (bihs_robust "
                   "with covariance-scaled diffusion, probing limb proposals searched apart from the "
                   "set without them, a mismatch test that allows for noisy masks, and the refinement "
                   "of bihs_refine: lower mean errors and fewer frames lost in fast motion at a fifth to "
                   "a half more evaluations), bihs_thorough (bihs_csd unrefined, its proposals mixed "
                   "into one second search, searching again every frame that fits worse than the "
                   "recent median: more frames lost than bihs_csd, a slower median frame), "
                   "bihs_thesis, bihs_adaptive, bihs_fast (default: %(default)s; on real "
                   "footage use bihs)")
    t.add_argument("--presets-file", help="another presets YAML file (same format)")
    t.add_argument("--dof-set", default="tracking", help="d.o.f. set to track (default: %(default)s)")
    t.add_argument("--init", default="dataset",
                   help="initial pose: 'dataset' (the scene's ground truth of the first frame), "
                   "'default' (a rough upright pose at the triangulated subject position, refined on "
                   "the first frame) or a native pose file (its first frame) (default: %(default)s)")
    t.add_argument("--body", default="dataset",
                   help="body shape: 'dataset' (the scene's tracking body), 'mean' or a native pose "
                   "file whose lengths to use (default: %(default)s)")
    t.add_argument("--scale", type=float, help="outer-shape scale (default: the dataset's, or 1)")
    t.add_argument("--frames", default=None, help="frame range START:STOP (default: all)")
    t.add_argument("--fps", type=float, help="frame rate of a mask folder (default 25; scenes know theirs)")
    t.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    t.add_argument("--estimate", choices=["best", "mean"],
                   help="per-frame estimate: best particle or weighted mean (default: the preset's)")
    t.add_argument("--particles-scale", type=float, default=1.0,
                   help="multiply every particle count of the preset (default: %(default)s)")
    t.add_argument("--smooth", type=int, default=0,
                   help="temporal smoothing window for the exported poses (BVH, CSV, poses_smoothed.npz "
                   "and the errors against ground truth), frames, e.g. 5, the thesis's window: it evens "
                   "out one- or two-frame spikes (default: off; poses.npz and frames.jsonl always hold "
                   "the raw estimates)")
    t.add_argument("--overlay", action="store_true", help="write overlay.mp4 (model over masks)")
    t.add_argument("--no-blocking", action="store_true",
                   help="ignore the dataset's blocking layers (blocking/<cam>.png): the control experiment "
                   "of the layered environment model (occluded body parts then count as missing)")
    t.add_argument("--environment", action="store_true",
                   help="layered environment model with appearance filtering (thesis 5.2, eqs 5.7-5.9): learn "
                   "the body's colours from the initial pose, drop foreground that does not look human "
                   "(an opening door, a carried object) and block it, and never block human-looking "
                   "foreground in front of a blocking layer; needs colour images (images/<cam>/NNNNNN.png)")
    t.add_argument("--appearance-refresh", type=int, default=0, metavar="N",
                   help="with --environment: refine the appearance model from the estimate every N frames "
                   "(default 0: learn from the initial pose only; on the synthetic kitchen, refining every 25 "
                   "frames let the wood of a counter next to shaded skin creep into the model: the share of "
                   "door pixels it calls human rose from 0.6 to 8 %%, while the mean joint error over 3 seeds "
                   "moved by -0.6 mm, within their spread; see benchmarks/kitchen_scene_eval.py)")
    t.add_argument("--colour-term", choices=["head", "body", "off"], default="head",
                   help="with --environment: the appearance weight (thesis eqs 5.1-5.4, alpha 0.7 shape + beta 0.3 "
                   "colour) on the head only (default, the thesis's recommendation: it steadies the head's "
                   "orientation), on every body part (slower), or off")
    t.add_argument("--complete-foreground", type=int, default=0, metavar="PX",
                   help="with --environment: add to the foreground the pixels within PX of a body part of the "
                   "last estimate whose colour resembles that part's learned colours, where the part's colours "
                   "are distinctive there (default 0: off).  For footage without an empty-room recording, "
                   "whose background model takes a body part that stands still for background; on Pose2Sim's "
                   "demo (1/4 size), 8 px took the mean distance to Pose2Sim's keypoints over 3 seeds from 96.7 "
                   "to 75.8 mm (benchmarks/pose2sim_eval.py)")
    t.add_argument("--proposal", metavar="CKPT",
                   help="a next-pose checkpoint (training/, e.g. checkpoints/next_pose_cmu13.pt) whose predicted "
                   "poses join the motion graph's as candidates of informed frames (with no --graph/--learn: an "
                   "empty graph)")
    t.add_argument("--proposal-informs", action="store_true",
                   help="with --proposal: its candidates alone make a frame informed (low-variance search around "
                   "the best candidate) when the graph has no match")
    t.add_argument("--person", type=int, default=0,
                   help="in a scene of several people: whose ground truth initialises and scores the run "
                   "(default 0, the first); with --environment the others are filtered as dynamic objects")
    t.add_argument("--exclude", nargs="+", default=(), metavar="RUN",
                   help="finished tracks (result folders) of the other people of the scene: their silhouettes "
                   "are removed from the foreground and blocked, so that one person is not drawn to another; "
                   "track the people in turn, each excluding the others' latest runs")
    t.add_argument("--people", nargs="+", type=int, default=(), metavar="P",
                   help="in a scene of several people: track these people together, frame by frame, each on the "
                   "foreground without the others' silhouettes at their latest estimates (those tracked before "
                   "it in the frame at the new one), except where its own last estimate is in front of them, "
                   "into OUT/person<P>; every other option applies to each")
    t.add_argument("--two-pass", action="store_true",
                   help="offline tracking in two passes: track the frames forwards, then backwards from the "
                   "forward estimate of the last frame (into OUT/backward/), and where the passes disagree "
                   "(joints over 50 mm apart) keep the smoothest path through both (the least summed joint "
                   "acceleration); the exports are the merged track's, frames from the backward pass flagged "
                   "'backward' in stats.csv.  1.5-2 times the time; a limb lost for a few frames in one "
                   "direction is often kept in the other (the CMU kicks: 29 frames over 100 mm instead of 77, "
                   "see the README), but on real footage it did worse.  Not with --graph, --learn, --proposal "
                   "or --people")
    t.add_argument("--resume", action="store_true", help="continue an interrupted run in OUT")
    t.add_argument("--backend", choices=["numba", "torch"], default="numba",
                   help="rasteriser: fast CPU kernel or the torch reference (default: %(default)s)")
    t.add_argument("--graph", help="motion graph (torchmocap learn, or motion_graph.npz of a --learn run) "
                   "for informed prediction (thesis Alg 6.1): frames whose motion it knows start from its "
                   "predictions and use a quarter of the particles and variance; frames without motion a sixth")
    t.add_argument("--learn", action="store_true",
                   help="grow the motion graph (--graph, or an empty one) from the uninformed frames while "
                   "tracking and write it to OUT/motion_graph.npz")
    t.add_argument("--match-features", choices=["motion", "snippet"], default="motion",
                   help="what a graph vertex is matched on: 'motion' (each joint's motion about its mean over "
                   "the snippet, plus that mean posture) or 'snippet' (eq 6.5 on the raw snippets, the thesis) "
                   "(default: %(default)s; see the README)")
    t.add_argument("--match-radius", type=float,
                   help="metres within which a graph vertex matches the recent motion, in the distance of "
                   "--match-features (default: 0.05, the thesis's eps_sn, for motion; 0.10 for snippet)")
    t.add_argument("--successor-poses", action="store_true",
                   help="predict the successors' own joint angles (the thesis) instead of the current "
                   "angles plus the successors' change (default)")
    t.add_argument("--low-variance", action="store_true",
                   help="track every frame with the low-variance sampler of informed frames, without "
                   "predictions (the thesis's control experiment)")
    t.add_argument("--score-scale", type=float, default=1.0,
                   help="image scale (0-1] at which uninformed frames score their particles: the masks are "
                   "resized and the cameras scaled; a particle costs about half as much at 0.5 (default 1, "
                   "the masks' resolution; not applied with the colour term)")
    t.add_argument("--informed-scale", type=float, default=0.5,
                   help="the same for informed and still frames (and every frame of --low-variance), whose "
                   "low-variance search starts from the graph's predictions (default 0.5; see the README "
                   "for what each scale costs in accuracy)")

    lg = sub.add_parser("learn", help="build or extend a motion graph from tracked pose files",
                        description="Learn a spatio-temporal neighbourhood graph (thesis 6.1.1) from "
                        "pose sequences: one vertex per pose that moved >= MIN_MOVE, with its motion "
                        "snippet; edges to temporal successors and between common temporal neighbours. "
                        "With labels, the graph also serves activity recognition (torchmocap recognize).")
    lg.add_argument("poses", nargs="+", help="pose files: native .npz (e.g. a track's poses.npz), our "
                    ".bvh, TUM-kitchen poses.csv or a TUM sequence folder (its labels.csv is used)")
    lg.add_argument("--out", required=True, help="graph file to write (.npz)")
    lg.add_argument("--labels", nargs="+", help="one label file per pose file: TUM-kitchen labels.csv "
                    "(instance,<stream>...) or frame,label (e.g. the mocap6 CMU labels)")
    lg.add_argument("--graph", help="extend this graph instead of starting an empty one")
    lg.add_argument("--label-fps", type=float, default=120.0,
                    help="frame rate of frame,label files (default: %(default)s, the CMU recordings)")
    lg.add_argument("--label-start", type=float, default=0.0,
                    help="seconds into the labelled recording at which the pose files start (default: 0)")
    lg.add_argument("--snippet", type=int, default=7, help="poses per motion snippet s (default: %(default)s)")
    lg.add_argument("--min-move", type=float, default=0.02,
                    help="metres a pose must move to become a vertex (default: %(default)s)")
    lg.add_argument("--eps-sn", type=float, default=0.05,
                    help="spatial neighbourhood eps_sn, metres, eq 6.6 (default: %(default)s)")
    lg.add_argument("--eps-tn", type=int, default=25,
                    help="temporal neighbourhood eps_tn, frames, eq 6.7 (default: %(default)s)")
    lg.add_argument("--frame", choices=["pelvis", "heading"], default="pelvis",
                    help="snippet frame: the thesis's pelvis frame (default; best for the tracker's "
                    "informed prediction) or the pelvis turned about the vertical only (heading: "
                    "robust to the pelvis tilt errors of tracked joints, best for recognize)")

    rc = sub.add_parser("recognize", help="label the activities of every frame of a pose file",
                        description="Activity recognition with a labelled motion graph (thesis 6.1.3): "
                        "the label of the nearest training snippet within RELAX x eps_sn, else "
                        "'unknown', smoothed by an HMM whose transitions come from the training labels. "
                        "Writes OUT/labels.csv and, given true labels, a report and confusion matrix per stream.")
    rc.add_argument("graph", help="labelled graph of torchmocap learn")
    rc.add_argument("poses", help="pose file (.npz, .bvh, TUM poses.csv or sequence folder)")
    rc.add_argument("--out", required=True, help="result folder")
    rc.add_argument("--labels", help="true labels to score against (same formats as learn)")
    rc.add_argument("--smoothing", choices=["hmm", "none"], default="hmm",
                    help="temporal smoothing of the labels (default: %(default)s)")
    rc.add_argument("--relax", type=float,
                    help="unknown beyond RELAX x eps_sn from every training snippet, in the distance of "
                    "--features (default: 2 for snippet, 1 for motion; the thesis suggests 3)")
    rc.add_argument("--features", choices=["snippet", "motion"], default="motion",
                    help="what the distance compares: 'motion' (every joint's motion about its mean over the "
                    "snippet, plus that mean posture once: far better across subjects, whose postures differ) "
                    "or 'snippet' (eq 6.5 on the raw snippets, the thesis's, where a posture difference counts "
                    "in every pose) (default: %(default)s)")
    rc.add_argument("--label-fps", type=float, default=120.0, help="frame rate of frame,label files (default: %(default)s)")
    rc.add_argument("--label-start", type=float, default=0.0, help="seconds into the labelled recording (default: 0)")

    kt = sub.add_parser("kitchen", help="evaluate activity recognition over a directory of TUM-layout sequences",
                        description="Every sub-folder of ROOT with poses.csv and labels.csv is a sequence. "
                        "Each test sequence is recognised with a model fitted on the training sequences "
                        "(default: all others, leave one out); the work units run on a local process pool "
                        "or on Dask distributed (a LocalCluster, or --scheduler for a cluster).  Writes "
                        "OUT/report.md, summary.json, confusion_<stream>.png and results/<sequence>.json "
                        "(kept across runs: a re-run computes only missing sequences).")
    kt.add_argument("root", help="directory of sequence folders (TUM-kitchen layout)")
    kt.add_argument("--out", required=True, help="report folder")
    kt.add_argument("--train", nargs="+", help="names of the training sequences (default: leave one out)")
    kt.add_argument("--engine", choices=["local", "dask"], default="local",
                    help="local process pool or Dask distributed (default: %(default)s)")
    kt.add_argument("--workers", type=int, default=2, help="processes of the pool / LocalCluster (default: %(default)s)")
    kt.add_argument("--scheduler", help="address of a running Dask scheduler (implies --engine dask)")
    kt.add_argument("--relax", type=float,
                    help="unknown threshold in eps_sn (default: 2 for snippet, 1 for motion features)")
    kt.add_argument("--features", choices=["snippet", "motion"], default="motion",
                    help="recognition distance, as for recognize (default: %(default)s)")
    kt.add_argument("--smoothing", choices=["hmm", "none"], default="hmm", help="label smoothing (default: %(default)s)")
    kt.add_argument("--track", action="store_true",
                    help="the sequences are video sequences (scene or mask folders with labels.csv, e.g. from "
                    "`scene --kitchen --labels`): track each first (a work unit of the same engine, into "
                    "OUT/tracks/<sequence>/, resumed on a re-run) and recognise on the tracked poses")
    kt.add_argument("--preset", default=DEFAULT_PRESET, help="with --track: sampler preset (default: %(default)s)")
    kt.add_argument("--init", default="dataset",
                    help="with --track: initial pose, dataset (scenes) or default (default: %(default)s)")
    kt.add_argument("--environment", action="store_true",
                    help="with --track: the layered environment model with appearance filtering (colour images)")
    return p


def _radius(text: str) -> float | str:
    """--radius: a positive distance in m or 'fit'."""
    if text == "fit":
        return text
    try:
        r = float(text)
    except ValueError:
        r = 0.0
    if not r > 0:
        raise argparse.ArgumentTypeError(f"expected a positive distance in m or 'fit', got {text!r}")
    return r


def _pair(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"expected X,Y in metres, got {text!r}") from None
    return x, y


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from . import api
    try:
        if args.command == "demo":
            r = api.demo(args.out, args.frames, args.fps, args.cameras)
            print(api.info())
            print(f"built-in motion: {r['frames']} frames; body height {r['height_m']:.3f} m")
            print(f"forward kinematics (tracking set, fused CPU kernel): {r['fk_poses_per_s']:,.0f} poses/s")
            print(f"synthetic scene: {r['scene_frames']} frames x {args.cameras} cameras; ground truth "
                  f"re-rendered: total shape error {r['scene_gt_error']} px")
            print(f"particle scoring (FK + projection + XOR, 384x288, {args.cameras} cameras): "
                  f"{r['score_evals_per_s']:,.0f} evaluations/s; median error of 10^4 perturbed "
                  f"particles {r['particle_error_median']:,.0f} px")
            s = r["tracked"]
            from .evaluate.metrics import ErrorSummary
            print(f"tracking ({r['preset']}, {s.evaluations_per_frame:,.0f} particle evaluations/frame): "
                  f"{s.seconds_per_frame:.3f} s/frame (median); joint error vs ground truth: "
                  + ErrorSummary(**s.errors).line())
            for k, v in r["paths"].items():
                print(f"wrote {k:13s} {v}")
        elif args.command == "info":
            print(api.info())
        elif args.command == "retarget":
            res = api.retarget_file(args.source, args.out, asf=args.asf, correspondence=args.correspondence,
                                    stride=args.stride, bvh_unit=args.bvh_unit, bvh=args.bvh, csv=args.csv,
                                    report=args.report, shape_frames=args.shape_frames,
                                    pose_iters=args.pose_iters)
            print(res.report())
            print(f"wrote {args.out}")
        elif args.command == "convert":
            api.convert_poses(args.source, args.out)
            print(f"wrote {args.out}")
        elif args.command == "calib":
            n = api.convert_calibration(args.source, args.out, args.format)
            print(f"wrote {n} cameras to {args.out}")
        elif args.command == "calibrate":
            report = api.calibrate_cameras(args.videos, args.board, args.out, intrinsics=args.intrinsics,
                                           reference=args.reference, names=args.names, step=args.step,
                                           fmt=args.format)
            print(f"wrote {len(report.frames_seen)} cameras to {args.out} (world = camera "
                  f"{list(report.frames_seen)[args.reference]}; {report.shared_frames} frames seen by "
                  "two or more cameras)")
            for name, rms in report.reprojection_rms.items():
                print(f"  {name}: board in {report.frames_seen[name]} frames, reprojection RMS {rms:.2f} px"
                      + ("" if report.intrinsic_rms[name] is None
                         else f", intrinsic RMS {report.intrinsic_rms[name]:.2f} px"))
            for note in report.notes:
                print("  note: " + note)
        elif args.command == "segment":
            s = api.segment_footage(args.videos, args.calibration, args.out, method=args.method,
                                    background=args.background, learn_frames=args.learn_frames,
                                    frames=args.frames, offsets=args.offsets, scale=args.scale,
                                    shadows=not args.no_shadows, open_px=args.open_px, close_px=args.close_px,
                                    min_area=args.min_area,
                                    cropped=args.cropped_frames, eps=args.eps, brightness=args.brightness,
                                    exclude_track=args.exclude_track, exclude_margin=args.exclude_margin)
            print(f"wrote {s['frames']} frames of masks for {len(s['cameras'])} cameras to {s['out']} "
                  f"(track it with: torchmocap track {s['out']} OUT --fps <frame rate> --init ...)")
        elif args.command == "overlay":
            from .segment.overlay import footage_overlay
            print(f"wrote {footage_overlay(args.run, args.out)}")
        elif args.command == "view":
            n = api.view_poses(args.poses, args.out, png_dir=args.png, frames=args.frames, size=args.size,
                               distance=args.distance, azimuth=args.azimuth, orbit=args.orbit, scale=args.scale)
            print(f"drew {n} frames" + (f" into {args.out}" if args.out else "") + (f" and {args.png}/" if args.png else ""))
        elif args.command == "rig":
            n = api.make_rig(args.out, args.kind, args.n, args.width, args.height, args.format)
            print(f"wrote {n} cameras to {args.out}")
        elif args.command == "scene":
            path, n = api.make_scene(args.out, source=args.source, asf=args.asf, start=args.start,
                                     duration=args.duration, frames=args.frames, fps=args.fps,
                                     rig=args.rig, cameras=args.cameras, size=args.size,
                                     radius=args.radius, jitter=args.jitter, holes=args.holes, blobs=args.blobs,
                                     shadows=args.shadows, length_error=args.length_error,
                                     scale_error=args.scale_error, occluder=args.occluder,
                                     dynamic_objects=args.dynamic_objects, door=args.door,
                                     colour=args.colour, kitchen=args.kitchen, labels=args.labels,
                                     label_fps=args.label_fps, second=args.second_person,
                                     second_offset=_pair(args.second_offset), seed=args.seed,
                                     dof_set=args.dof_set, video=args.video, centre=args.centre,
                                     sheet=not args.no_sheet, resume=args.resume)
            meta = json.loads((Path(path) / "scene.json").read_text())
            print(f"wrote scene {path} ({n} frames): {meta['source']}")
            for cam, k in meta["frames_out_of_view"].items():
                if k:
                    print(f"warning: the body leaves {cam}'s image in {k} of {n} frames (a joint outside it); "
                          "the rig does not cover this motion there: --radius fit pulls the cameras back"
                          + ("" if args.centre else ", --centre moves its path to the rig's centre"))
            if args.radius == "fit":
                print(f"the cameras stand {meta['options']['radius']:g} m from the rig's centre (--radius fit)")
        elif args.command == "track":
            if args.people and (args.person or args.exclude):
                raise InputError("--people tracks every listed person: give it without --person and --exclude")
            common = dict(preset=args.preset, presets_file=args.presets_file,
                          dof_set=args.dof_set, init=args.init, body=args.body, scale=args.scale,
                          frames=args.frames, fps=args.fps, seed=args.seed, estimate=args.estimate,
                          particles_scale=args.particles_scale, smooth=args.smooth,
                          overlay=args.overlay, resume=args.resume, backend=args.backend,
                          graph=args.graph, learn=args.learn, low_variance=args.low_variance,
                          ignore_blocking=args.no_blocking, environment=args.environment,
                          appearance_refresh=args.appearance_refresh, colour_term=args.colour_term,
                          complete_foreground=args.complete_foreground,
                          proposal=args.proposal, proposal_informs=args.proposal_informs,
                          match_radius=args.match_radius, match_features=args.match_features,
                          joint_motion=not args.successor_poses,
                          score_scale=args.score_scale, informed_scale=args.informed_scale,
                          two_pass=args.two_pass)
            if args.people:
                res = api.track_people(args.dataset, args.out, args.people, **common)
            else:
                res = api.track_dataset(args.dataset, args.out, person=args.person, exclude=tuple(args.exclude),
                                        **common)
            for person, s in (res.items() if args.people else [(None, res)]):
                if person is not None:
                    print(f"person {person}:")
                print(f"tracked {s.frames} frames into {s.out}"
                      + (f" (resumed after {s.resumed_from})" if s.resumed_from else "")
                      + f": {s.seconds_per_frame:.3f} s/frame (median), {s.evaluations_per_frame:,.0f} "
                      f"particle evaluations/frame, {s.flagged} flagged frames"
                      + (f", {s.retried} searched again ({s.recovered} fitted better)" if s.retried else ""))
                if s.two_pass:
                    print(f"two passes: {s.two_pass['backward_frames']} frames taken from the backward pass "
                          f"({s.two_pass['disagreeing_frames']} frames in {s.two_pass['disagreeing_stretches']} "
                          "stretches where the passes disagree); times and evaluations are of both passes")
                if s.modes and (args.graph or args.learn):
                    print("modes: " + ", ".join(f"{m} {100 * v['share']:.1f} % of frames at "
                                                f"{v['seconds_per_frame_mean']:.3f} s/frame" for m, v in s.modes.items()))
                if s.errors:
                    from .evaluate.metrics import ErrorSummary
                    print("joint error vs ground truth: " + ErrorSummary(**s.errors).line())
        elif args.command == "learn":
            g = api.learn_graph(args.poses, args.out, labels=args.labels, graph=args.graph, s=args.snippet,
                                min_move=args.min_move, eps_sn=args.eps_sn, eps_tn=args.eps_tn,
                                frame=args.frame, label_fps=args.label_fps, label_start=args.label_start)
            ctn = sum(1 for _, _, e in g.g.edges(data=True) if e["kind"] == "ctn") // 2
            print(f"wrote {args.out}: {len(g)} vertices from {len(g.sequences)} sequences, {ctn} CTN links")
        elif args.command == "recognize":
            acc = api.recognize(args.graph, args.poses, args.out, labels=args.labels, smoothing=args.smoothing,
                                relax=args.relax, features=args.features, label_fps=args.label_fps, label_start=args.label_start)
            print(f"wrote {Path(args.out) / 'labels.csv'}")
            for s, a in acc.items():
                if a is not None:
                    print(f"stream {s}: frame accuracy {100 * a:.1f} % (report_{s}.md, confusion_{s}.png)")
        elif args.command == "kitchen":
            from .recognize.kitchen import run_kitchen
            summ = run_kitchen(args.root, args.out, train=args.train, engine="dask" if args.scheduler else args.engine,
                               workers=args.workers, scheduler=args.scheduler, relax=args.relax,
                               features=args.features, smoothing=args.smoothing,
                               track={"preset": args.preset, "init": args.init, "environment": args.environment,
                                      "body": "dataset" if args.init == "dataset" else "mean"}
                               if args.track else None)
            for s, v in summ["streams"].items():
                print(f"stream {s}: frame accuracy {100 * v['accuracy']:.1f} % over {v['frames']} frames of "
                      f"{len(summ['sequences'])} test sequences")
            print(f"wrote {Path(args.out) / 'report.md'}")
        elif args.command == "mesh":
            api.export_mesh(args.poses, args.out, args.frame, args.scale)
            print(f"wrote {args.out}")
    except (TorchmocapError, FileNotFoundError) as e:
        print(f"torchmocap {args.command}: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
