"""Multi-camera calibration files: read, write, re-orient the world, undo lens distortion.

Formats read by :func:`load_calibration` (chosen by the file's extension):

- ``.toml``: the format shared by anipose, Pose2Sim and Sports2D, one table per
  camera with ``name``, ``size`` [w, h], ``matrix`` 3x3, ``distortions``,
  ``rotation`` (Rodrigues vector), ``translation`` and optionally ``fisheye``;
  a ``[metadata]`` table is ignored.
- ``.yml``/``.yaml``/``.xml``/``.json`` as written by ``cv2.FileStorage``: keys
  ``K``/``camera_matrix``, ``dist``/``distortion_coefficients``, ``rvec`` or
  ``R`` (3x3, or 3 numbers read as Rodrigues), ``tvec``/``T``,
  ``image_width``/``image_height`` or ``size``; one camera at the top level, or
  one map per camera (``cam_0: {K: ...}``).
- ``.json``: also a list of this project's camera JSONs (:meth:`Camera.to_dict`),
  or an object mapping names to them.

Every camera maps world points as ``R X + t`` (OpenCV, world to camera), in the
file's length unit; :func:`align_world` turns that world into silpose's (metres,
y up, floor at y = 0). Lens distortion is kept as OpenCV coefficients beside the
pinhole :class:`Camera`, which models none; :class:`Undistorter` removes it from
frames so that the camera fits them (the projection P of the paper's eq. 1).
"""

from __future__ import annotations

import json
import os
import re
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from silpose.errors import UserError

from .camera import Camera

_ALIASES = {"matrix": ("matrix", "K", "camera_matrix"),
            "distortions": ("distortions", "dist", "distortion_coefficients", "D"),
            "rotation": ("rotation", "rvec", "R"), "translation": ("translation", "tvec", "T", "t")}
_SIZES = (("image_width", "image_height"), ("width", "height"))
_UP = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}


@dataclass(frozen=True)
class CalibratedView:
    """One calibrated camera: its name, pinhole camera and lens distortion.

    ``distortion`` holds OpenCV coefficients ``(k1, k2, p1, p2[, k3, ...])``, or
    ``(k1, k2, k3, k4)`` of ``cv2.fisheye`` when ``fisheye``; empty or all zero
    means none.
    """

    name: str
    camera: Camera
    distortion: np.ndarray = field(default_factory=lambda: np.zeros(0))
    fisheye: bool = False


def load_calibration(path) -> list[CalibratedView]:
    """The cameras of a calibration file, in the file's order, with their names.

    Raises :class:`~silpose.errors.UserError` naming the file, the camera and the
    field for a missing, unreadable or malformed file or field.

    Examples
    --------
    >>> import os, tempfile
    >>> from silpose.engine import Camera, load_calibration, save_calibration
    >>> from silpose.engine.calibration import CalibratedView
    >>> cam = Camera.look_at((0, 1, 3), (0, 1, 0), width=64, height=48)
    >>> path = os.path.join(tempfile.mkdtemp(), "calib.toml")
    >>> save_calibration(path, [CalibratedView("front", cam)])
    >>> [(v.name, v.camera.width) for v in load_calibration(path)]
    [('front', 64)]
    """
    where = os.fspath(path)
    entries = _camera_entries(_read(where), where)
    views = [_view(entry, key, f"{where}: camera {key!r}") for key, entry in entries]
    names = [v.name for v in views]
    if len(set(names)) < len(names):
        raise UserError(f"{where}: camera names repeat: {names}")
    return views


def save_calibration(path, views) -> None:
    """Write cameras (:class:`CalibratedView`, or bare :class:`Camera` named ``cam_<i>``) as TOML.

    The file reads back with :func:`load_calibration`, anipose and Pose2Sim;
    translations are in metres.
    """
    views = [v if isinstance(v, CalibratedView) else CalibratedView(f"cam_{i}", v)
             for i, v in enumerate(views)]
    if len({v.name for v in views}) < len(views):
        raise UserError(f"views must have distinct names, got {[v.name for v in views]}", param="views")
    text = []
    for v in views:
        c = v.camera
        dist = v.distortion if v.distortion.size else np.zeros(4 if v.fisheye else 5)
        table = v.name if re.fullmatch(r"[A-Za-z0-9_-]+", v.name) else json.dumps(v.name)
        text += [f"[{table}]", f"name = {json.dumps(v.name)}", f"size = [{c.width}, {c.height}]",
                 "matrix = [" + ", ".join(_toml_numbers(row) for row in c.K) + "]",
                 f"distortions = {_toml_numbers(dist)}", f"rotation = {_toml_numbers(cv2.Rodrigues(c.R)[0])}",
                 f"translation = {_toml_numbers(c.t)}", f"fisheye = {str(v.fisheye).lower()}", ""]
    text += ["[metadata]", "adjusted = false", "error = 0.0", ""]
    try:
        Path(path).write_text("\n".join(text))
    except OSError as exc:
        raise UserError(f"{os.fspath(path)}: cannot write ({exc.strerror or exc})") from None


