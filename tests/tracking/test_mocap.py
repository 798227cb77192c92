"""Motion-capture ground truth: the clips' kinematics, the retarget, the source, the CLI.

The clip kinematics are checked against pybullet itself, an independent
implementation of the same URDF; the retarget against the clip it follows.
"""

import numpy as np
import pytest

pytest.importorskip("pybullet")

from silpose.engine import BodyModel                                     # noqa: E402
from silpose.errors import UserError                                     # noqa: E402
from silpose.tracking.mocap import MocapSource, clip_names, load_clip    # noqa: E402
from silpose.tracking.mocap.clips import forward_kinematics, humanoid    # noqa: E402
from silpose.tracking.mocap.clips import CLIP_TO_BODY, URDF_SCALE        # noqa: E402
from silpose.tracking.mocap.retarget import retarget                     # noqa: E402
from silpose.tracking.sources import open_source                         # noqa: E402

FRAMES = 60


def test_forward_kinematics_matches_pybullet():
    import pybullet as p
    import pybullet_data

    clip = load_clip("walk")
    row = clip.frames[7]
    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(pybullet_data.getDataPath() + "/humanoid/humanoid.urdf", globalScaling=URDF_SCALE,
                          useFixedBase=False, physicsClientId=cid)
        wxyz = lambda q: [q[1], q[2], q[3], q[0]]                      # noqa: E731  clip (w,x,y,z) → pybullet
        p.resetBasePositionAndOrientation(body, row[1:4], wxyz(row[4:8]), physicsClientId=cid)
        names = {p.getJointInfo(body, j, physicsClientId=cid)[12].decode(): j
                 for j in range(p.getNumJoints(body, physicsClientId=cid))}
        col = 8
        from silpose.tracking.mocap.clips import CLIP_JOINTS
        for joint in CLIP_JOINTS:
            j = names[joint]
            if joint.endswith(("knee", "elbow")):
                p.resetJointState(body, j, row[col], physicsClientId=cid)
                col += 1
            else:
                p.resetJointStateMultiDof(body, j, wxyz(row[col:col + 4]), physicsClientId=cid)
                col += 4
        R, o = forward_kinematics(row)
        hum = humanoid()
        for link in ("left_knee", "right_ankle", "left_wrist", "neck", "right_shoulder"):
            state = p.getLinkState(body, names[link], computeForwardKinematics=True, physicsClientId=cid)
            np.testing.assert_allclose(o[0, hum.links.index(link)], CLIP_TO_BODY @ np.array(state[4]), atol=1e-6)
    finally:
        p.disconnect(cid)


@pytest.fixture(scope="module")
def walk_fit():
    model = BodyModel.default(rings=6, segments=8)
    clip = load_clip("walk")
    R, o = forward_kinematics(clip.frames[: clip.period])
    return model, R, retarget(model, model.rest_pose(), R, o)


def _local_change_deg(R, link):
    """The clip's rotation of ``link`` relative to its parent, frame to frame (°)."""
    hum = humanoid()
    i = hum.links.index(link)
    local = R[:, i] if hum.parent[i] < 0 else np.einsum("fji,fjk->fik", R[:, hum.parent[i]], R[:, i])
    d = np.einsum("fji,fjk->fik", local[:-1], local[1:])
    return np.degrees(np.arccos(np.clip((np.trace(d, axis1=1, axis2=2) - 1) / 2, -1, 1)))


