"""Retargeting: the body model's joint parameters that follow a captured motion.

Per frame, the joint parameters ``x_a`` (root translation and rotation
included) of a :class:`~silpose.engine.BodyModel` are fitted to the clip's
humanoid (:mod:`.clips`) by the project's bounded Levenberg–Marquardt
(:func:`~silpose.engine.minimize`, Sminchisescu & Telea 2002, sec. 3), inside
the model's anatomical limits. The residuals, all in metres:

* the mid-hip point against the clip's root, the clip scaled by the ratio of
  the two bodies' leg lengths (so that the feet step as far as the legs reach);
* the 12 limb joints (hips, knees, ankles, shoulders, elbows, wrists) against
  the clip's, weighted lower, since the two skeletons' proportions differ;
* the bone directions and cross axes of 15 corresponding segments (every
  column of the part's rotation against the link's), the terms that carry
  the pose;
* a small pull of the angles towards the previous frame's, which fixes
  the twists a straight limb leaves free and keeps the fit continuous.

The Jacobians are analytic, from the model's twists
(:meth:`~silpose.engine.BodyModel.point_jacobians`); each frame starts from
the last. A joint whose limit holds the fit back (the clip bends it further
than our limits allow) is reported, per frame, never silently clipped.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from silpose.engine import BodyModel, Evaluation, minimize
from silpose.engine.anatomy import ROOT_DOFS

from .clips import humanoid

__all__ = ["JOINT_PAIRS", "SEGMENT_PAIRS", "Retarget", "retarget"]

_SIDES = (("l", "left"), ("r", "right"))
#: (body part, clip link) whose frames are matched axis by axis.
SEGMENT_PAIRS = (("pelvis", "root"), ("chest", "chest"), ("neck", "neck")) + tuple(
    (f"{s}_{part}", f"{side}_{link}") for s, side in _SIDES
    for part, link in (("thigh", "hip"), ("shin", "knee"), ("foot", "ankle"), ("upper_arm", "shoulder"),
                       ("forearm", "elbow"), ("hand", "wrist")))
#: (body joint, clip link whose origin is that joint).
JOINT_PAIRS = tuple((f"{s}_{j}", f"{side}_{j}") for s, side in _SIDES
                    for j in ("hip", "knee", "ankle", "shoulder", "elbow", "wrist"))

_W_ROOT, _W_JOINT, _W_AXIS, _W_SMOOTH = 1.0, 0.15, 0.3, 0.02
_BIND_DEG = 2.0   # a limit binds when the fit would move the joint this far past it


@dataclass
class Retarget:
    """A retargeted clip: parameters and how well they follow it.

    ``params`` (F, P) are full parameter vectors (the subject's shape and
    proportions, fitted ``x_a``); ``joint_mm`` (F,) the mean distance of the
    12 limb joints and the mid-hip from the scaled clip's (it includes the
    skeletons' different proportions); ``segment_deg`` (F,) the mean and
    ``worst_deg`` (F,) the largest rotation between a part's frame and its
    link's; ``binding`` maps a parameter to the frames where its limit holds
    the fit back; ``scale`` is the clip's scale (metres of ours per metre of
    the clip).
    """

    params: np.ndarray
    joint_mm: np.ndarray
    segment_deg: np.ndarray
    worst_deg: np.ndarray
    scale: float
    binding: dict[str, list[int]] = field(default_factory=dict)

    def report(self) -> str:
        """One line: the residuals, and which limits bind in how many frames."""
        text = (f"retarget residual {self.joint_mm.mean():.0f} mm (joints), {self.segment_deg.mean():.1f} deg "
                f"(segments; worst {self.worst_deg.max():.0f} deg)")
        if self.binding:
            n = len(self.params)
            text += "; limits bind: " + ", ".join(f"{k} {len(v)}/{n} frames" for k, v in
                                                  sorted(self.binding.items(), key=lambda kv: -len(kv[1])))
        return text


def _leg_length(model: BodyModel) -> float:
    parts = {p.name: p for p in model.parts}
    return float(np.linalg.norm(parts["l_shin"].offset) + np.linalg.norm(parts["l_foot"].offset))


def clip_scale(model: BodyModel) -> float:
    """Metres of ``model`` per metre of the clips' humanoid: the ratio of the leg lengths."""
    hum = humanoid()
    clip_leg = sum(np.linalg.norm(hum.offset[hum.links.index(n)]) for n in ("left_knee", "left_ankle"))
    return _leg_length(model) / float(clip_leg)


