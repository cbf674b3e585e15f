"""Camera calibration files: aniposelib/Pose2Sim TOML, caliscope ``camera_array.toml``,
Qualisys ``.qca.txt`` (as exported for Pose2Sim) and OpenCV FileStorage YAML/XML.

:func:`load_cameras` picks the reader from the file name and content.  Every reader raises
:class:`~torchmocap.errors.FormatError` naming the file and the camera/field at fault.
"""
from __future__ import annotations

import re
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..cameras.camera import Camera
from ..errors import FormatError, InputError


def _array(path, value, shape, field):
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise FormatError(path, f"expected numbers of shape {shape}", field=field) from None
    if a.shape != shape:
        raise FormatError(path, f"expected shape {shape}, got {a.shape}", field=field)
    return a


def _camera(path, section: str, **kw) -> Camera:
    try:
        return Camera(**kw)
    except InputError as e:
        raise FormatError(path, str(e), field=section) from None


def _natural_key(s: str):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", s)]


# --- aniposelib / Pose2Sim TOML -------------------------------------------------------------

def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise FormatError(path, f"invalid TOML: {e}") from None


def read_toml_calibration(path: str | Path) -> list[Camera]:
    """aniposelib / Pose2Sim TOML: one table per camera with ``name``, ``size`` [w, h],
    ``matrix`` 3x3, ``distortions`` (4 or 5), ``rotation`` (Rodrigues), ``translation`` (m)."""
    import cv2
    path = Path(path)
    data = _read_toml(path)
    cams = []
    for key, sec in data.items():
        if key == "metadata" or not isinstance(sec, dict):
            continue
        missing = [k for k in ("size", "matrix", "distortions", "rotation", "translation") if k not in sec]
        if missing:
            raise FormatError(path, f"missing {', '.join(missing)}", field=key)
        if sec.get("fisheye", False):
            raise FormatError(path, "fisheye cameras are not supported", field=f"{key}.fisheye")
        size = _array(path, sec["size"], (2,), f"{key}.size")
        rvec = _array(path, sec["rotation"], (3,), f"{key}.rotation")
        dist = np.asarray(sec["distortions"], dtype=float).reshape(-1)
        cams.append(_camera(path, key, name=str(sec.get("name", key)),
                            K=_array(path, sec["matrix"], (3, 3), f"{key}.matrix"), dist=dist,
                            R=cv2.Rodrigues(rvec)[0],
                            t=_array(path, sec["translation"], (3,), f"{key}.translation"),
                            size=(int(size[0]), int(size[1])), meta={"section": key}))
    if not cams:
        raise FormatError(path, "no camera sections found")
    return cams


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return repr(float(v))


def write_toml_calibration(path: str | Path, cameras: list[Camera]) -> None:
    """Write the aniposelib / Pose2Sim TOML that :func:`read_toml_calibration` reads."""
    lines = []
    for i, c in enumerate(cameras):
        sec = c.meta.get("section") or f"cam_{i + 1:02d}"
        lines += [f"[{sec}]", f"name = {_toml_value(c.name)}", f"size = {_toml_value(list(c.size))}",
                  f"matrix = {_toml_value(c.K.tolist())}",
                  f"distortions = {_toml_value(_trim_dist(c.dist, 4))}",
                  f"rotation = {_toml_value(c.rvec.tolist())}",
                  f"translation = {_toml_value(c.t.tolist())}", "fisheye = false", ""]
    lines += ["[metadata]", "adjusted = false", "error = 0.0", ""]
    Path(path).write_text("\n".join(lines))


def _trim_dist(d: np.ndarray, minimum: int) -> list[float]:
    n = len(d)
    while n > minimum and d[n - 1] == 0:
        n -= 1
    return d[:n].tolist()


# --- caliscope camera_array.toml -------------------------------------------------------------

