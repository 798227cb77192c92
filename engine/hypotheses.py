"""The starts a search tries around a fit (:func:`~silpose.engine.search.search_frame`).

Each answers one way a local fit stays in the wrong basin: covariance-scaled samples
(Sminchisescu & Triggs 2001) move the parameters a silhouette hardly constrains;
kinematic flips (Sminchisescu & Triggs 2003) mirror a limb in depth about its joint's
camera ray; heading turns turn the whole body about the vertical; the mirror image
exchanges left and right, turned about; a limb reset draws one limb's angles anew
within its limits. All keep the rest of the pose.
"""

from __future__ import annotations

import itertools

import numpy as np

from .body import BodyModel
from .fit import FitResult

#: No sample moves an angle by more than this (radians) or the root by more than :data:`MAX_SHIFT` (metres).
MAX_TURN = 0.6
MAX_SHIFT = 0.15


def covariance_samples(model: BodyModel, result: FitResult, n: int, scale: float, rng, columns=None, *,
                       chains: bool = False) -> list:
    """``n`` starts x* + δ, δ ~ N(0, scale² H⁻¹) over the estimated parameters, capped and clipped.

    H is the fit's Gauss–Newton Hessian (:attr:`FitResult.hessian`); its
    eigenvalues are floored at 1e-6 of the largest so that directions the
    energy does not see still get a finite (capped) spread. With ``chains``,
    sample i moves only the parameters of chain i mod C of :func:`chains`
    (an arm, a leg, the spine and neck, the root) and keeps the rest: a
    refinement then need not repair the whole body to keep one good move.
    """
    if n <= 0:
        return []
    cols = np.flatnonzero(model.estimated) if columns is None else np.asarray(columns, dtype=int)
    H = result.hessian
    eig, V = np.linalg.eigh(0.5 * (H + H.T))
    eig = np.maximum(eig, 1e-6 * max(eig.max(initial=0.0), 1e-12))
    delta = (rng.standard_normal((n, cols.size)) * (scale / np.sqrt(eig))) @ V.T
    if chains:
        groups = [g for g in (np.isin(cols, c) for c in chain_parameters(model)) if g.any()]
        delta *= np.array([groups[i % len(groups)] for i in range(n)])
    cap = np.where(cols < 3, MAX_SHIFT, MAX_TURN)
    lo, hi = model.limits
    out = []
    for d in np.clip(delta, -cap, cap):
        x = result.params.copy()
        x[cols] = np.clip(x[cols] + d, lo[cols], hi[cols])
        out.append(x)
    return out


def limb_resets(model: BodyModel, params, n: int, rng, columns=None) -> list:
    """``n`` starts, each ``params`` with the estimated angles of one limb (start i: limb i mod L
    of :func:`chain_parameters`, the arms and legs) drawn uniformly within their limits.

    A limb fitted in the wrong configuration (an arm raised forward for one raised sideways,
    the elbow bent the other way) sits in a basin of its own that no local step leaves, and
    covariance samples around it, capped at :data:`MAX_TURN`, stay in it: the four-view
    mocap's kick, subject 0, kept its left elbow 27–40 cm off for 47 frames though the true
    arm explained all four silhouettes better (energy 2.66 against 4.49 from the start's pose).
    Of 40 uniform draws of that arm, 3 fitted to an energy under 3.5, the best 16 mm from it.

    Examples
    --------
    >>> model = BodyModel.default(rings=6, segments=8)
    >>> x = model.pose()
    >>> starts = limb_resets(model, x, 4, np.random.default_rng(0))
    >>> [model.param_names[np.flatnonzero(y != x)[0]] for y in starts]   # the first angle each drew
    ['l_shoulder_z', 'l_hip_x', 'r_shoulder_z', 'r_hip_x']
    """
    cols = np.flatnonzero(model.estimated) if columns is None else np.asarray(columns, dtype=int)
    chains = [c[np.isin(c, cols)] for c in chain_parameters(model)[:-2]]   # the limbs: not the spine, the root
    chains = [c for c in chains if c.size]
    lo, hi = model.limits
    out = []
    for i in range(n if chains else 0):
        x = np.asarray(params, dtype=np.float64).copy()
        c = chains[i % len(chains)]
        x[c] = rng.uniform(lo[c], hi[c])
        out.append(x)
    return out


def chain_parameters(model: BodyModel) -> list[np.ndarray]:
    """Parameter indices per chain: each limb (the subtree of a part hung from the pelvis or the
    chest that has angles: arms, legs), the spine and neck (the angles of the other parts), the root."""
    children = {p.name: [q.name for q in model.parts if q.parent == p.name] for p in model.parts}

    def subtree(name):
        return [name] + [n for c in children[name] for n in subtree(c)]

    heads = [p.name for p in model.parts if p.parent in ("pelvis", "chest") and p.dofs and children[p.name]
             and p.name not in ("abdomen", "neck")]
    limbs_ = [[model.index[d.name] for n in subtree(h) for d in model.parts[model.part_index[n]].dofs] for h in heads]
    used = {i for chain in limbs_ for i in chain}
    spine = [model.index[d.name] for p in model.parts[1:] for d in p.dofs if model.index[d.name] not in used]
    return [np.array(c) for c in limbs_] + [np.array(spine), np.arange(6)]


