"""Captured human motion: the DeepMimic clips that the ``pybullet`` wheel ships.

Each clip (``pybullet_data/data/motions/humanoid3d_<name>.txt``) is JSON with
``"Loop"`` (``"wrap"`` or ``"none"``) and ``"Frames"``, one row per frame:
``[dt, root position (3), root rotation quaternion (w, x, y, z), then per
joint a quaternion, or one angle for the knees and elbows]`` in the order of
:data:`CLIP_JOINTS`. The humanoid those rows drive is
``pybullet_data/humanoid/humanoid.urdf``: its joint origins are read with the
standard library's XML parser and scaled by :data:`URDF_SCALE` (the examples
that ship with it load it with ``globalScaling=0.25``; the clips' root
positions are in metres).

The clips' world has y up and the humanoid faces +x with its right side
towards +z; :func:`forward_kinematics` hands every frame over in the body
model's axes (faces +z, left side towards +x, y up), so at rest a link's
frame and the matching part's frame coincide. Nothing is copied: the files are
read from the installed package.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from silpose.errors import UserError

__all__ = ["CLIP_JOINTS", "URDF_SCALE", "Clip", "Humanoid", "clip_names", "forward_kinematics",
           "humanoid", "load_clip"]

#: The joints of a clip row after the root, in order; knees and elbows are hinges (one angle).
CLIP_JOINTS = ("chest", "neck", "right_hip", "right_knee", "right_ankle", "right_shoulder", "right_elbow",
               "left_hip", "left_knee", "left_ankle", "left_shoulder", "left_elbow")
#: Metres per URDF unit.
URDF_SCALE = 0.25
_HINGES = {"right_knee", "right_elbow", "left_knee", "left_elbow"}
#: Clip axes → the body model's axes (clip x forward → z, clip z right → −x).
CLIP_TO_BODY = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])


def _data_path() -> Path:
    try:
        import pybullet_data
    except ModuleNotFoundError:
        raise UserError("the motion-capture clips need pybullet (pip install 'silpose[mocap]')") from None
    return Path(pybullet_data.getDataPath())


def clip_names() -> list[str]:
    """The clips installed, e.g. ``['backflip', 'cartwheel', ..., 'walk']``."""
    return sorted(p.stem.removeprefix("humanoid3d_") for p in (_data_path() / "data" / "motions")
                  .glob("humanoid3d_*.txt"))


@dataclass(frozen=True)
class Humanoid:
    """The clip's kinematic tree: links in parent-first order, each with its joint."""

    links: tuple           # link names; links[0] is the root
    parent: np.ndarray     # (L,) parent link index, -1 for the root
    offset: np.ndarray     # (L, 3) joint origin in the parent link's frame, metres, clip axes
    rotation: np.ndarray   # (L, 3, 3) joint origin's fixed rotation (URDF rpy)
    axis: np.ndarray       # (L, 3) hinge axis (zero for other joints)


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    """URDF's fixed-axis roll, pitch, yaw: R = Rz(y) Ry(p) Rx(r)."""
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


@lru_cache(maxsize=1)
def humanoid() -> Humanoid:
    """The humanoid of the clips, from its URDF (``xml.etree``; origins × :data:`URDF_SCALE`)."""
    text = (_data_path() / "humanoid" / "humanoid.urdf").read_bytes()
    root = ET.fromstring(text.rstrip(b"\0 \r\n"))     # the shipped file ends in a NUL byte
    joints = {j.find("child").get("link"): j for j in root.iter("joint")}
    links, parents = ["root"], [-1]
    offsets, rotations, axes = [np.zeros(3)], [np.eye(3)], [np.zeros(3)]
    frontier = ["root"]
    while frontier:                                     # breadth first: parents before children
        name = frontier.pop(0)
        for child, j in joints.items():
            if j.find("parent").get("link") != name:
                continue
            origin = j.find("origin")
            xyz = [float(v) for v in origin.get("xyz", "0 0 0").split()]
            rpy = [float(v) for v in origin.get("rpy", "0 0 0").split()]
            ax = j.find("axis")
            links.append(child)
            parents.append(links.index(name))
            offsets.append(URDF_SCALE * np.array(xyz))
            rotations.append(_rpy(*rpy))
            axes.append(np.array([float(v) for v in ax.get("xyz").split()]) if j.get("type") == "revolute"
                        else np.zeros(3))
            frontier.append(child)
    return Humanoid(tuple(links), np.array(parents), np.array(offsets), np.array(rotations), np.array(axes))