def _toml_numbers(values) -> str:
    return "[" + ", ".join(repr(float(x)) for x in np.ravel(values)) + "]"


def match_views(views, names) -> list[CalibratedView]:
    """The view for each of ``names`` (video file stems, say), by name or else by the file's order.

    A name picks the view called so, else the view with the longest name it
    contains (``walk_cam10`` picks ``cam10`` over ``cam1``). When no name
    matches and there are as many names as views, the views go in file order.

    Examples
    --------
    >>> from silpose.engine import Camera
    >>> from silpose.engine.calibration import CalibratedView, match_views
    >>> views = [CalibratedView(n, Camera(50, 50, 32, 24, 64, 48)) for n in ("cam1", "cam10")]
    >>> [v.name for v in match_views(views, ["walk_cam10", "walk_cam1"])]
    ['cam10', 'cam1']
    """
    by_name = {v.name: v for v in views}
    contained = lambda n: max((v for v in views if v.name in n), key=lambda v: len(v.name), default=None)
    picked = [by_name.get(n) or contained(n) for n in names]
    if not any(picked) and len(names) == len(views):
        return list(views)
    missing = [n for n, v in zip(names, picked) if v is None]
    if missing:
        raise UserError(f"no camera in the calibration matches {missing} (cameras: {list(by_name)})",
                        param="names")
    if len({v.name for v in picked}) < len(picked):
        raise UserError(f"names {list(names)} pick cameras {[v.name for v in picked]}: one camera each",
                        param="names")
    return picked


def align_world(views, up="y", *, floor: float = 0.0, unit: float = 1.0) -> list[CalibratedView]:
    """Move the cameras of a world with up axis ``up`` into silpose's world: y up, floor y = 0, metres.

    ``up`` is ``"x"``, ``"y"``, ``"z"`` with an optional sign, or 3 numbers;
    ``floor`` is the floor's height along ``up`` and ``unit`` the metres per file
    unit (0.001 for millimetres). The world turns by the smallest rotation that
    takes ``up`` to +y (a half turn about x for ``"-y"``).

    Examples
    --------
    >>> from silpose.engine import Camera
    >>> from silpose.engine.calibration import CalibratedView, align_world
    >>> cam = Camera.look_at((0, -3000, 1500), (0, 0, 1000), width=64, height=48, up=(0, 0, 1))
    >>> [view] = align_world([CalibratedView("a", cam)], "z", unit=0.001)
    >>> [round(float(x), 6) for x in view.camera.center]
    [0.0, 1.5, 3.0]
    """
    u = _up_vector(up)
    axis = np.cross(u, (0.0, 1.0, 0.0))
    s, c = np.linalg.norm(axis), u[1]
    Q = (np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])) if s < 1e-12 else \
        cv2.Rodrigues(axis / s * np.arctan2(s, c))[0]
    if not (np.isfinite(floor) and np.isfinite(unit) and unit > 0):
        raise UserError(f"floor must be finite and unit > 0, got floor={floor}, unit={unit}", param="unit")
    return [replace(v, camera=replace(v.camera, R=v.camera.R @ Q.T,
                                      t=unit * (v.camera.t + floor * v.camera.R @ u))) for v in views]


