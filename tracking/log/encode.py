"""Protobuf encoders of the run log's Foxglove messages (images, calibration, annotations,
scene, transforms).

Pure functions of a frame's data and its log time ``t`` (ns), each returning the
serialised message; the writer thread calls them.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any, Sequence

import numpy as np

from .schema import CAMERA_FRAME, Annotations, Calibration, Ellipsoid, Joint, protobuf_classes

__all__ = ["FLOOR_FRAME", "annotations_message", "calibration_message", "image_message", "quaternion", "scene_message",
           "transforms_message"]

#: A frame with z up and the floor (world y = 0) at z = 0: world's parent, for 3D views.
FLOOR_FRAME = "floor"
_Y_UP_TO_Z_UP = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])  # +90° about x
#: RGBA of the annotations: model joints, bones, outline, observed outline, status text and its box.
ANNOTATION_COLOURS = {"joints": (1.0, 0.0, 0.0, 1.0), "bones": (1.0, 0.5, 0.0, 1.0),
                      "contours": (1.0, 1.0, 0.0, 1.0), "observed": (1.0, 0.0, 1.0, 1.0),
                      "text": (1.0, 1.0, 1.0, 1.0), "text_background": (0.0, 0.0, 0.0, 0.6)}


@lru_cache(maxsize=1)
def _classes() -> dict:
    return protobuf_classes()


def quaternion(rot: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion ``(x, y, z, w)`` of a 3×3 rotation matrix (Shepperd's method)."""
    m = np.asarray(rot, dtype=np.float64)
    t = np.trace(m)
    if t > 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4)
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = (s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s)
    elif m[1, 1] >= m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = ((m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s)
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = ((m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s)
    q = np.asarray(q) / np.linalg.norm(q)
    return tuple(float(v) for v in q)



def image_message(t: int, img: np.ndarray, fmt: str, *, frame_id: str = CAMERA_FRAME,
                  jpeg_quality: int = 90) -> bytes:
    """A ``foxglove.CompressedImage`` of the camera ``frame_id``: a bool mask as PNG, a BGR
    picture as JPEG."""
    import cv2

    if fmt == "png":
        ok, buf = cv2.imencode(".png", img.astype(np.uint8) * 255)
    else:
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
    if not ok:
        raise ValueError(f"cannot encode a {img.shape} image as {fmt}")
    msg = _classes()["foxglove.CompressedImage"](
        frame_id=frame_id, data=buf.tobytes(), format=fmt)
    msg.timestamp.FromNanoseconds(t)
    return msg.SerializeToString()


def calibration_message(t: int, cal: Calibration) -> bytes:
    """A ``foxglove.CameraCalibration``: K, the identity rectification R, P = K [I | 0], D."""
    msg = _classes()["foxglove.CameraCalibration"](
        frame_id=cal.frame_id, width=int(cal.width), height=int(cal.height),
        distortion_model=cal.distortion_model, D=list(cal.D), K=cal.K.ravel().tolist(),
        R=np.eye(3).ravel().tolist(), P=cal.P.ravel().tolist())
    msg.timestamp.FromNanoseconds(t)
    return msg.SerializeToString()


def annotations_message(t: int, ann: Annotations) -> bytes:
    """A ``foxglove.ImageAnnotations``: the joints as POINTS, the bones as a LINE_LIST, each
    outline as a LINE_LOOP and the status as text, all stamped ``t`` (the image's stamp).

    Foxglove puts the origin at the top-left corner of the top-left pixel, so every
    point moves by half a pixel from the OpenCV convention of :class:`Annotations`.
    """
    from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation

    msg = _classes()["foxglove.ImageAnnotations"]()

    def add(kind: int, points: np.ndarray, colour: str, thickness: float) -> None:
        item = msg.points.add(type=kind, thickness=thickness)
        item.timestamp.FromNanoseconds(t)
        for x, y in np.asarray(points, dtype=np.float64).reshape(-1, 2) + 0.5:
            item.points.add(x=float(x), y=float(y))
        _set_colour(item.outline_color, ANNOTATION_COLOURS[colour])
        if kind == PointsAnnotation.POINTS:
            _set_colour(item.fill_color, ANNOTATION_COLOURS[colour])

    for c in ann.observed:
        add(PointsAnnotation.LINE_LOOP, c, "observed", 1.0)
    for c in ann.contours:
        add(PointsAnnotation.LINE_LOOP, c, "contours", 2.0)
    if len(ann.bones):
        add(PointsAnnotation.LINE_LIST, ann.bones, "bones", 2.0)
    if len(ann.joints):
        add(PointsAnnotation.POINTS, ann.joints, "joints", 6.0)
    if ann.text:
        text = msg.texts.add(text=ann.text, font_size=14.0)
        text.timestamp.FromNanoseconds(t)
        text.position.x, text.position.y = 6.0, 18.0
        _set_colour(text.text_color, ANNOTATION_COLOURS["text"])
        _set_colour(text.background_color, ANNOTATION_COLOURS["text_background"])
    return msg.SerializeToString()


def scene_message(t: int, parts: Sequence[Ellipsoid]) -> bytes:
    """A ``foxglove.SceneUpdate``: one entity ``body``, an ellipsoid per part, in ``world``."""
    from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity

    entity = SceneEntity(frame_id="world", id="body")
    entity.timestamp.FromNanoseconds(t)
    for p in parts:
        sphere = entity.spheres.add()
        _set_pose(sphere.pose, p.pose)
        sx, sy, sz = (2.0 * float(a) for a in p.semi_axes)
        sphere.size.x, sphere.size.y, sphere.size.z = sx, sy, sz
        r, g, b, a = (float(c) for c in p.colour)
        sphere.color.r, sphere.color.g, sphere.color.b, sphere.color.a = r, g, b, a
        entity.metadata.add(key=f"part{len(entity.spheres) - 1}", value=p.name)
    return _classes()["foxglove.SceneUpdate"](entities=[entity]).SerializeToString()


def transforms_message(t: int, joints: Sequence[Joint], cameras: Sequence[Calibration] = ()) -> bytes:
    """A ``foxglove.FrameTransforms``: each joint relative to its parent (the root's to
    ``world``); with cameras, each camera's frame (its ``frame_id``) relative to ``world``
    and ``world`` relative to :data:`FLOOR_FRAME`."""
    world = {j.name: np.asarray(j.pose, dtype=np.float64) for j in joints}
    msg = _classes()["foxglove.FrameTransforms"]()

    def add(parent: str, child: str, rel: np.ndarray) -> None:
        tf = msg.transforms.add(parent_frame_id=parent, child_frame_id=child)
        tf.timestamp.FromNanoseconds(t)
        tf.translation.x, tf.translation.y, tf.translation.z = (float(v) for v in rel[:3, 3])
        qx, qy, qz, qw = quaternion(rel[:3, :3])
        tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = qx, qy, qz, qw

    for j in joints:
        add(j.parent or "world", j.name,
            world[j.name] if j.parent is None else np.linalg.solve(world[j.parent], world[j.name]))
    for cal in cameras:  # camera → world is the inverse of R X + t
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = cal.R.T, -cal.R.T @ cal.t
        add("world", cal.frame_id, pose)
    if cameras:  # the same world z up, as Foxglove's 3D panel orbits and lays its grid
        add(FLOOR_FRAME, "world", _Y_UP_TO_Z_UP)
    return msg.SerializeToString()


def _set_colour(colour_msg: Any, rgba: Sequence[float]) -> None:
    colour_msg.r, colour_msg.g, colour_msg.b, colour_msg.a = (float(v) for v in rgba)


def _set_pose(pose_msg: Any, matrix: np.ndarray) -> None:
    m = np.asarray(matrix, dtype=np.float64)
    pose_msg.position.x, pose_msg.position.y, pose_msg.position.z = (float(v) for v in m[:3, 3])
    qx, qy, qz, qw = quaternion(m[:3, :3])
    pose_msg.orientation.x, pose_msg.orientation.y = qx, qy
    pose_msg.orientation.z, pose_msg.orientation.w = qz, qw