def heading_turns(model: BodyModel, params, turns_deg, *, untwist: bool = True) -> list:
    """The body turned about the vertical through its root by each of ``turns_deg``, with the
    twists about the spine's and the legs' long axes undone (``untwist``).

    A silhouette tells little of which way a body faces, and a fit that follows a
    turning person can put the turn into the twists of its waist and hips
    instead (each a little cheaper than the root's rotation, from a pose that
    is already twisted); from there no local step turns it back.

    Examples
    --------
    >>> model = BodyModel.default(rings=6, segments=8)
    >>> x = model.pose(root_ry=0.2, lumbar_y=0.3)
    >>> [(round(float(y[model.index["root_ry"]]), 3), float(y[model.index["lumbar_y"]]))
    ...  for y in heading_turns(model, x, (90.0, 180.0))]
    [(1.771, 0.0), (3.342, 0.0)]
    """
    x0 = np.asarray(params, dtype=np.float64)
    lo, hi = model.limits
    ry = model.index["root_ry"]
    twists = [model.index[n] for n in ("lumbar_y", "neck_y", "l_hip_y", "r_hip_y") if n in model.index]
    out = []
    for turn in turns_deg:
        x = x0.copy()
        x[ry] += np.deg2rad(turn)
        if untwist:
            x[twists] = 0.0
        out.append(np.clip(x, lo, hi))
    return out


def mirror_pose(model: BodyModel, params, *, iterations: int = 8) -> np.ndarray:
    """The body turned about the vertical through its root by 180°, each part's joint where the
    opposite part's joint was (left for right): the mirror image of the pose, within the limits.

    A body nearly symmetric front to back and left to right casts about the same
    silhouette in every view in either pose; what tells them apart are the feet,
    and the knees and elbows, which bend one way only. A track that lost the
    person can start again in the mirror (the four-view mocap's dance_a, subject 3:
    52 % of its frames, 276 mm). The angles are found by Gauss–Newton on
    the joints' positions from the start with the left and right angles exchanged;
    a joint whose limits forbid the mirror stays as near as they allow (a hinge
    bends one way: the default body's wrists and ankles end 2 cm off).

    Examples
    --------
    >>> model = BodyModel.default(rings=6, segments=8)
    >>> x = model.pose(l_shoulder_z=0.6, r_hip_x=0.4, lumbar_z=0.1)
    >>> y = mirror_pose(model, x)
    >>> swap = [model.part_index[_opposite(p.name)] for p in model.parts]
    >>> float(np.abs(model.kinematics(y).origin - model.kinematics(x).origin[swap]).max()) < 0.03   # metres
    True
    """
    x0 = np.asarray(params, dtype=np.float64)
    lo, hi = model.limits
    target = model.kinematics(x0).origin[[model.part_index[_opposite(p.name)] for p in model.parts]]
    x = x0.copy()
    for name, i in model.index.items():
        if name.startswith(("l_", "r_")) and model.joint_mask[i]:
            x[i] = x0[model.index[_opposite(name)]]
    x[model.index["root_ry"]] += np.pi
    cols = np.array([i for i in np.flatnonzero(model.joint_mask) if i >= 3])   # every angle, not the position
    parts = np.arange(1, len(model.parts))
    for _ in range(iterations):
        kin = model.kinematics(x)
        r = (kin.origin[parts] - target[parts]).ravel()
        J = model.point_jacobians(kin, kin.origin[parts], parts, cols).reshape(-1, cols.size)
        x[cols] = np.clip(x[cols] - np.linalg.lstsq(J, r, rcond=None)[0], lo[cols], hi[cols])
    return x


def _opposite(name: str) -> str:
    """``l_...`` for ``r_...`` and back; any other name is its own."""
    return {"l_": "r_", "r_": "l_"}.get(name[:2], name[:2]) + name[2:]


def limbs(model: BodyModel) -> list[tuple[int, int]]:
    """(part, child part) of every part that turns about a joint of two or more angles and has a
    child: the child's joint is the limb's end (upper arms, thighs, spine, neck)."""
    out = []
    for i, part in enumerate(model.parts):
        children = [j for j, p in enumerate(model.parts) if p.parent == part.name]
        if part.parent is not None and len(part.dofs) >= 2 and children:
            out.append((i, children[0]))
    return out


def kinematic_flips(model: BodyModel, params, center, *, min_move: float = 0.02, pairs: bool = True) -> list:
    """Each limb of :func:`limbs` mirrored in depth: its end moved to the other point of its camera ray
    at the limb's length from the joint, the joint's angles solved for it (a few Gauss–Newton steps,
    within the limits); flips that move the end by less than ``min_move`` metres are left out.
    With ``pairs``, every two of these flips together follow the single ones."""
    x0 = np.asarray(params, dtype=np.float64)
    lo, hi = model.limits
    kin = model.kinematics(x0)
    c = np.asarray(center, dtype=np.float64)
    single = []                        # (the joint's angle indices, their flipped values)
    for part, child in limbs(model):
        o, p = kin.origin[part], kin.origin[child]
        u = (p - c) / np.linalg.norm(p - c)
        t = np.linalg.norm(p - c)
        other = c + (-2.0 * u @ (c - o) - t) * u        # the ray's second point at |p' − o| = |p − o|
        if np.linalg.norm(other - p) < min_move:
            continue
        cols = np.array([model.index[d.name] for d in model.parts[part].dofs])
        x = x0.copy()
        for _ in range(6):
            k = model.kinematics(x)
            r = k.origin[child] - other
            J = model.point_jacobians(k, k.origin[child][None], [child], cols)[0]
            x[cols] = np.clip(x[cols] - np.linalg.lstsq(J, r, rcond=None)[0], lo[cols], hi[cols])
        single.append((cols, x[cols]))
    combos = [(i,) for i in range(len(single))]
    if pairs:
        combos += list(itertools.combinations(range(len(single)), 2))
    out = []
    for combo in combos:
        x = x0.copy()
        for i in combo:
            x[single[i][0]] = single[i][1]
        out.append(x)
    return out