class _Frame:
    """The residuals of one frame and their Jacobian, as an :class:`Evaluation`."""

    def __init__(self, model: BodyModel, base: np.ndarray, seg_part, joint_part, hips):
        self.model, self.base, self.seg_part, self.joint_part, self.hips = model, base, seg_part, joint_part, hips
        self.columns = np.arange(model.n_joint)
        n = len(seg_part)
        self.points_part = np.concatenate([np.repeat(seg_part, 4), joint_part, hips])
        self.n_seg = n
        self.part_link = {p: link for p, link in SEGMENT_PAIRS}
        self.child_of = {p.parent: p.name for p in model.parts if p.parent and p.name in self.part_link}

    def full(self, xa: np.ndarray) -> np.ndarray:
        x = self.base.copy()
        x[: self.model.n_joint] = xa
        return x

    def residuals(self, xa, target):
        kin = self.model.kinematics(self.full(xa))
        R = kin.rotation[self.seg_part]                                    # (S, 3, 3)
        o = kin.origin[self.seg_part]
        pts = np.concatenate([np.concatenate([o[:, None], o[:, None] + R.transpose(0, 2, 1)], 1).reshape(-1, 3),
                              kin.origin[self.joint_part], kin.origin[self.hips]])
        J = self.model.point_jacobians(kin, pts, self.points_part, self.columns)   # (N, 3, K)
        S = self.n_seg
        Jseg = J[: 4 * S].reshape(S, 4, 3, -1)
        J_axes = (Jseg[:, 1:] - Jseg[:, :1]).reshape(-1, J.shape[-1])      # d(column c of R)/dx
        axes = R.transpose(0, 2, 1).reshape(-1)                            # columns of R, stacked
        Jj = J[4 * S: 4 * S + len(self.joint_part)].reshape(-1, J.shape[-1])
        joints = kin.origin[self.joint_part].reshape(-1)
        Jh = J[-2:].mean(0)
        mid = kin.origin[self.hips].mean(0)
        angles = slice(3, self.model.n_joint)
        r = np.concatenate([_W_ROOT * (mid - target["mid"]), _W_JOINT * (joints - target["joints"]),
                            _W_AXIS * (axes - target["axes"]), _W_SMOOTH * (xa[angles] - target["previous"])])
        Js = np.zeros((self.model.n_joint - 3, J.shape[-1]))
        Js[:, angles] = np.eye(self.model.n_joint - 3)
        Jr = np.concatenate([_W_ROOT * Jh, _W_JOINT * Jj, _W_AXIS * J_axes, _W_SMOOTH * Js])
        return r, Jr

    def evaluate(self, target):
        def evaluate(xa):
            r, J = self.residuals(xa, target)
            return Evaluation(0.5 * float(r @ r), J.T @ r, J.T @ J)
        return evaluate


def _euler(R: np.ndarray, axes) -> np.ndarray:
    """Both angle triples (2, 3) with ``R = R_i(a) R_j(b) R_k(c)`` for distinct axes (i, j, k)."""
    i, j, k = axes
    e = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    b = np.arcsin(np.clip(e * R[i, k], -1, 1))
    a, c = np.arctan2(-e * R[j, k], R[k, k]), np.arctan2(-e * R[i, j], R[i, i])
    return np.array([[a, b, c], [a + np.pi, np.pi - b, c + np.pi]])


def _start(problem: "_Frame", target: dict, previous: np.ndarray) -> np.ndarray:
    """A start near the clip's pose: every joint's angles read off the links' relative rotations.

    Each part's local rotation in the clip (its link's frame relative to its
    parent's; identity where the clip has no joint, the wrists) is split into
    the part's own rotations; of the two solutions of a three-axis joint, and
    of the turns of an angle, the one nearest ``previous`` within the limits.
    The root is then moved to put the mid-hip point on the clip's.
    """
    model = problem.model
    x = previous.copy()
    lower, upper = (b[: model.n_joint] for b in model.limits)
    world: dict[str, np.ndarray] = {}
    for part in model.parts:    # a part without a link turns with its child's (abdomen) or parent's (head)
        link = problem.part_link.get(part.name) or problem.part_link.get(problem.child_of.get(part.name))
        world[part.name] = target["rotation"][link] if link else world[part.parent]
    for part in model.parts:
        if part.parent is None:
            dofs, local = ROOT_DOFS[3:], world[part.name]
        else:
            dofs, local = part.dofs, world[part.parent].T @ world[part.name]
        if not dofs:
            continue
        idx = np.array([model.index[d.name] for d in dofs])
        signs = np.array([d.sign for d in dofs])
        axes = [d.axis for d in dofs]
        if len(dofs) == 1:
            a, b, c = axes[0], (axes[0] + 1) % 3, (axes[0] + 2) % 3
            options = np.array([[np.arctan2(local[c, b], local[b, b])]])
        else:                                     # two axes: the third, the one left, is dropped
            options = _euler(local, axes + [3 - sum(axes)] * (3 - len(axes)))[:, : len(dofs)]
        options = options * signs
        options += 2 * np.pi * np.round((previous[idx] - options) / (2 * np.pi))
        inside = np.clip(options, lower[idx], upper[idx])
        cost = 10 * np.abs(inside - options).sum(1) + np.abs(inside - previous[idx]).sum(1)
        x[idx] = inside[np.argmin(cost)]
    kin = model.kinematics(problem.full(x))
    x[:3] += target["mid"] - kin.origin[problem.hips].mean(0)
    return np.clip(x, lower, upper)


