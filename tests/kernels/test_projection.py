import numpy as np
import pytest

from silpose.kernels import projection as P

# A small tree: group 0 is the root, 1 and 2 hang from it, 3 from 2.
MOVES = np.array([[1, 0, 0, 0], [1, 1, 0, 0], [1, 0, 1, 0], [1, 0, 1, 1]], np.int32)
CAMERA = {"fx": 500.0, "fy": 480.0, "cx": 320.0, "cy": 240.0, "R": np.eye(3), "t": np.array([0.0, 0.0, 4.0])}


def _articulated_ref(points, group, twists, twist_group, twist_column, n_columns, near=1e-3):
    """∂xy/∂θ in numpy: C (ω × p + v0) summed per column over the twists that move each point."""
    xy, depth, C = P.pinhole_project(points, **CAMERA, near=near, jacobian=True)
    J = np.zeros((len(points), 2, n_columns))
    for t in range(twists.shape[1]):
        if twist_column[t] < 0:
            continue
        vel = np.cross(twists[:3, t], points) + twists[3:, t]
        moved = MOVES[group, twist_group[t]] != 0
        J[:, :, twist_column[t]] += np.einsum("nij,nj->ni", C, vel) * moved[:, None]
    return xy, depth, C, J


@pytest.mark.parametrize("seed", range(3))
def test_articulated_jacobians_match_numpy(seed):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-1, 1, (200, 3))
    points[:3, 2] = [-4.0, -4.0 + 1e-4, -5.0]                # at, nearer than ``near`` and behind the camera
    group = rng.integers(0, 4, 200)
    group[:3] = 0                                            # in group 0, whose frame is the identity
    twist_group = np.array([0, 0, 1, 2, 2, 3, 1, 3])
    twist_column = np.array([0, 1, 2, 3, -1, 4, 5, 5])       # 4: not asked for; 5: shared by two twists
    twists = rng.normal(size=(6, 8))
    art = P.articulation(group, twist_group, MOVES, twist_column, 7)  # column 6: no twist
    rotation = np.linalg.qr(rng.normal(size=(4, 3, 3)))[0]            # each group's frame
    origin = rng.normal(size=(4, 3))
    rotation[0], origin[0] = np.eye(3), 0.0                           # the three special points exactly
    local = np.einsum("nji,nj->ni", rotation[group], points - origin[group])
    out = P.project_articulated(local, rotation, origin, **CAMERA, articulation=art, twists=twists)
    ref = (points, *_articulated_ref(points, group, twists, twist_group, twist_column, 7))
    X, xy, depth, C, J = out
    for name, got, want in zip(("X", "xy", "depth", "C", "J"), out, ref):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-9, err_msg=name)
    no_j = P.project_articulated(local, rotation, origin, **CAMERA, articulation=art, twists=twists, jacobian=False)
    assert no_j[4] is None
    for got, want in zip(no_j[:4], out[:4]):
        np.testing.assert_array_equal(got, want)
    assert not J[:, :, 6].any() and not J[:3].any() and np.isnan(xy[0]).all()


def test_articulation_lists_each_groups_columns_once():
    art = P.articulation(np.arange(4), [0, 2, 3, 3], MOVES, [1, 0, 2, 2], 3)
    assert art.column.tolist() == [[1, 1, 0, 0], [1, 1, 0, 0], [2, 0, 1, 0], [3, 0, 1, 2]]
    assert art.twist.shape == (12, 2)              # column 2 of group 3 sums two twists
    assert sorted(art.twist[11]) == [2, 3] and art.twist[0].tolist() == [0, 4]


def test_articulation_defaults_and_bad_input():
    art = P.articulation([0, 1], [0, 1], MOVES)
    assert art.n_columns == 2 and art.n_twists == 2
    frames = (np.tile(np.eye(3), (4, 1, 1)), np.zeros((4, 3)))
    *_, J = P.project_articulated([[0, 0, 1.0], [0.1, 0, 1.0]], *frames, **CAMERA, articulation=art,
                                  twists=np.eye(6)[:, :2])
    assert J.shape == (2, 2, 2) and not J[0, :, 1].any() and J[1, :, 1].any()
    with pytest.raises(ValueError, match="point_group"):
        P.articulation([0, 4], [0, 1], MOVES)
    with pytest.raises(ValueError, match="n_columns"):
        P.articulation([0, 1], [0, 1], MOVES, [0, 2], 2)
    with pytest.raises(ValueError, match="twists"):
        P.project_articulated(np.zeros((2, 3)), *frames, **CAMERA, articulation=art, twists=np.zeros((6, 3)))
    with pytest.raises(ValueError, match="rows"):
        P.project_articulated(np.zeros((3, 3)), *frames, **CAMERA, articulation=art, twists=np.zeros((6, 2)))
    with pytest.raises(ValueError, match="rotation"):
        P.project_articulated(np.zeros((2, 3)), np.eye(3), frames[1], **CAMERA, articulation=art,
                              twists=np.zeros((6, 2)))
