import json

import numpy as np
import pytest

from silpose.engine import BodyModel, Camera, project_model
from silpose.engine import superquadric as sq
from silpose.engine.anatomy import ROOT_DOFS


@pytest.fixture(scope="module")
def model():
    return BodyModel.default()


def random_pose(model, rng, spread=0.8):
    lo, hi = model.limits
    x = model.rest_pose()
    j = slice(0, model.n_joint)
    u = rng.uniform(0.5 - spread / 2, 0.5 + spread / 2, model.n_joint)
    x[j] = lo[j] + (hi[j] - lo[j]) * u
    x[[0, 1, 2]] = rng.uniform(-0.3, 0.3), 1.0 + rng.uniform(-0.1, 0.1), rng.uniform(-0.5, 0.5)
    x[model.index["root_ry"]] = rng.uniform(-np.pi, np.pi)
    x[model.index["root_rx"]] = rng.uniform(-0.4, 0.4)
    x[model.index["root_rz"]] = rng.uniform(-0.4, 0.4)
    return x


def test_layout(model):
    assert len(model.parts) >= 15
    assert model.param_names[:3] == ["root_tx", "root_ty", "root_tz"]
    assert model.n_joint >= 32  # 6 root + 26 or more angles
    assert model.proportion_slice.stop - model.proportion_slice.start == 8
    assert model.shape_slice.stop - model.shape_slice.start == 9 * len(model.parts)
    assert model.estimated.sum() == model.n_joint and model.estimated[: model.n_joint].all()
    assert model.n_nodes >= 5000
    lo, hi = model.limits
    assert lo.shape == hi.shape == (len(model.param_names),) and np.all(lo < hi)


def test_rest_pose(model):
    x = model.rest_pose()
    lo, hi = model.limits
    assert np.all((lo <= x) & (x <= hi))
    v = model.mesh(x).vertices
    assert v[:, 1].min() == pytest.approx(0.0, abs=1e-12)  # feet on the ground plane
    assert 1.6 < v[:, 1].max() < 2.0                          # a person's height
    J = dict(zip(model.joint_names, model.joint_positions(x)))
    assert abs(J["root"][0]) < 1e-12 and abs(J["root"][2]) < 1e-12  # at the world origin
    assert J["l_toe"][2] > J["l_ankle"][2] + 0.05            # facing +z
    assert J["l_shoulder"][0] > 0 > J["r_shoulder"][0]         # left towards +x
    # arms slightly away from the body: hands further out than shoulders, but not raised
    assert J["l_wrist"][0] > J["l_shoulder"][0] + 0.03 and J["l_wrist"][1] < J["l_elbow"][1]


def test_every_part_is_a_closed_outward_mesh(model):
    x = model.rest_pose()
    v = model.mesh(x).vertices.reshape(len(model.parts), -1, 3)
    for i in range(len(model.parts)):
        assert sq.signed_volume(v[i], model.grid.triangles) > 0


def test_bent_elbow_puts_the_wrist_where_trigonometry_says(model):
    theta = np.radians(90.0)
    x = model.pose(l_shoulder_z=0.0, l_elbow=theta)
    J = dict(zip(model.joint_names, model.joint_positions(x)))
    shoulder = J["l_shoulder"]
    elbow = shoulder + (0, -0.30, 0)
    np.testing.assert_allclose(J["l_elbow"], elbow, atol=1e-12)
    np.testing.assert_allclose(J["l_wrist"], elbow + 0.26 * np.array([0, -np.cos(theta), np.sin(theta)]),
                               atol=1e-12)
    # abduction swings the upper arm outwards in the frontal plane, both sides alike
    a = np.radians(30.0)
    x = model.pose(l_shoulder_z=a, r_shoulder_z=a)
    J = dict(zip(model.joint_names, model.joint_positions(x)))
    np.testing.assert_allclose(J["l_elbow"] - J["l_shoulder"], 0.30 * np.array([np.sin(a), -np.cos(a), 0]), atol=1e-12)
    np.testing.assert_allclose(J["r_elbow"] - J["r_shoulder"], 0.30 * np.array([-np.sin(a), -np.cos(a), 0]), atol=1e-12)