def test_retarget_follows_the_clip_within_limits_and_smoothly(walk_fit):
    model, R, fit = walk_fit
    assert fit.segment_deg.mean() < 3 and fit.worst_deg.max() < 15      # the segments' orientations
    assert fit.joint_mm.mean() < 60                                     # (includes the proportions' difference)
    assert not fit.binding
    for x in fit.params:
        model.check(x)                                                   # within every limit
    groups = {"root": "root_r", "chest": "lumbar", "neck": "neck_"}
    groups.update({f"{side}_{j}": f"{side[0]}_{j}" for side in ("left", "right")
                   for j in ("hip", "knee", "ankle", "shoulder", "elbow")})
    for link, prefix in groups.items():
        cols = [i for i, n in enumerate(model.param_names[: model.n_joint]) if n.startswith(prefix)]
        ours = np.degrees(np.abs(np.angle(np.exp(1j * np.diff(fit.params[:, cols], axis=0))))).max(1)
        calm = _local_change_deg(R, link) < 20
        assert calm.sum() >= len(calm) - 2
        assert ours[calm].max() < 20, link


@pytest.fixture(scope="module")
def walk():
    return MocapSource("walk", views=4, frames=FRAMES)


def test_truth_walks(walk):
    model = walk.model
    xs = np.array([walk.truth(i) for i in range(FRAMES)])
    root = xs[:, :3]
    assert np.linalg.norm(root[-1, [0, 2]] - root[0, [0, 2]]) > 1.5           # travels (2 s of walking)
    assert np.abs(np.diff(root, axis=0)).max() < 0.1                           # also across the loop
    period = walk.clip.period
    swings = {}
    for knee in ("l_knee", "r_knee"):
        k = np.degrees(xs[:, model.index[knee]])
        assert k.max() - k.min() > 35                                          # bends and straightens
        assert np.abs(k[period:] - k[: FRAMES - period]).max() < 3              # through its cycle, again
        swings[knee] = np.flatnonzero((k[1:-1] > k[:-2]) & (k[1:-1] >= k[2:]) & (k[1:-1] > k.min() + 25)) + 1
    left, right = swings["l_knee"], swings["r_knee"]
    assert len(left) + len(right) >= 3 and left[0] < right[0] < left[1]          # the legs swing in turn
    np.testing.assert_allclose(walk.truth_joints(40), model.joint_positions(xs[40]))
    BodyModel.default().check(xs[0])                                           # the tracker's layout


def test_four_calibrated_views_see_the_whole_motion(walk):
    assert walk.views == 4 and len(walk.cameras) == 4 and walk.camera is walk.cameras[0]
    centres = np.array([c.center for c in walk.cameras])
    assert np.allclose(centres[:, 1], 2.0)
    square = centres[:, [0, 2]] - np.asarray(walk.centre)
    assert np.allclose(np.abs(square), walk.half_size) and walk.half_size >= 2.0
    for i in range(0, FRAMES, 6):
        verts = walk.model.mesh(walk.truth(i)).vertices
        for cam in walk.cameras:
            xy = cam.project(verts).xy
            assert (xy >= 0).all() and (xy[:, 0] < cam.width).all() and (xy[:, 1] < cam.height).all()
    images = walk.frames(5)
    assert len(images) == 4 and images[0].image.shape == (480, 640, 3)
    assert np.array_equal(images[1].image, walk.frame(5, 1).image)              # deterministic
    assert walk.background.shape == (480, 640, 3)


def test_open_source_and_unknown_clip():
    src = open_source("mocap:run", frames=3)
    assert isinstance(src, MocapSource) and len(src) == 3 and src.views == 1
    with pytest.raises(UserError, match="unknown motion clip 'nope'; available: .*walk"):
        open_source("mocap:nope")
    assert "walk" in clip_names()


def test_cli_tracks_and_logs_the_ground_truth(tmp_path):
    from silpose.tracking.cli import main
    from silpose.tracking.log import read_log

    out = tmp_path / "run.mcap"
    assert main(["track", "mocap:walk", "--frames", "3", "-o", str(out), "--no-images"]) == 0
    truth = [f.ground_truth for f in read_log(out)]
    src = MocapSource("walk", frames=3)
    assert len(truth) == 3
    np.testing.assert_allclose(truth[2]["joints"], src.truth_joints(2))
    assert "errors" in truth[0]