def _quat_matrices(q: np.ndarray) -> np.ndarray:
    """(F, 3, 3) rotations of unit quaternions (F, 4) ``(w, x, y, z)`` (normalised first)."""
    w, x, y, z = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    return np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                     2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                     2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], 1).reshape(-1, 3, 3)


def _axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(F, 3, 3) rotations by ``angle`` (F,) about the unit ``axis`` (3,) (Rodrigues)."""
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


@dataclass(frozen=True)
class Clip:
    """One clip: its rows and what they mean.

    ``frames`` (F, 44) holds the rows as stored; ``dt`` the frame period (s,
    the first row's); ``loop`` is True for ``"wrap"`` clips, whose last row
    repeats the first pose further along, so that one cycle is ``period``
    (``F − 1``) frames and the clip can be played for any length.
    """

    name: str
    frames: np.ndarray
    dt: float
    loop: bool

    @property
    def period(self) -> int:
        return len(self.frames) - 1 if self.loop else len(self.frames)

    @property
    def fps(self) -> float:
        return 1.0 / self.dt


def load_clip(name: str) -> Clip:
    """Read clip ``name`` from the installed ``pybullet_data`` (see :func:`clip_names`).

    Raises
    ------
    UserError
        For a clip that is not installed, naming those that are.
    """
    path = _data_path() / "data" / "motions" / f"humanoid3d_{name}.txt"
    if not path.is_file():
        raise UserError(f"unknown motion clip {name!r}; available: {', '.join(clip_names())}", param="clip")
    data = json.loads(path.read_text())
    frames = np.asarray(data["Frames"], dtype=np.float64)
    if frames.ndim != 2 or frames.shape[1] != 8 + sum(1 if j in _HINGES else 4 for j in CLIP_JOINTS):
        raise UserError(f"motion clip {path} has rows of {frames.shape[-1]} numbers, expected 44")
    return Clip(name, frames, float(frames[0, 0]), data.get("Loop") == "wrap")


def forward_kinematics(frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World frames of the humanoid's links for clip rows (F, 44), in the body model's axes.

    Returns ``(rotation (F, L, 3, 3), origin (F, L, 3))`` in the order of
    :attr:`Humanoid.links`: ``R_child = R_parent R_rpy R_joint`` and
    ``o_child = o_parent + R_parent offset``, then both turned by
    :data:`CLIP_TO_BODY` (``M R Mᵀ``, ``M o``).
    """
    hum = humanoid()
    frames = np.atleast_2d(np.asarray(frames, dtype=np.float64))
    local = {"root": _quat_matrices(frames[:, 4:8])}
    col = 8
    for joint in CLIP_JOINTS:
        i = hum.links.index(joint)
        if joint in _HINGES:
            local[joint] = _axis_angle(hum.axis[i], frames[:, col])
            col += 1
        else:
            local[joint] = _quat_matrices(frames[:, col:col + 4])
            col += 4
    F, L = len(frames), len(hum.links)
    R, o = np.zeros((F, L, 3, 3)), np.zeros((F, L, 3))
    R[:, 0], o[:, 0] = local["root"], frames[:, 1:4]
    for i in range(1, L):
        p = hum.parent[i]
        R[:, i] = R[:, p] @ hum.rotation[i] @ local.get(hum.links[i], np.eye(3))
        o[:, i] = o[:, p] + R[:, p] @ hum.offset[i]
    M = CLIP_TO_BODY
    return M @ R @ M.T, o @ M.T