def test_root_heading_turns_the_body(model):
    x = model.pose(root_ry=np.pi / 2)
    J = dict(zip(model.joint_names, model.joint_positions(x)))
    root = J["root"]
    # facing +x after a quarter turn about +y: the left side now points to -z
    assert J["l_shoulder"][2] < root[2] - 0.1 and abs(J["l_shoulder"][0] - root[0]) < 1e-9
    assert J["l_toe"][0] > root[0] + 0.05


@pytest.mark.parametrize("seed", range(4))
def test_analytic_jacobians_match_central_differences(model, seed):
    rng = np.random.default_rng(seed)
    x = random_pose(model, rng)
    cam = Camera.look_at((0.4, 1.3, 4.5), (0, 0.9, 0), width=640, height=480)
    cols = np.flatnonzero(model.estimated)
    if seed == 3:  # also proportions and some shape parameters, "when asked"
        extra = [model.index[n] for n in ("l_thigh.a2", "chest.bend_k", "head.e1", "l_forearm.taper_x")]
        cols = np.r_[cols, np.arange(model.proportion_slice.start, model.proportion_slice.stop), extra]
    J = project_model(model, x, cam, columns=cols).jacobian.dense
    for k, c in enumerate(cols):
        h = 1e-6
        up, dn = x.copy(), x.copy()
        up[c] += h
        dn[c] -= h
        num = (project_model(model, up, cam, jacobian=False).xy
               - project_model(model, dn, cam, jacobian=False).xy) / (2 * h)
        scale = np.abs(num).max()
        if scale < 1e-9:
            assert np.abs(J[:, :, k]).max() < 1e-6, model.param_names[c]
            continue
        rel = np.abs(J[:, :, k] - num).max() / scale
        assert rel < 1e-4, (model.param_names[c], rel)


def _kinematics_ref(model, x):
    """Part frames and twists part by part, parents first, one rotation at a time."""
    def rotation(axis, angle):
        b, c = (axis + 1) % 3, (axis + 2) % 3
        R = np.eye(3)
        R[b, b] = R[c, c] = np.cos(angle)
        R[c, b], R[b, c] = np.sin(angle), -np.sin(angle)
        return R

    frames, joints, twists = [], [], [np.r_[0, 0, 0, e] for e in np.eye(3)]
    for part in model.parts:
        if part.parent is None:
            R, o, dofs = np.eye(3), x[:3], ROOT_DOFS[3:]
        else:
            p = model.part_index[part.parent]
            R, offset, dofs = frames[p], np.array(part.offset, dtype=float), part.dofs
            for name, comp, coef in part.proportions:
                offset[comp] = coef * x[model.index[name]]
                twists.append(np.r_[0, 0, 0, coef * R[:, comp]])
            o = joints[p] + R @ offset
        for d in dofs:
            w = d.sign * R[:, d.axis]
            twists.append(np.r_[w, np.cross(o, w)])
            R = R @ rotation(d.axis, d.sign * x[model.index[d.name]])
        frames.append(R)
        joints.append(o)
    return np.array(frames), np.array(joints), np.array(twists).T


@pytest.mark.parametrize("seed", range(3))
def test_kinematics_match_a_part_by_part_chain(model, seed):
    rng = np.random.default_rng(seed)
    x = random_pose(model, rng)
    lo, hi = model.limits
    props = model.proportion_slice
    x[props] = rng.uniform(lo[props], hi[props])
    kin = model.kinematics(x)
    R, o, tw = _kinematics_ref(model, x)
    np.testing.assert_allclose(kin.rotation, R, rtol=0, atol=1e-12)
    np.testing.assert_allclose(kin.origin, o, rtol=0, atol=1e-12)
    np.testing.assert_allclose(kin.twists, tw, rtol=0, atol=1e-12)
    assert kin.twists.shape == (6, len(kin.twist_param)) == (6, len(kin.twist_part))


