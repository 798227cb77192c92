"""The capture room of the motion-capture source: cameras, background, shadow, a second object.

A ring of calibrated cameras like HumanEva-II's (:func:`ring_cameras`: the
corners of a square capture area, about 2 m high, looking at its centre), a
room seen through each (:func:`photo_room`: the floor y = 0 and four walls
textured with photographs that scikit-image ships, a garage scene on the walls
and gravel on the floor), the soft shadow the subject casts on the floor
(:func:`cast_shadow`) and a ball rolling past (:func:`draw_ball`).
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from silpose.engine import BodyModel, Camera

__all__ = ["ring_cameras", "photo_room", "cast_shadow", "draw_ball", "floor_mask"]

_WALL_PHOTO = "motorcycle_left.png"    # a garage, 741×500
_FLOOR_PHOTO = "gravel.png"            # grey, 512×512
_WALL_SPAN = (4.0, 2.7)                # metres the wall photograph covers (it repeats, mirrored)
_FLOOR_SPAN = 1.2                      # metres one floor tile covers
_LIGHT = np.array([0.35, -1.0, 0.25])  # direction the light travels
_SHADOW_DEPTH, _SHADOW_BLUR = 0.35, 7.0


def ring_cameras(n: int, centre=(0.0, 0.0), *, half_size: float = 2.0, eye_height: float = 2.0,
                 look_height: float = 1.0, fov_y_deg: float = 60.0, width: int = 640,
                 height: int = 480) -> list[Camera]:
    """``n`` cameras on the circle through the corners of a square capture area, looking at its centre.

    The first stands at the corner ``centre + (half_size, half_size)`` (x, z);
    the others follow at equal angles (for ``n = 4``, the four corners of a
    ``2 half_size`` square, HumanEva-II's layout).

    Examples
    --------
    >>> cams = ring_cameras(4)
    >>> [tuple(round(float(v), 2) for v in c.center) for c in cams][:2]
    [(2.0, 2.0, 2.0), (-2.0, 2.0, 2.0)]
    """
    cx, cz = centre
    radius = math.sqrt(2) * half_size
    cams = []
    for k in range(n):
        a = math.pi / 4 + 2 * math.pi * k / n
        eye = (cx + radius * math.cos(a), eye_height, cz + radius * math.sin(a))
        cams.append(Camera.look_at(eye, (cx, look_height, cz), width=width, height=height, fov_y_deg=fov_y_deg))
    return cams


def _photo(name: str) -> np.ndarray:
    import skimage

    image = cv2.imread(str(Path(skimage.__file__).parent / "data" / name), cv2.IMREAD_COLOR)
    if image is None:
        raise FileNotFoundError(f"scikit-image's {name} is not installed")
    return image


def _rays(camera: Camera) -> np.ndarray:
    """(H, W, 3) world directions of the pixels' rays."""
    h, w = camera.shape
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    rays = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u, float)], -1)
    return rays @ camera.R


def floor_mask(camera: Camera, centre, room: float) -> np.ndarray:
    """bool (H, W): the pixels that see the floor before a wall of the room."""
    return _hits(camera, centre, room)[0]


def _hits(camera: Camera, centre, room: float):
    rays, c = _rays(camera), camera.center
    lo = np.array([centre[0] - room, centre[1] - room])
    hi = np.array([centre[0] + room, centre[1] + room])
    d = rays[..., [0, 2]]
    with np.errstate(divide="ignore", invalid="ignore"):
        s_wall = np.min(np.where(d > 0, (hi - c[[0, 2]]) / d, (lo - c[[0, 2]]) / d), axis=-1)
        s_floor = np.where(rays[..., 1] < 0, -c[1] / rays[..., 1], np.inf)
    floor = s_floor < s_wall
    s = np.where(floor, s_floor, s_wall)[..., None]
    return floor, c + s * rays, lo, hi


