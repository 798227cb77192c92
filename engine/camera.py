"""Pinhole camera in the OpenCV convention: x right, y down, z forward; pixel centres at integers.

A world point X maps to the camera frame as ``R X + t`` and to the image as
``(fx X_c/Z_c + cx, fy Y_c/Z_c + cy)``; this is the projection P of the
paper's ``r_i(x) = P(A(x_a, x_i, D_p(x_d, u_i)))`` (section 2.2). Lens
distortion is not modelled: undistort frames first (``cv2.undistort``) when a
calibration has significant distortion.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from silpose.kernels.projection import pinhole_project


@dataclass(frozen=True)
class Projection:
    """Image points of world points, their camera depths, and which lie in front of the camera."""

    xy: np.ndarray        # (N, 2) pixels
    depth: np.ndarray     # (N,) camera-frame z, metres
    in_front: np.ndarray  # (N,) bool: depth > near
    jacobian: np.ndarray | None = None  # (N, 2, 3) ∂xy/∂X (world) when asked


@dataclass(frozen=True)
class Camera:
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))
    near: float = 1e-3

    def __post_init__(self):
        for name in ("fx", "fy", "cx", "cy"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"camera {name} must be finite, got {getattr(self, name)}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"camera focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise ValueError(f"camera image size must be positive, got {self.width}x{self.height}")
        R = np.asarray(self.R, dtype=np.float64)
        t = np.asarray(self.t, dtype=np.float64).reshape(-1)
        if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise ValueError("camera R must be a 3x3 rotation matrix")
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise ValueError(f"camera t must be 3 finite numbers, got {t}")
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def look_at(cls, eye, target, *, width: int, height: int, fov_y_deg: float = 50.0,
                up=(0.0, 1.0, 0.0)) -> "Camera":
        """A camera at ``eye`` looking at ``target`` with square pixels and a centred principal point.

        Examples
        --------
        >>> cam = Camera.look_at((0, 1.0, 4.0), (0, 1.0, 0), width=640, height=480, fov_y_deg=50)
        >>> [round(float(v), 1) for v in cam.project([[0, 1.0, 0]]).xy[0]]   # the target: the centre
        [319.5, 239.5]
        """
        eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
        if not 0 < fov_y_deg < 180:
            raise ValueError(f"fov_y_deg must be in (0, 180), got {fov_y_deg}")
        forward = target - eye
        if np.linalg.norm(forward) == 0:
            raise ValueError("look_at needs eye and target to differ")
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, up)
        if np.linalg.norm(right) < 1e-9:
            raise ValueError("look_at: the up vector is parallel to the viewing direction")
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        R = np.stack([right, down, forward])
        f = 0.5 * height / np.tan(np.radians(fov_y_deg) / 2)
        return cls(f, f, (width - 1) / 2, (height - 1) / 2, width, height, R, -R @ eye)

    @classmethod
    def from_opencv(cls, K, width: int, height: int, rvec=None, tvec=None) -> "Camera":
        """From an OpenCV calibration: intrinsic matrix K and optional Rodrigues ``rvec``/``tvec``."""
        import cv2

        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"K must be 3x3, got shape {K.shape}")
        R = np.eye(3) if rvec is None else cv2.Rodrigues(np.asarray(rvec, np.float64).reshape(3))[0]
        t = np.zeros(3) if tvec is None else np.asarray(tvec, np.float64).reshape(3)
        return cls(K[0, 0], K[1, 1], K[0, 2], K[1, 2], width, height, R, t)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    @property
    def center(self) -> np.ndarray:
        """Camera position in the world."""
        return -self.R.T @ self.t

    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    # ------------------------------------------------------------------ projection
    def project(self, points, *, jacobian: bool = False) -> Projection:
        """Project world points (N, 3); with ``jacobian`` also ∂xy/∂X, (N, 2, 3).

        Points at or behind the near plane are reported in ``in_front`` (False)
        and have zero Jacobian rows; their ``xy`` is the pinhole projection
        through the centre (mirrored), kept only for near-plane clipping.
        """
        xy, z, J = pinhole_project(points, self.fx, self.fy, self.cx, self.cy, self.R, self.t,
                                   near=self.near, jacobian=jacobian)
        front = z > self.near
        return Projection(xy, z, front, J)

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict:
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy, "width": self.width,
                "height": self.height, "R": self.R.tolist(), "t": self.t.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "Camera":
        """From :meth:`to_dict`'s keys, or OpenCV-style ``{"K": 3x3, "width", "height", "rvec"?, "tvec"?}``.

        Every field is checked for its type and shape first: a bad one is a
        ``ValueError`` that names it (``camera R must be 3x3 numbers, got 'identity'``).

        Examples
        --------
        >>> cam = Camera.from_dict({"fx": 500, "fy": 500, "cx": 319.5, "cy": 239.5,
        ...                         "width": 640, "height": 480})
        >>> float(cam.fx), cam.width
        (500.0, 640)
        """
        if not isinstance(d, dict):
            raise ValueError("camera JSON must be an object")

        def get(key):
            if key not in d:
                raise ValueError(f"camera JSON lacks the key {key!r}")
            return d[key]

        def numbers(key, shape, default=None):
            value = get(key) if default is None else d.get(key, default)
            try:
                a = np.asarray(value, dtype=np.float64)
            except (TypeError, ValueError):  # a string, or ragged rows
                a = None
            if a is None or (a.shape != shape and (len(shape) != 1 or a.size != shape[0])):
                what = "a number" if not shape else f"{'x'.join(map(str, shape))} numbers"
                raise ValueError(f"camera {key} must be {what}, got {value!r}"[:200])
            return a.reshape(shape)

        def whole(key):
            value = get(key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or value != int(value):
                raise ValueError(f"camera {key} must be a whole number, got {value!r}"[:200])
            return int(value)

        if "K" in d:
            rvec, tvec = (None if d.get(k) is None else numbers(k, (3,)) for k in ("rvec", "tvec"))
            return cls.from_opencv(numbers("K", (3, 3)), whole("width"), whole("height"), rvec, tvec)
        fx, fy, cx, cy = (float(numbers(k, ())) for k in ("fx", "fy", "cx", "cy"))
        return cls(fx, fy, cx, cy, whole("width"), whole("height"), numbers("R", (3, 3), np.eye(3)),
                   numbers("t", (3,), np.zeros(3)))

    def save(self, path) -> None:
        with open(path, "w") as fh:
            json.dump(self.to_dict(), fh, indent=2)

    @classmethod
    def load(cls, path) -> "Camera":
        try:
            with open(path) as fh:
                data = json.load(fh)
        except json.JSONDecodeError as exc:
            raise ValueError(f"camera file {path} is not valid JSON ({exc.msg}, line {exc.lineno})") from None
        return cls.from_dict(data)


def raster_groups(cameras) -> list[list[int]]:
    """The indices of ``cameras`` grouped by image size and near plane: the views that can share
    one batched rasterisation (:func:`~silpose.engine.render.rasterize_views`, the fits' batches).

    Examples
    --------
    >>> cams = [Camera.look_at((0, 1, 4), (0, 1, 0), width=w, height=24) for w in (32, 40, 32)]
    >>> raster_groups(cams)
    [[0, 2], [1]]
    """
    groups: dict = {}
    for v, cam in enumerate(cameras):
        groups.setdefault((cam.shape, cam.near), []).append(v)
    return list(groups.values())