def read_caliscope(path: str | Path) -> list[Camera]:
    """caliscope ``camera_array.toml``: ``[cameras.N]`` with ``size``, ``matrix``,
    ``distortions`` (5), ``rotation`` 3x3 and ``translation`` (world -> camera, m)."""
    path = Path(path)
    data = _read_toml(path)
    if "cameras" not in data or not isinstance(data["cameras"], dict):
        raise FormatError(path, "no [cameras.N] tables found")
    cams = []
    for key in sorted(data["cameras"], key=_natural_key):
        sec = data["cameras"][key]
        f = f"cameras.{key}"
        if sec.get("ignore", False):
            continue
        for k in ("size", "matrix", "distortions", "rotation", "translation"):
            if k not in sec:
                raise FormatError(path, f"missing {k}", field=f)
        size = _array(path, sec["size"], (2,), f"{f}.size")
        cams.append(_camera(path, f, name=f"cam_{sec.get('cam_id', key)}",
                            K=_array(path, sec["matrix"], (3, 3), f"{f}.matrix"),
                            dist=np.asarray(sec["distortions"], dtype=float).reshape(-1),
                            R=_array(path, sec["rotation"], (3, 3), f"{f}.rotation"),
                            t=_array(path, sec["translation"], (3,), f"{f}.translation"),
                            size=(int(size[0]), int(size[1])), meta={"cam_id": sec.get("cam_id", key)}))
    return cams


def write_caliscope(path: str | Path, cameras: list[Camera]) -> None:
    lines = []
    for i, c in enumerate(cameras):
        cid = c.meta.get("cam_id", i)
        lines += [f"[cameras.{cid}]", f"cam_id = {cid}", "rotation_count = 0", "ignore = false",
                  f"size = {_toml_value(list(c.size))}", f"matrix = {_toml_value(c.K.tolist())}",
                  f"distortions = {_toml_value(c.dist[:5].tolist())}",
                  f"translation = {_toml_value(c.t.tolist())}",
                  f"rotation = {_toml_value(c.R.tolist())}", ""]
    Path(path).write_text("\n".join(lines))


# --- Qualisys .qca.txt -----------------------------------------------------------------------

_FLIP_X = np.diag([1.0, -1.0, -1.0])  # Qualisys camera frame (looks along -z, y up) -> OpenCV


def read_qca(path: str | Path, binning_factor: int = 1) -> list[Camera]:
    """Qualisys ``.qca.txt`` XML as used by Pose2Sim.

    ``transform`` gives the camera centre in the world (mm) and, row by row (r11..r33), the
    world -> Qualisys-camera rotation; intrinsics are in 1/64 sub-pixel units relative to the sensor, the
    image is the ``fov_video`` window.  The camera frame is rotated 180 deg about x to the
    OpenCV convention, as Pose2Sim's ``calib_qca_to_toml`` does.
    """
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise FormatError(path, f"invalid XML: {e}", line=e.position[0]) from None
    cams = []
    for i, cam in enumerate(root.findall("cameras/camera")):
        name = cam.get("serial") or f"cam{i + 1}"
        field = f"camera {name}"
        fov, tr, intr = cam.find("fov_video"), cam.find("transform"), cam.find("intrinsic")
        if fov is None or tr is None or intr is None:
            raise FormatError(path, "needs fov_video, transform and intrinsic elements", field=field)

        def num(el, key):
            v = el.get(key)
            try:
                return float(v)
            except (TypeError, ValueError):
                raise FormatError(path, f"attribute {key!r} missing or not a number ({v!r})",
                                  field=field) from None

        left, top = num(fov, "left"), num(fov, "top")
        w = int(round((num(fov, "right") - left + 1) / binning_factor))
        h = int(round((num(fov, "bottom") - top + 1) / binning_factor))
        fu, fv = num(intr, "focalLengthU") / 64 / binning_factor, num(intr, "focalLengthV") / 64 / binning_factor
        cu = num(intr, "centerPointU") / 64 / binning_factor - left
        cv_ = num(intr, "centerPointV") / 64 / binning_factor - top
        K = np.array([[fu, 0, cu], [0, fv, cv_], [0, 0, 1.0]])
        dist = [num(intr, "radialDistortion1"), num(intr, "radialDistortion2"),
                num(intr, "tangentalDistortion1"), num(intr, "tangentalDistortion2"),
                num(intr, "radialDistortion3")]
        Rq = np.array([[num(tr, f"r{a}{b}") for b in (1, 2, 3)] for a in (1, 2, 3)])
        pos = np.array([num(tr, k) for k in ("x", "y", "z")]) / 1000.0
        R = _FLIP_X @ Rq
        cams.append(_camera(path, field, name=name, K=K, dist=dist, R=R, t=-R @ pos, size=(w, h)))
    if not cams:
        raise FormatError(path, "no cameras/camera elements found")
    return sorted(cams, key=lambda c: _natural_key(c.name))