def retarget(model: BodyModel, base, rotation: np.ndarray, origin: np.ndarray) -> Retarget:
    """Fit ``model``'s joint parameters to clip frames, one frame after another.

    Parameters
    ----------
    model, base
        The subject's body and a parameter vector giving its shape and
        proportions (only its joint parameters change).
    rotation, origin
        (F, L, 3, 3) and (F, L, 3): the clip's link frames in the body's axes,
        from :func:`~silpose.tracking.mocap.clips.forward_kinematics`.

    Returns
    -------
    Retarget

    Examples
    --------
    >>> from silpose.engine import BodyModel
    >>> from silpose.tracking.mocap.clips import forward_kinematics, load_clip
    >>> model = BodyModel.default(rings=4, segments=6)
    >>> fit = retarget(model, model.rest_pose(), *forward_kinematics(load_clip("walk").frames[:2]))
    >>> fit.params.shape == (2, len(model.param_names)), bool(fit.segment_deg.max() < 10)
    (True, True)
    """
    hum = humanoid()
    base = model.check(base)
    s = clip_scale(model)
    seg_part = np.array([model.part_index[p] for p, _ in SEGMENT_PAIRS])
    seg_link = np.array([hum.links.index(link) for _, link in SEGMENT_PAIRS])
    joint_of = {p.joint: i for i, p in enumerate(model.parts)}
    joint_part = np.array([joint_of[j] for j, _ in JOINT_PAIRS])
    joint_link = np.array([hum.links.index(link) for _, link in JOINT_PAIRS])
    hips = np.array([joint_of["l_hip"], joint_of["r_hip"]])
    problem = _Frame(model, base, seg_part, joint_part, hips)
    lower, upper = (b[: model.n_joint] for b in model.limits)
    F = len(origin)
    params = np.tile(base, (F, 1))
    joint_mm, seg_deg, worst = np.zeros(F), np.zeros(F), np.zeros(F)
    binding: dict[str, list[int]] = {}
    xa = base[: model.n_joint].copy()
    for f in range(F):
        ry = model.index["root_ry"]
        if abs(xa[ry]) > np.pi:                     # the same heading, a turn nearer zero
            xa[ry] -= 2 * np.pi * np.sign(xa[ry])
        target = {"mid": s * origin[f, 0], "joints": s * origin[f, joint_link].reshape(-1),
                  "axes": rotation[f, seg_link].transpose(0, 2, 1).reshape(-1), "previous": xa[3:].copy(),
                  "rotation": dict(zip(hum.links, rotation[f]))}
        start = _start(problem, target, xa)
        warm = np.concatenate([start[:6], xa[6:]])     # the last frame's angles, the clip's root
        res = min((minimize(problem.evaluate(target), x0, lower, upper, max_iterations=60, gtol=1e-9,
                            ftol=1e-10) for x0 in (warm, start)), key=lambda r: r.energy)
        xa = res.x
        params[f] = problem.full(xa)
        kin = model.kinematics(params[f])
        clip_joints = s * np.concatenate([origin[f, joint_link], origin[f, :1]])
        ours = np.concatenate([kin.origin[joint_part], kin.origin[hips].mean(0, keepdims=True)])
        joint_mm[f] = 1e3 * np.linalg.norm(ours - clip_joints, axis=1).mean()
        rel = np.einsum("sji,sjk->sik", kin.rotation[seg_part], rotation[f, seg_link])
        angle = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))
        seg_deg[f], worst[f] = angle.mean(), angle.max()
        g, H = res.evaluation.gradient, np.diag(res.evaluation.hessian)
        want = -g / np.maximum(H, 1e-12)                                  # one-parameter Newton step
        held = ((xa - lower < 1e-7) & (want < -np.radians(_BIND_DEG))) | \
               ((upper - xa < 1e-7) & (want > np.radians(_BIND_DEG)))
        for i in np.flatnonzero(held):
            binding.setdefault(model.param_names[i], []).append(f)
    return Retarget(params, joint_mm, seg_deg, worst, s, binding)
