"""Protobuf encoders of the run log's Foxglove messages (images, scene, transforms).

Pure functions of a frame's data and its log time ``t`` (ns), each returning the
serialised message; the writer thread calls them.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any, Sequence

import numpy as np

from .schema import Ellipsoid, Joint, protobuf_classes

__all__ = ["image_message", "quaternion", "scene_message", "transforms_message"]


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



def image_message(t: int, img: np.ndarray, fmt: str, *, jpeg_quality: int = 90) -> bytes:
    """A ``foxglove.CompressedImage``: a bool mask as PNG, a BGR picture as JPEG."""
    import cv2

    if fmt == "png":
        ok, buf = cv2.imencode(".png", img.astype(np.uint8) * 255)
    else:
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
    if not ok:
        raise ValueError(f"cannot encode a {img.shape} image as {fmt}")
    msg = _classes()["foxglove.CompressedImage"](
        frame_id="camera", data=buf.tobytes(), format=fmt)
    msg.timestamp.FromNanoseconds(t)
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
        r, g, b, a = (float(c) for c in p.color)
        sphere.color.r, sphere.color.g, sphere.color.b, sphere.color.a = r, g, b, a
        entity.metadata.add(key=f"part{len(entity.spheres) - 1}", value=p.name)
    return _classes()["foxglove.SceneUpdate"](entities=[entity]).SerializeToString()


def transforms_message(t: int, joints: Sequence[Joint]) -> bytes:
    """A ``foxglove.FrameTransforms``: each joint relative to its parent (the root's to ``world``)."""
    world = {j.name: np.asarray(j.pose, dtype=np.float64) for j in joints}
    msg = _classes()["foxglove.FrameTransforms"]()
    for j in joints:
        rel = world[j.name] if j.parent is None else np.linalg.solve(world[j.parent], world[j.name])
        tf = msg.transforms.add(parent_frame_id=j.parent or "world", child_frame_id=j.name)
        tf.timestamp.FromNanoseconds(t)
        tf.translation.x, tf.translation.y, tf.translation.z = (float(v) for v in rel[:3, 3])
        qx, qy, qz, qw = quaternion(rel[:3, :3])
        tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = qx, qy, qz, qw
    return msg.SerializeToString()


def _set_pose(pose_msg: Any, matrix: np.ndarray) -> None:
    m = np.asarray(matrix, dtype=np.float64)
    pose_msg.position.x, pose_msg.position.y, pose_msg.position.z = (float(v) for v in m[:3, 3])
    qx, qy, qz, qw = quaternion(m[:3, :3])
    pose_msg.orientation.x, pose_msg.orientation.y = qx, qy
    pose_msg.orientation.z, pose_msg.orientation.w = qz, qw