def _mirror(t: np.ndarray, n: int) -> np.ndarray:
    """Texture coordinates ``t`` (pixels) repeated by mirroring into [0, n)."""
    t = np.mod(t, 2 * n)
    return np.where(t < n, t, 2 * n - 1 - t).astype(np.float32)


def photo_room(camera: Camera, centre=(0.0, 0.0), room: float = 4.0) -> np.ndarray:
    """The empty room through ``camera``, BGR uint8: a square of walls ``room`` m from ``centre``.

    The walls carry scikit-image's garage photograph (mirrored where it
    repeats, a different stretch on every wall), the floor its gravel, tinted.
    """
    floor, p, lo, hi = _hits(camera, centre, room)
    wall_img, floor_img = _photo(_WALL_PHOTO), _photo(_FLOOR_PHOTO)
    H, W = wall_img.shape[:2]
    # along-wall coordinate: the perimeter walked anticlockwise, so the walls differ
    on_x = np.minimum(np.abs(p[..., 0] - lo[0]), np.abs(p[..., 0] - hi[0])) < 1e-6
    along = np.where(on_x, p[..., 2] + np.where(p[..., 0] > centre[0], 0.0, 2 * room + 1.3),
                     p[..., 0] + np.where(p[..., 2] > centre[1], 4 * room + 0.7, 6 * room + 2.1))
    wall = cv2.remap(wall_img, _mirror(along * W / _WALL_SPAN[0], W),
                     _mirror((_WALL_SPAN[1] - p[..., 1]) * H / _WALL_SPAN[1], H), cv2.INTER_LINEAR)
    n = floor_img.shape[0]
    ground = cv2.remap(floor_img, _mirror(p[..., 0] * n / _FLOOR_SPAN, n), _mirror(p[..., 2] * n / _FLOOR_SPAN, n),
                       cv2.INTER_LINEAR).astype(np.float32) * np.array([0.8, 0.85, 0.95], np.float32)
    return np.where(floor[..., None], np.clip(ground, 0, 255).astype(np.uint8), wall)


def cast_shadow(image: np.ndarray, model: BodyModel, params, camera: Camera, floor: np.ndarray) -> np.ndarray:
    """``image`` darkened where the body's shadow falls on the floor (soft-edged), float32.

    Every part's nodes are cast along the light onto y = 0, filled as the
    convex hull of their image, blurred, and the floor pixels under them dimmed.
    """
    verts = model.mesh(params).vertices
    d = _LIGHT / np.linalg.norm(_LIGHT)
    ground = verts - (verts[:, 1] / d[1])[:, None] * d
    proj = camera.project(ground)
    mask = np.zeros(camera.shape, np.float32)
    for part in range(len(model.parts)):
        sel = (model.vertex_part == part) & proj.in_front
        if sel.sum() >= 3:
            hull = cv2.convexHull(np.round(proj.xy[sel]).astype(np.int32))
            cv2.fillConvexPoly(mask, hull, 1.0, cv2.LINE_AA)
    mask = cv2.GaussianBlur(mask, (0, 0), _SHADOW_BLUR) * floor
    return image.astype(np.float32) * (1 - _SHADOW_DEPTH * mask)[..., None]


def draw_ball(image: np.ndarray, camera: Camera, centre, radius: float, colour=(70, 150, 210)) -> np.ndarray:
    """``image`` with a shaded ball of ``radius`` m at world ``centre`` drawn over it (in place)."""
    proj = camera.project(np.asarray(centre, float)[None])
    if not proj.in_front[0]:
        return image
    r = camera.fy * radius / proj.depth[0]
    x, y = proj.xy[0]
    h, w = image.shape[:2]
    yy, xx = np.ogrid[:h, :w]
    d2 = ((xx - x) ** 2 + (yy - y) ** 2) / max(r, 1e-6) ** 2
    inside = d2 < 1
    shade = 0.45 + 0.55 * np.sqrt(np.clip(1 - d2, 0, 1))
    image[inside] = (np.asarray(colour, np.float32) * shade[..., None])[inside]
    return image