def test_jacobian_column_subsets_agree(model):
    """Any set of columns, in any order, first or again (cached), gives the same columns."""
    x = random_pose(model, np.random.default_rng(5))
    cam = Camera.look_at((0.4, 1.3, 4.5), (0, 0.9, 0), width=640, height=480)
    every = np.r_[np.flatnonzero(model.estimated), np.arange(model.proportion_slice.start, model.proportion_slice.stop)]
    J = project_model(model, x, cam, columns=every).jacobian.dense
    subsets = [[model.index[n] for n in ("hip_x", "l_elbow", "root_tx", "clavicle_y")], [model.index["root_ry"]],
               every[::-1]]
    for cols in subsets + subsets:
        sub = project_model(model, x, cam, columns=cols).jacobian.dense
        np.testing.assert_allclose(sub, J[:, :, [list(every).index(c) for c in cols]], rtol=1e-12, atol=1e-12)


def test_pose_json_roundtrip(model, tmp_path):
    rng = np.random.default_rng(7)
    x = random_pose(model, rng)
    path = tmp_path / "pose.json"
    model.save_pose(path, x)
    data = json.loads(path.read_text())
    assert data["units"] == "deg" and data["l_elbow"] == pytest.approx(np.degrees(x[model.index["l_elbow"]]))
    np.testing.assert_allclose(model.load_pose(path), x, atol=1e-12)
    shape_names = [n for n in model.param_names if n.startswith("chest.")]
    y = model.from_json_dict({"chest.a1": 0.2, "hip_x": 0.1})
    assert y[model.index["chest.a1"]] == 0.2 and len(shape_names) == 9


@pytest.mark.parametrize("data,match", [
    ({"elbow_left": 1.0}, "unknown parameter"),
    ({"units": "deg", "l_knee": 200}, "outside its limits"),
    ({"l_knee": "bent"}, "not a number"),
    ({"units": "grad"}, "units"),
    ([1, 2], "JSON object"),
])
def test_pose_loader_rejects_bad_input(model, data, match):
    with pytest.raises(ValueError, match=match):
        model.from_json_dict(data)


def test_check_rejects_bad_vectors(model):
    x = model.rest_pose()
    with pytest.raises(ValueError, match="shape"):
        model.check(x[:-1])
    y = x.copy()
    y[5] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        model.check(y)
    with pytest.raises(ValueError, match="unknown parameter"):
        model.pose(nose=1.0)
    lo, _ = model.limits
    y = x.copy()
    y[model.index["l_elbow"]] = -1.0
    with pytest.raises(ValueError, match="l_elbow"):
        model.check(y)
    assert model.check(y, clip=True)[model.index["l_elbow"]] == lo[model.index["l_elbow"]]


def test_default_proportions_match_the_parts_rest_offsets(model):
    x = model.rest_pose()
    for part in model.parts:
        for name, comp, coef in part.proportions:
            assert coef * x[model.index[name]] == pytest.approx(part.offset[comp]), (part.name, name)


@pytest.mark.parametrize("seed", range(3))
def test_back_face_culling_keeps_the_picture(model, seed):
    from silpose.kernels import rasterize

    x = random_pose(model, np.random.default_rng(seed))
    cam = Camera.look_at((0.4, 1.3, 4.5), (0, 0.9, 0), width=320, height=240)
    p = cam.project(model.mesh(x).vertices)
    full = rasterize(p.xy, p.depth, model.triangles, cam.shape)
    front = rasterize(p.xy, p.depth, model.triangles, cam.shape, cull=1)
    assert np.array_equal(full.mask, front.mask)
    np.testing.assert_allclose(full.depth[full.mask], front.depth[full.mask], rtol=1e-6)
