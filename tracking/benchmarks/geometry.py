"""Forward kinematics, all mesh nodes and all analytic node Jacobians (issue: foundation)."""

import numpy as np

from silpose.engine import BodyModel, Camera, project_model
from silpose.tracking.bench import compare, suite


def _numpy_projection(cam: Camera, X: np.ndarray) -> np.ndarray:
    Xc = X @ cam.R.T + cam.t
    return np.stack([cam.fx * Xc[:, 0] / Xc[:, 2] + cam.cx, cam.fy * Xc[:, 1] / Xc[:, 2] + cam.cy], -1)


def _finite_difference_jacobian(model: BodyModel, x: np.ndarray, cam: Camera, cols: np.ndarray) -> np.ndarray:
    """The peer: central differences of plain-numpy forward kinematics and projection."""
    J = np.empty((model.n_nodes, 2, cols.size))
    for k, c in enumerate(cols):
        h = 1e-6
        up, dn = x.copy(), x.copy()
        up[c] += h
        dn[c] -= h
        J[:, :, k] = (_numpy_projection(cam, model.mesh(up).vertices)
                      - _numpy_projection(cam, model.mesh(dn).vertices)) / (2 * h)
    return J


@suite("geometry")
def node_jacobians(quick: bool):
    model = BodyModel.default(*((8, 12) if quick else (15, 24)))
    rng = np.random.default_rng(0)
    x = model.rest_pose()
    lo, hi = model.limits
    j = slice(6, model.n_joint)
    x[j] = lo[j] + (hi[j] - lo[j]) * rng.uniform(0.3, 0.7, model.n_joint - 6)
    cam = Camera.look_at((0, 1.0, 4.0), (0, 0.9, 0), width=640, height=480)
    cols = np.flatnonzero(model.estimated)
    ours = project_model(model, x, cam, dense=True).jacobian.dense
    peer = _finite_difference_jacobian(model, x, cam, cols)
    err = float(np.abs(ours - peer).max() / np.abs(peer).max())
    size = f"{model.n_nodes} nodes x {cols.size} params"
    return compare("geometry", "FK + nodes + Jacobians", size, {
        "silpose (twists, Taichi)": lambda: project_model(model, x, cam, dense=True),
        "numpy central differences": lambda: _finite_difference_jacobian(model, x, cam, cols),
    }, repeats=3 if quick else 9, accuracy={"silpose (twists, Taichi)": {"max_rel_diff_to_fd": err}})