# --- OpenCV FileStorage ----------------------------------------------------------------------

def write_opencv(path: str | Path, cameras: list[Camera]) -> None:
    """OpenCV FileStorage (``.yml``/``.yaml``/``.xml``): ``camera_names`` and per camera
    ``<name>_K``, ``_dist``, ``_R``, ``_t``, ``_size`` nodes."""
    import cv2
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("camera_names", "|".join(c.name for c in cameras))
    for i, c in enumerate(cameras):
        p = f"cam{i}"
        fs.write(p + "_K", c.K)
        fs.write(p + "_dist", c.dist.reshape(1, -1))
        fs.write(p + "_R", c.R)
        fs.write(p + "_t", c.t.reshape(3, 1))
        fs.write(p + "_size", np.array(c.size, dtype=float).reshape(1, 2))
    fs.release()


def read_opencv(path: str | Path) -> list[Camera]:
    import cv2
    path = Path(path)
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except cv2.error as e:
        raise FormatError(path, f"OpenCV cannot parse the file: {e.err}") from None
    if not fs.isOpened():
        raise FormatError(path, "OpenCV cannot open the file")
    names_node = fs.getNode("camera_names")
    if names_node.empty():
        raise FormatError(path, "missing camera_names", field="camera_names")
    names = names_node.string().split("|")
    cams = []
    for i, name in enumerate(names):
        p = f"cam{i}"
        vals = {}
        for k, shape in (("K", (3, 3)), ("dist", None), ("R", (3, 3)), ("t", (3, 1)), ("size", (1, 2))):
            node = fs.getNode(f"{p}_{k}")
            m = None if node.empty() else node.mat()
            if m is None or (shape is not None and m.shape != shape):
                raise FormatError(path, f"missing or malformed matrix (want {shape})", field=f"{p}_{k}")
            vals[k] = m
        cams.append(_camera(path, p, name=name, K=vals["K"], dist=vals["dist"].reshape(-1), R=vals["R"],
                            t=vals["t"].reshape(3), size=tuple(int(v) for v in vals["size"].reshape(2))))
    fs.release()
    return cams


# --- dispatch --------------------------------------------------------------------------------

def load_cameras(path: str | Path) -> list[Camera]:
    """Read any supported calibration file, choosing the format from name and content."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"calibration file {path} not found")
    name = path.name.lower()
    if name.endswith(".qca.txt") or name.endswith(".qca"):
        return read_qca(path)
    if name.endswith((".yml", ".yaml", ".xml")):
        return read_opencv(path)
    if name.endswith(".toml"):
        data = _read_toml(path)
        return read_caliscope(path) if "cameras" in data and isinstance(data["cameras"], dict) \
            else read_toml_calibration(path)
    raise FormatError(path, "unknown calibration format (expected .toml, .qca.txt, .yml/.yaml/.xml)")


def save_cameras(path: str | Path, cameras: list[Camera], fmt: str | None = None) -> None:
    """Write ``cameras``; ``fmt`` is ``toml`` (aniposelib), ``caliscope`` or ``opencv``
    (default from the extension: .toml -> toml, .yml/.yaml/.xml -> opencv)."""
    path = Path(path)
    fmt = fmt or ("opencv" if path.suffix.lower() in (".yml", ".yaml", ".xml") else "toml")
    writers = {"toml": write_toml_calibration, "caliscope": write_caliscope, "opencv": write_opencv}
    if fmt not in writers:
        raise InputError(f"unknown calibration format {fmt!r}; choose from {', '.join(writers)}")
    writers[fmt](path, cameras)