class Undistorter:
    """Undo a view's lens distortion on its frames, keeping its intrinsics K.

    The remap tables are built once here; each call is one ``cv2.remap``
    (bilinear at cv2's 1/32 px steps; pixels from outside the frame are 0). Without distortion a call
    returns the frame itself. The result fits ``view.camera``.

    Examples
    --------
    >>> import numpy as np
    >>> from silpose.engine import Camera
    >>> from silpose.engine.calibration import CalibratedView, Undistorter
    >>> view = CalibratedView("a", Camera(60, 60, 31.5, 23.5, 64, 48), np.array([-0.2, 0.05, 0, 0]))
    >>> int(Undistorter(view)(np.full((48, 64), 255, np.uint8))[23, 31])
    255
    """

    def __init__(self, view: CalibratedView):
        cam = view.camera
        self.name, self.shape = view.name, cam.shape
        #: the remap tables (x, y): where in the distorted frame each pixel is read; None without distortion
        self.maps = None
        if np.any(view.distortion):
            build = cv2.fisheye.initUndistortRectifyMap if view.fisheye else cv2.initUndistortRectifyMap
            self.maps = build(cam.K, view.distortion, np.eye(3), cam.K, (cam.width, cam.height), cv2.CV_32FC1)

    def __call__(self, frame: np.ndarray) -> np.ndarray:
        if frame.shape[:2] != self.shape:
            raise UserError(f"view {self.name!r}: frame is {frame.shape[1]}x{frame.shape[0]} but its "
                            f"calibration is {self.shape[1]}x{self.shape[0]}", param="frames")
        return frame if self.maps is None else cv2.remap(frame, *self.maps, cv2.INTER_LINEAR)


# ---------------------------------------------------------------------- reading
def _read(where: str):
    """The file as plain Python (dicts, lists, numbers, strings; OpenCV matrices as nested lists)."""
    ext = Path(where).suffix.lower()
    try:
        if ext == ".toml":
            return tomllib.loads(Path(where).read_text())
        if ext == ".json":
            return _plain(json.loads(Path(where).read_text()))
        if ext in (".yml", ".yaml", ".xml"):
            Path(where).read_bytes()  # a missing or unreadable file says so, as for the other formats
            storage = cv2.FileStorage(where, cv2.FILE_STORAGE_READ)
            if not storage.isOpened():
                raise cv2.error()
            return _plain(_node(storage.root()))
    except OSError as exc:
        raise UserError(f"{where}: cannot read ({exc.strerror or exc})") from None
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"{where}: not valid {ext[1:].upper()} ({str(exc).splitlines()[0]})") from None
    except (cv2.error, SystemError):  # cv2 raises either on a malformed file
        raise UserError(f"{where}: not a valid OpenCV FileStorage {ext[1:].upper()} file") from None
    raise UserError(f"{where}: unknown calibration format {ext!r} (expected .toml, .yml, .yaml, .xml, .json)")


def _node(node):
    """A cv2.FileNode as Python values."""
    if node.isMap():
        return {key: _node(node.getNode(key)) for key in node.keys()}
    if node.isSeq():
        return [_node(node.at(i)) for i in range(node.size())]
    return node.string() if node.isString() else node.real() if node.isReal() or node.isInt() else None


def _plain(tree):
    """OpenCV matrix objects (``{rows, cols, data}`` or ``{sizes, data}``) as nested lists."""
    if isinstance(tree, list):
        return [_plain(x) for x in tree]
    if not isinstance(tree, dict):
        return tree
    if "data" in tree and ({"rows", "cols"} <= tree.keys() or "sizes" in tree):
        shape = (tree["rows"], tree["cols"]) if "rows" in tree else tree["sizes"]
        try:
            return np.reshape(np.asarray(tree["data"], dtype=np.float64), np.asarray(shape, int)).tolist()
        except (ValueError, TypeError):
            return tree["data"]  # the field's own check reports it
    return {key: _plain(value) for key, value in tree.items()}


def _camera_entries(tree, where: str) -> list[tuple[str, dict]]:
    if isinstance(tree, list):
        entries = [(str(e.get("name", f"cam_{i}")) if isinstance(e, dict) else f"cam_{i}", e)
                   for i, e in enumerate(tree)]
    elif isinstance(tree, dict) and any(k in tree for k in _ALIASES["matrix"] + ("fx",)):
        entries = [(str(tree.get("name", Path(where).stem)), tree)]
    elif isinstance(tree, dict):
        entries = [(key, e) for key, e in tree.items() if isinstance(e, dict) and key != "metadata"]
    else:
        entries = []
    if not entries:
        raise UserError(f"{where}: no cameras found (expected one table or map per camera, or a list)")
    for key, entry in entries:
        if not isinstance(entry, dict):
            raise UserError(f"{where}: camera {key!r} must be a table of fields, got {type(entry).__name__}")
    return entries


