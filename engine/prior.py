"""The prior f_p of paper section 3: non-penetration of body parts, and a pull to a reference pose.

Joint limits, the prior's third part, are hard bounds of the optimiser.

Non-penetration uses a sphere tree: each part is covered by a few spheres on
a grid in its local x–y plane, each of radius 0.8 × the part's smaller
cross-section semi-axis at its height (tapering included), so that parts may
touch and press a little but not pass through each other. For every pair of
spheres on parts that are not joined to each other, the penetration depth
d = r_a + r_b − |c_a − c_b| > 0 costs (1/2σ²) d². Bending is ignored.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .body import BodyModel, Kinematics
from .likelihood import Term

SIGMA_PENETRATION = 0.03  # metres
_SHRINK = 0.8
SIGMA_REFERENCE = 0.5     # radians / metres
SIGMA_REST = np.radians(150.0)


@lru_cache(maxsize=8)
def _tree(model: BodyModel, shape_bytes: bytes):
    shapes = np.frombuffer(shape_bytes).reshape(-1, 9)
    centres, radii, owner = [], [], []
    for i, (part, s) in enumerate(zip(model.parts, shapes)):
        a1, a2, a3, _, _, tx, tz = s[:7]
        r0 = _SHRINK * min(a1, a3)
        nx = int(np.clip(np.round(a1 / min(a1, a3)), 1, 3))
        ny = int(np.clip(np.round(a2 / r0), 1, 4))
        ys = np.linspace(-(a2 - r0), a2 - r0, ny) if ny > 1 and a2 > r0 else np.zeros(1)
        for y in ys:
            w1, w3 = a1 * (1 + tx * y / a2), a3 * (1 + tz * y / a2)
            r = _SHRINK * min(w1, w3)
            xs = np.linspace(-(w1 - r), w1 - r, nx) if nx > 1 and w1 > r else np.zeros(1)
            for x in xs:
                centres.append(np.array(part.center) + (x, y, 0.0))
                radii.append(r)
                owner.append(i)
    owner = np.array(owner)
    joined = np.eye(len(model.parts), dtype=bool)
    for i, part in enumerate(model.parts):
        if part.parent is not None:
            joined[i, model.part_index[part.parent]] = joined[model.part_index[part.parent], i] = True
    a, b = np.triu_indices(len(owner), 1)
    keep = ~joined[owner[a], owner[b]]
    return np.array(centres), np.array(radii), owner, a[keep], b[keep]


def sphere_tree(model: BodyModel, params):
    """(local centres (S, 3), radii (S,), part of each sphere, pair indices a, b)."""
    x = np.asarray(params, dtype=np.float64)
    return _tree(model, x[model.shape_slice].tobytes())


def non_penetration(model: BodyModel, params, kin: Kinematics, columns, sigma=SIGMA_PENETRATION) -> Term:
    """(1/2σ²) Σ max(0, r_a + r_b − |c_a − c_b|)² over sphere pairs of unjoined parts."""
    return non_penetrations(model, [params], [kin], columns, sigma)[0]


def non_penetrations(model: BodyModel, params, kinematics, columns, sigma=SIGMA_PENETRATION) -> list[Term]:
    """:func:`non_penetration` at B parameter vectors (their shapes alike: one sphere tree), the
    spheres placed and the pairs tested for all at once; derivatives only where parts meet."""
    columns = np.asarray(columns)
    local, radii, owner, a, b = sphere_tree(model, params[0])
    if any(sphere_tree(model, x)[0] is not local for x in params[1:]):    # other shapes: one by one
        return [non_penetrations(model, [x], [kin], columns, sigma)[0] for x, kin in zip(params, kinematics)]
    rotation = np.stack([kin.rotation for kin in kinematics])[:, owner]
    centre = np.einsum("bsij,sj->bsi", rotation, local) + np.stack([kin.origin for kin in kinematics])[:, owner]
    diff = centre[:, a] - centre[:, b]
    x, y, z = diff[..., 0], diff[..., 1], diff[..., 2]   # np.linalg.norm's sum, bit for bit, 2.5x faster
    dist = np.sqrt(x * x + y * y + z * z)
    depths = radii[a] + radii[b] - dist
    w = 1.0 / (2 * sigma * sigma)
    out = []
    for kin, c, d, dv, depth in zip(kinematics, centre, dist, diff, depths):
        hit = depth > 0
        if not hit.any():
            out.append(Term.zero(columns.size))
            continue
        i, j, depth, u = a[hit], b[hit], depth[hit], dv[hit] / np.maximum(d[hit], 1e-12)[:, None]
        dC = model.point_jacobians(kin, c, owner, columns)              # (S, 3, K)
        dd = -np.einsum("pi,pik->pk", u, dC[i] - dC[j])                 # ∂depth/∂x
        out.append(Term(w * float((depth**2).sum()), 2 * w * dd.T @ depth, 2 * w * dd.T @ dd))
    return out


def reference_pull(params, reference, columns, sigma=SIGMA_REFERENCE, *, only=None) -> Term:
    """(1/2σ²) |x − x_ref|² over the estimated parameters: a weak pull to a reference pose.

    ``sigma`` is a scalar or one value per parameter (all of them, not only
    ``columns``); ``only`` (a bool mask over all parameters) restricts the pull.
    """
    columns = np.asarray(columns)
    n = len(params)
    w = 1.0 / (2 * np.broadcast_to(np.asarray(sigma, dtype=np.float64), (n,))[columns] ** 2)
    if only is not None:
        w = w * np.asarray(only, dtype=np.float64)[columns]
    r = np.asarray(params)[columns] - np.asarray(reference)[columns]
    return Term(float(w @ (r * r)), 2 * w * r, np.diag(2 * w))


def rest_prior(model: BodyModel, params, columns, sigma=SIGMA_REST) -> Term:
    """(1/2σ²) Σ (θ − θ_rest)² over the estimated joint angles (not the root).

    A broad anatomical prior (σ = 150° by default): it hardly moves a limb the
    silhouettes see, but brings back one they cannot (an arm hidden behind
    the torso), which would otherwise wander anywhere inside the silhouette.
    """
    angles = np.zeros(len(model.param_names), bool)
    angles[6: model.n_joint] = True
    return reference_pull(params, model.rest_pose(), columns, sigma, only=angles)
