"""The default body's anatomy: its parts, the degrees of freedom of their joints with
anatomical limits (the prior's hard bounds, paper sec. 3), and the internal
proportions x_i (sec. 2.1).

Examples
--------
>>> from silpose.engine.anatomy import ROOT_DOFS, default_parts
>>> parts = default_parts()
>>> len(parts), parts[0].name, sum(len(p.dofs) for p in parts) + len(ROOT_DOFS)
(17, 'pelvis', 34)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PROPORTIONS", "ROOT_DOFS", "Dof", "Part", "default_parts"]

D = np.pi / 180


@dataclass(frozen=True)
class Dof:
    name: str
    axis: int        # 0, 1, 2 for the part frame's x, y, z
    sign: float      # +1, or -1 for mirrored axes
    lower: float     # radians
    upper: float
    rest: float = 0.0


@dataclass(frozen=True)
class Part:
    name: str
    parent: str | None
    joint: str                     # name of the joint at this part's origin
    offset: tuple                  # joint position in the parent frame at default proportions
    dofs: tuple = ()
    center: tuple = (0.0, 0.0, 0.0)
    shape: tuple = ()              # 9 default shape parameters
    proportions: tuple = ()        # ((proportion name, component, coefficient), ...)


# Proportions x_i: name, default, lower, upper (metres).
PROPORTIONS = (
    ("hip_x", 0.09, 0.05, 0.14), ("hip_y", -0.06, -0.12, -0.01), ("hip_z", 0.0, -0.05, 0.05),
    ("clavicle_x", 0.19, 0.13, 0.26), ("clavicle_y", 0.26, 0.18, 0.32), ("clavicle_z", 0.0, -0.05, 0.05),
    ("skull_y", 0.09, 0.05, 0.14), ("skull_z", 0.0, -0.05, 0.05),
)


def default_parts() -> tuple:
    """The default body, close to H-Anim proportions (about 1.8 m tall)."""
    parts = [
        Part("pelvis", None, "root", (0, 0, 0), (), (0, 0, 0), (0.15, 0.10, 0.11, 0.6, 0.8, 0, 0, 0, 0)),
        Part("abdomen", "pelvis", "lumbar", (0, 0.08, 0),
             (Dof("lumbar_x", 0, 1, -30 * D, 70 * D), Dof("lumbar_z", 2, 1, -35 * D, 35 * D),
              Dof("lumbar_y", 1, 1, -40 * D, 40 * D)),
             (0, 0.09, 0), (0.135, 0.10, 0.10, 0.6, 0.8, 0, 0, 0, 0)),
        Part("chest", "abdomen", "thorax", (0, 0.18, 0), (), (0, 0.14, 0),
             (0.17, 0.16, 0.11, 0.5, 0.8, 0.12, 0, 0, 0)),
        Part("neck", "chest", "neck", (0, 0.30, 0),
             (Dof("neck_x", 0, 1, -50 * D, 60 * D), Dof("neck_z", 2, 1, -45 * D, 45 * D),
              Dof("neck_y", 1, 1, -70 * D, 70 * D)),
             (0, 0.045, 0), (0.05, 0.06, 0.05, 1, 1, 0, 0, 0, 0)),
        Part("head", "neck", "skull", (0, 0.09, 0), (), (0, 0.09, 0.01),
             (0.08, 0.11, 0.095, 0.9, 0.9, 0, 0, 0, 0),
             (("skull_y", 1, 1.0), ("skull_z", 2, 1.0))),
    ]
    for side, s in (("l", 1.0), ("r", -1.0)):
        parts += [
            Part(f"{side}_upper_arm", "chest", f"{side}_shoulder", (s * 0.19, 0.26, 0),
                 (Dof(f"{side}_shoulder_z", 2, s, -10 * D, 170 * D, 12 * D),
                  Dof(f"{side}_shoulder_x", 0, -1, -60 * D, 170 * D),
                  Dof(f"{side}_shoulder_y", 1, s, -90 * D, 90 * D)),
                 (0, -0.15, 0), (0.05, 0.165, 0.05, 1, 1, 0.15, 0.15, 0, 0),
                 (("clavicle_x", 0, s), ("clavicle_y", 1, 1.0), ("clavicle_z", 2, 1.0))),
            Part(f"{side}_forearm", f"{side}_upper_arm", f"{side}_elbow", (0, -0.30, 0),
                 (Dof(f"{side}_elbow", 0, -1, 0, 150 * D, 5 * D),),
                 (0, -0.13, 0), (0.04, 0.14, 0.04, 1, 1, 0.2, 0.2, 0, 0)),
            Part(f"{side}_hand", f"{side}_forearm", f"{side}_wrist", (0, -0.26, 0),
                 (Dof(f"{side}_wrist_x", 0, -1, -70 * D, 80 * D), Dof(f"{side}_wrist_z", 2, s, -30 * D, 30 * D)),
                 (0, -0.08, 0), (0.022, 0.085, 0.045, 0.8, 0.8, 0, 0, 0, 0)),
            Part(f"{side}_thigh", "pelvis", f"{side}_hip", (s * 0.09, -0.06, 0),
                 (Dof(f"{side}_hip_x", 0, -1, -30 * D, 120 * D), Dof(f"{side}_hip_z", 2, s, -25 * D, 60 * D),
                  Dof(f"{side}_hip_y", 1, s, -45 * D, 45 * D)),
                 (0, -0.21, 0), (0.075, 0.235, 0.075, 1, 1, 0.3, 0.3, 0, 0),
                 (("hip_x", 0, s), ("hip_y", 1, 1.0), ("hip_z", 2, 1.0))),
            Part(f"{side}_shin", f"{side}_thigh", f"{side}_knee", (0, -0.43, 0),
                 (Dof(f"{side}_knee", 0, 1, 0, 150 * D, 3 * D),),
                 (0, -0.21, 0), (0.055, 0.225, 0.055, 1, 1, 0.3, 0.3, 0, 0)),
            Part(f"{side}_foot", f"{side}_shin", f"{side}_ankle", (0, -0.42, 0),
                 (Dof(f"{side}_ankle", 0, 1, -25 * D, 50 * D),),
                 (0, -0.045, 0.055), (0.045, 0.035, 0.12, 0.6, 0.8, 0, 0, 0, 0)),
        ]
    return tuple(parts)


ROOT_DOFS = (
    Dof("root_tx", 0, 1, -20.0, 20.0), Dof("root_ty", 1, 1, -5.0, 10.0), Dof("root_tz", 2, 1, -50.0, 50.0),
    Dof("root_ry", 1, 1, -2 * np.pi, 2 * np.pi), Dof("root_rx", 0, 1, -np.pi / 2, np.pi / 2),
    Dof("root_rz", 2, 1, -np.pi / 2, np.pi / 2),
)