def _view(entry: dict, key: str, where: str) -> CalibratedView:
    if _key(entry, "matrix") or "fx" not in entry:
        K = _field(entry, "matrix", where, (3, 3))
        if not np.allclose(K[[0, 1, 2, 2, 2], [1, 0, 0, 1, 2]], (0, 0, 0, 0, 1), rtol=0, atol=1e-9):
            raise UserError(f"{where}: {_key(entry, 'matrix')!r} must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], "
                            f"got {K.tolist()}")
    else:
        fx, fy, cx, cy = (_field(entry, k, where, ()) for k in ("fx", "fy", "cx", "cy"))
        K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    pair = next((p for p in _SIZES if p[0] in entry), None)
    size = (_field(entry, "size", where, (2,)) if pair is None
            else np.array([_field(entry, k, where, ()) for k in pair]))
    if np.any(size < 1) or np.any(size != np.round(size)):
        raise UserError(f"{where}: image size must be 2 whole numbers >= 1, got {size.tolist()}")
    fisheye = entry.get("fisheye", False) in (True, "true")
    dist = _field(entry, "distortions", where, None, default=np.zeros(0)).reshape(-1)
    if dist.size not in ((0, 4) if fisheye else (0, 4, 5, 8, 12, 14)):
        raise UserError(f"{where}: 'distortions' must have {'4' if fisheye else '4, 5, 8, 12 or 14'} "
                        f"coefficients, got {dist.size}")
    rotation = _field(entry, "rotation", where, None)
    if rotation.size == 3:
        R = cv2.Rodrigues(rotation.reshape(3, 1))[0]
    elif rotation.shape == (3, 3) and np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-4) \
            and np.linalg.det(rotation) > 0:
        U, _, Vt = np.linalg.svd(rotation)
        R = U @ Vt  # the nearest rotation, so that rounding in the file does not matter
    else:
        raise UserError(f"{where}: {_key(entry, 'rotation')!r} must be 3 numbers (Rodrigues) or a 3x3 "
                        f"rotation matrix, got {rotation.tolist()}")
    t = _field(entry, "translation", where, (3,))
    try:
        camera = Camera(K[0, 0], K[1, 1], K[0, 2], K[1, 2], int(size[0]), int(size[1]), R, t)
    except ValueError as exc:
        raise UserError(f"{where}: {exc}") from None
    return CalibratedView(str(entry.get("name", key)), camera, dist, fisheye)


def _field(entry: dict, name: str, where: str, shape, default=None) -> np.ndarray:
    """Field ``name`` (or an alias) as finite float64 numbers of ``shape`` (None: 3 or 3x3 or any vector)."""
    key = _key(entry, name)
    if key is None:
        if default is not None:
            return default
        keys = _ALIASES.get(name, (name,))
        also = f" (or {', '.join(repr(k) for k in keys[1:])})" if len(keys) > 1 else ""
        raise UserError(f"{where} lacks {name!r}{also}")
    try:
        value = np.asarray(entry[key], dtype=np.float64)
    except (ValueError, TypeError):
        raise UserError(f"{where}: {key!r} must be numbers in a regular array, got {entry[key]!r}") from None
    if not np.all(np.isfinite(value)):
        raise UserError(f"{where}: {key!r} must be finite numbers, got {value.tolist()}")
    if shape is not None and value.shape != shape and not (len(shape) == 1 and value.size == shape[0]):
        raise UserError(f"{where}: {key!r} must be {'x'.join(map(str, shape)) or 'one number'}, "
                        f"got shape {value.shape}")
    return value.reshape(shape) if shape is not None else value


def _key(entry: dict, name: str) -> str | None:
    """The key under which ``entry`` holds field ``name``, if any."""
    return next((k for k in _ALIASES.get(name, (name,)) if k in entry), None)


def _up_vector(up) -> np.ndarray:
    if isinstance(up, str) and up.lstrip("+-").lower() in _UP and len(up) <= 2:
        u = np.array(_UP[up.lstrip("+-").lower()], float) * (-1 if up.startswith("-") else 1)
    else:
        try:
            u = np.asarray(up, dtype=np.float64).reshape(3)
        except (ValueError, TypeError):
            u = np.zeros(3)
    if not np.all(np.isfinite(u)) or np.linalg.norm(u) == 0:
        raise UserError(f"up must be x, y, z, -x, -y, -z or 3 numbers, got {up!r}", param="up")
    return u / np.linalg.norm(u)
