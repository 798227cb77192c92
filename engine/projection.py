"""Image points r_i(x) of every mesh node and their Jacobians J_i = ∂r_i/∂x (paper 2.2, eq. 12–13).

A node p with camera Jacobian C = ∂r/∂p (2×3) moves under the twist (ω, v0)
of a parameter with velocity ω × p + v0, so its image Jacobian column is

    C (ω × p + v0),

for the nodes of the parameter's subtree (which twists move which nodes, into
which column, is built once per column set: :meth:`BodyModel.articulation`).
The fit keeps this product as factors (C per node, the twists per part:
:class:`~silpose.engine.jacobian.NodeJacobian`); the explicit (N, 2, K) array
comes from one data-parallel kernel
(:func:`silpose.kernels.projection.project_articulated`). Shape parameters
x_d, when estimated, move only their own part's nodes; their columns are
central differences of the superquadric in the part frame, rotated to the
world (cheap: one part's nodes per parameter).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from silpose.kernels.projection import project_articulated

from . import superquadric as sq
from .body import BodyModel, Kinematics
from .camera import Camera
from .jacobian import NodeJacobian


@dataclass(frozen=True)
class ModelProjection:
    """A body projected through a camera: everything the likelihood terms need per view."""

    vertices: np.ndarray   # (N, 3) world nodes p_i(x)
    xy: np.ndarray         # (N, 2) image points r_i(x), pixels
    depth: np.ndarray      # (N,) camera depth
    in_front: np.ndarray   # (N,) bool
    jacobian: NodeJacobian | None  # ∂r_i/∂x for the ``columns``
    columns: np.ndarray    # (K,) parameter indices of the Jacobian's columns


def project_model(model: BodyModel, params, camera: Camera, *, columns=None, jacobian: bool = True,
                  dense: bool = False, kinematics: Kinematics | None = None) -> ModelProjection:
    """Project all nodes and, if asked, their analytic Jacobians for ``columns``.

    ``columns`` are parameter indices (default: ``model.estimated``);
    ``kinematics`` may pass ``model.kinematics(params)`` when the caller has it.
    The Jacobian comes as factors (:class:`~silpose.engine.jacobian.NodeJacobian`);
    ``dense`` also computes the (N, 2, K) array, ``jacobian.dense``, in the same
    kernel launch as the projection (otherwise it is computed when first asked).
    """
    return project_models(model, [params], camera, columns=columns, jacobian=jacobian, dense=dense,
                          kinematics=None if kinematics is None else [kinematics])[0]


def project_models(model: BodyModel, params, camera, *, columns=None, jacobian: bool = True,
                   dense: bool = False, kinematics=None) -> list[ModelProjection]:
    """:func:`project_model` for B parameter vectors ``params`` (B, P) at once: one kernel launch.

    ``camera`` is one :class:`Camera` for all, or a list of B, one per member (the views of a
    scene: the same pose may come once per camera). ``kinematics``, optional, is the list of
    their ``model.kinematics``. The members' arrays are views of batch-wide arrays, which their
    Jacobians share (:func:`~silpose.engine.jacobian.normal_equations` sums over all in one launch).
    """
    xs = [model.check(x) for x in params]
    cols = np.flatnonzero(model.estimated) if columns is None else np.asarray(columns, dtype=int)
    kins = kinematics or [model.kinematics(x) for x in xs]
    cams = list(camera) if isinstance(camera, (list, tuple)) else [camera]
    if len(cams) not in (1, len(xs)):
        raise ValueError(f"got {len(cams)} cameras for {len(xs)} parameter vectors: give one, or one for each")
    if all(c is cams[0] for c in cams):
        cams = cams[:1]                   # one camera row serves them all
    cam = tuple(np.array([getattr(c, a) for c in cams]) for a in ("fx", "fy", "cx", "cy", "R", "t"))
    near = np.array([c.near for c in cams])
    art = model.articulation(cols)
    locals_ = [model.local_nodes(x) for x in xs]
    shared = all(p is locals_[0] for p in locals_)   # the shapes' cache: one array while the shapes agree
    local = locals_[0].reshape(-1, 3) if shared else np.stack(locals_).reshape(len(xs), -1, 3)
    rotation = np.stack([k.rotation for k in kins])
    origin = np.stack([k.origin for k in kins])
    twists = np.stack([k.twists for k in kins])

    def articulated(b, with_jacobian):   # the mesh A(x_a, x_i, D_p) placed and projected in one kernel
        every = slice(None) if b is None else b  # (all members, or member b alone)
        one = slice(None) if b is None or len(cams) == 1 else slice(b, b + 1)   # (its camera)
        return project_articulated(local if shared else local[every], rotation[every], origin[every],
                                   *(c[one] for c in cam), articulation=art, twists=twists[every],
                                   near=near[one], jacobian=with_jacobian)

    verts, xy, depth, C, J = articulated(None, jacobian and dense)
    front = depth > near[:, None]
    if not jacobian:
        return [ModelProjection(verts[b], xy[b], depth[b], front[b], None, cols) for b in range(len(xs))]
    shape = np.flatnonzero((cols >= model.shape_slice.start) & (cols < model.shape_slice.stop))
    batch = (verts.reshape(-1, 3), C.reshape(-1, 2, 3))
    twist_matrices = art.twist_matrix(twists)       # (B, G, 6, K), every member's at once
    out = []
    for b, (x, kin) in enumerate(zip(xs, kins)):
        extra = None
        if shape.size:
            extra = np.zeros((model.n_nodes, 2, cols.size))
            for k in shape:
                extra[:, :, k] = _shape_column(model, x, kin, C[b], cols[k])

        def dense_jacobian(b=b, extra=extra):
            full = articulated(b, True)[4] if J is None else J[b]
            return full if extra is None else full + extra

        factors = NodeJacobian(verts[b], C[b], model.vertex_part, lambda b=b: twist_matrices[b],
                               extra=extra, dense=dense_jacobian, batch=(*batch, b * model.n_nodes))
        out.append(ModelProjection(verts[b], xy[b], depth[b], front[b], factors, cols))
    return out


def _shape_column(model, x, kin, C, c) -> np.ndarray:
    """∂r/∂x_d for one shape parameter: central differences of its part's superquadric."""
    part, k = divmod(c - model.shape_slice.start, 9)
    shape = x[model.shape_slice].reshape(-1, 9)[part]
    h = 1e-6 * max(1.0, abs(shape[k]))
    up, dn = shape.copy(), shape.copy()
    up[k] += h
    dn[k] -= h
    d_world = (sq.surface(up, model.grid) - sq.surface(dn, model.grid)) / (2 * h) @ kin.rotation[part].T
    column = np.zeros((model.n_nodes, 2))
    nodes = slice(part * model.grid.n_nodes, (part + 1) * model.grid.n_nodes)
    column[nodes] = np.einsum("nij,nj->ni", C[nodes], d_world)
    return column
