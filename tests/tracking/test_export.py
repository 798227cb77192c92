"""Exports of a run log: BVH read back by the ``bvh`` package and rebuilt by our own
forward kinematics, TRC's OpenSim header and markers, CSV/JSON through the CLI."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from silpose.engine import BodyModel
from silpose.errors import UserError
from silpose.tracking.cli import main
from silpose.tracking.log import FrameRecord, RunLog
from silpose.tracking.log.export import export, read_motion

bvh = pytest.importorskip("bvh", reason="the bvh package (test extra) reads the BVH back")

FPS = 25.0
FAILED, NO_PERSON = 2, 3  # frames without a good fit
#: End Site of each leaf joint: the model's end point it stands for.
END_OF = {"skull": "head_top", "l_wrist": "l_fingertip", "r_wrist": "r_fingertip",
          "l_ankle": "l_toe", "r_ankle": "r_toe"}


@pytest.fixture(scope="module")
def model() -> BodyModel:
    return BodyModel.default(rings=4, segments=6)


@pytest.fixture(scope="module")
def poses(model) -> np.ndarray:
    """Six poses: every joint angle drawn across its whole range, the root anywhere,
    non-default proportions and shape (shared by the frames, as the tracker keeps them)."""
    rng = np.random.default_rng(7)
    lo, hi = model.limits
    base = model.rest_pose()
    base[model.proportion_slice] = rng.uniform(lo, hi)[model.proportion_slice]
    shape = base[model.shape_slice].reshape(-1, 9)
    shape[:, :3] *= rng.uniform(0.8, 1.2, (len(shape), 3))
    base[model.shape_slice] = shape.ravel()
    out = np.tile(base, (6, 1))
    j = slice(6, model.n_joint)
    out[:, j] = rng.uniform(lo[j], hi[j], (6, model.n_joint - 6))
    out[:, 0:3] = rng.uniform([-2, 0.5, -3], [2, 1.5, 3], (6, 3))
    out[:, 3] = rng.uniform(-np.pi, np.pi, 6)
    out[:, 4:6] = rng.uniform(-0.6, 0.6, (6, 2))
    return out


def write_log(path, model, poses, *, fps=FPS, statuses=None):
    meta = {"source": {"name": "synthetic", "fps": fps},
            "model": {"parts": [p.name for p in model.parts], "rings": model.rings,
                      "segments": model.segments}}
    with RunLog(path, metadata=meta, images=False) as log:
        for i, x in enumerate(poses):
            status = (statuses[i] if statuses else
                      "failed" if i == FAILED else "no_person" if i == NO_PERSON else "converged")
            names, params = ([], []) if status == "no_person" else (model.param_names, x.tolist())
            log.write_frame(FrameRecord(i, i / FPS, {"index": i, "time_s": i / FPS, "param_names": names,
                                                     "params": params, "status": status, "iou": 0.9}))
    return path


@pytest.fixture(scope="module")
def run(tmp_path_factory, model, poses):
    return write_log(tmp_path_factory.mktemp("export") / "run.mcap", model, poses)


def expected_params(poses) -> np.ndarray:
    """The logged poses, the failed and empty frames interpolated between frames 1 and 4."""
    out = poses.copy()
    for k, i in enumerate((FAILED, NO_PERSON), 1):
        out[i] = poses[1] + (poses[4] - poses[1]) * k / 3
    return out


# ----------------------------------------------------------------------------- BVH, independently
def rot(axis: str, deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    i, j = {"X": (1, 2), "Y": (2, 0), "Z": (0, 1)}[axis]
    m = np.eye(4)
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


def translate(v) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = v
    return m


def bvh_joint_positions(doc, frame: int, scale: float) -> dict[str, np.ndarray]:
    """World positions (metres) of every joint and End Site of one frame, by the BVH
    convention: a joint is its parent, moved by its OFFSET, turned by its channels in
    the order listed (the root also moved by its position channels)."""
    world: dict[str, np.ndarray] = {}
    out = {}
    for name in doc.get_joints_names():
        channels = doc.joint_channels(name)
        values = [float(v) for v in doc.frame_joint_channels(frame, name, channels)]
        parent = doc.joint_parent(name)
        m = (np.eye(4) if parent is None else world[parent.name]) @ translate(doc.joint_offset(name))
        for ch, v in zip(channels, values):
            m = m @ (translate(np.eye(3)["XYZ".index(ch[0])] * v) if ch.endswith("position") else rot(ch[0], v))
        world[name] = m
        out[name] = m[:3, 3] / scale
        for site in doc.get_joint(name).filter("End"):
            out[END_OF[name]] = (m @ np.append([float(v) for v in site["OFFSET"]], 1.0))[:3] / scale
    return out


def test_bvh_reproduces_the_models_joints(run, model, poses, tmp_path):
    out = tmp_path / "run.bvh"
    assert main(["log", "export", str(run), "--format", "bvh", "-o", str(out)]) == 0
    doc = bvh.Bvh(out.read_text())
    assert doc.nframes == len(poses)
    assert doc.frame_time == pytest.approx(1 / FPS, abs=1e-8)
    assert len(doc.get_joints_names()) == len(model.parts)
    assert doc.joint_channels("root")[:3] == ["Xposition", "Yposition", "Zposition"]
    assert all(len(doc.joint_channels(n)) == 3 for n in doc.get_joints_names()[1:])
    want = expected_params(poses)
    worst = 0.0
    for f in range(len(poses)):
        got = bvh_joint_positions(doc, f, scale=100.0)
        truth = dict(zip(model.joint_names, model.joint_positions(want[f])))
        assert got.keys() == truth.keys()
        worst = max(worst, max(np.linalg.norm(got[k] - truth[k]) for k in truth))
    assert worst < 1e-3, f"BVH joints {worst * 1e3:.4f} mm from the model's"


def test_bvh_metres_and_rest_pose_upright_facing_forward(tmp_path, model):
    rest = model.rest_pose()[None]
    run = write_log(tmp_path / "rest.mcap", model, np.repeat(rest, 5, 0))
    doc = bvh.Bvh(export(run, "bvh", units="m").text)
    p = bvh_joint_positions(doc, 0, scale=1.0)
    assert p["head_top"][1] > p["root"][1] > p["l_ankle"][1] > p["l_toe"][1] - 0.1
    assert min(p["l_toe"][1], p["r_toe"][1]) == pytest.approx(0.0, abs=0.05)  # stands on y = 0
    assert p["l_toe"][2] > p["l_ankle"][2] and p["r_toe"][2] > p["r_ankle"][2]  # faces +z
    assert p["l_shoulder"][0] > p["r_shoulder"][0]  # its left towards +x


def test_blender_imports_the_bvh(run, model, poses, tmp_path):
    """Blender's own importer (headless), at its defaults (BVH y up, -z forward): one bone
    per joint, one frame per logged frame at the source's rate, and every joint where the
    model puts it, mapped to Blender's z-up axes (x, -z, y): upright, facing Blender's front."""
    if not shutil.which("blender"):
        pytest.skip("blender is not installed: the Blender import check is skipped")
    path, report = tmp_path / "run.bvh", tmp_path / "blender.json"
    path.write_text(export(run, "bvh").text)
    script = Path(__file__).parent / "blender" / "import_bvh.py"
    done = subprocess.run(["blender", "-b", "--factory-startup", "--python-exit-code", "1", "--python",
                           str(script), "--", str(path), str(report), "0.01"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    out = json.loads(report.read_text())
    assert out["bones"] == len(model.parts)
    assert out["action_range"] == [1, len(poses)] and out["fps"] == FPS
    want = expected_params(poses)
    for f in range(len(poses)):
        truth = dict(zip(model.joint_names, model.joint_positions(want[f]) @ [[1, 0, 0], [0, 0, 1], [0, -1, 0]]))
        frame = out["frames"][str(f + 1)]
        got = {**frame["heads"], **{END_OF[name]: p for name, p in frame["tails"].items()}}
        assert got.keys() == truth.keys()
        worst = max(np.linalg.norm(np.subtract(got[k], truth[k])) for k in truth)
        assert worst < 1e-3, f"frame {f}: Blender's joints {worst * 1e3:.3f} mm from the model's"


def test_trc_header_and_markers(run, model, poses, tmp_path):
    out = tmp_path / "run.trc"
    assert main(["log", "export", str(run), "--format", "trc", "-o", str(out)]) == 0
    lines = out.read_text().split("\n")
    assert lines[0].split("\t")[:3] == ["PathFileType", "4", "(X/Y/Z)"]
    header = dict(zip(lines[1].split("\t"), lines[2].split("\t")))
    assert float(header["DataRate"]) == float(header["CameraRate"]) == float(header["OrigDataRate"]) == FPS
    assert int(header["NumFrames"]) == len(poses) and int(header["OrigNumFrames"]) == len(poses)
    assert int(header["NumMarkers"]) == len(model.joint_names) and header["Units"] == "mm"
    names = [n for n in lines[3].split("\t")[2:] if n]
    assert lines[3].split("\t")[:2] == ["Frame#", "Time"] and names == model.joint_names
    assert lines[4].split("\t")[2:5] == ["X1", "Y1", "Z1"] and lines[4].split("\t")[-1] == f"Z{len(names)}"
    rows = [r.split("\t") for r in lines[6:] if r]
    assert len(rows) == len(poses)
    want = expected_params(poses)
    for f, row in enumerate(rows):
        assert int(row[0]) == f + 1 and float(row[1]) == pytest.approx(f / FPS, abs=1e-6)
        markers = np.array(row[2:], dtype=float).reshape(-1, 3)
        np.testing.assert_allclose(markers, 1000 * model.joint_positions(want[f]), atol=1e-3)


def test_interpolated_frames_and_units(run):
    motion = read_motion(run)
    assert motion.interpolated.tolist() == [False, False, True, True, False, False]
    assert export(run, "bvh").interpolated == (FAILED, NO_PERSON)
    assert export(run, "trc", units="m").units == "m"
    with pytest.raises(UserError, match="units must be"):
        export(run, "bvh", units="inch")
    with pytest.raises(UserError, match="units apply"):
        export(run, "csv", units="mm")


def test_tables_keep_working(run, model, poses, tmp_path):
    out = tmp_path / "run.csv"
    assert main(["log", "export", str(run), "-o", str(out)]) == 0
    rows = list(csv.DictReader(out.open(newline="")))
    assert len(rows) == len(poses) and rows[FAILED]["status"] == "failed"
    assert float(rows[0]["l_knee"]) == pytest.approx(poses[0][model.index["l_knee"]])
    out = tmp_path / "run.json"
    assert main(["log", "export", str(run), "--format", "json", "-o", str(out)]) == 0
    assert [r["index"] for r in json.loads(out.read_text())] == list(range(len(poses)))


def test_bad_inputs_write_nothing(tmp_path, model, poses, capsys):
    only_failed = tmp_path / "failed.mcap"
    write_log(only_failed, model, poses[:2], statuses=["failed", "no_person"])
    out = tmp_path / "out.bvh"
    assert main(["log", "export", str(only_failed), "--format", "bvh", "-o", str(out)]) == 2
    assert "no fitted frame" in capsys.readouterr().err and not out.exists()
    one = write_log(tmp_path / "one.mcap", model, poses[:1], fps=None)
    with pytest.raises(UserError, match="frame rate"):
        export(one, "trc")


def test_a_measured_body_size_is_the_motions_body(tmp_path, model, poses):
    """A size the tracker measured and adopted (frame 1's ``body_size``) gives the motion's
    joints; one measured but not adopted does not."""
    from silpose.engine.body_size import scaled_body

    def log_with(size, path):
        meta = {"source": {"name": "synthetic", "fps": FPS},
                "model": {"parts": [p.name for p in model.parts], "rings": model.rings,
                          "segments": model.segments}}
        with RunLog(path, metadata=meta, images=False) as log:
            for i, x in enumerate(poses[:3]):
                fit = {"index": i, "time_s": i / FPS, "param_names": model.param_names, "params": x.tolist(),
                       "status": "converged", "iou": 0.9, "body_size": size if i == 1 else None}
                log.write_frame(FrameRecord(i, i / FPS, fit))
        return read_motion(path)

    size = {"height_scale": 1.1, "width_scale": 1.05, "adopted": True}
    person = scaled_body(model, 1.1, 1.05)[0]
    motion = log_with(size, tmp_path / "adopted.mcap")
    want = np.stack([person.joint_positions(x) for x in poses[:3]])
    np.testing.assert_allclose(motion.joints(), want, atol=1e-9)
    assert np.abs(want - np.stack([model.joint_positions(x) for x in poses[:3]])).max() > 0.05
    kept = log_with({**size, "adopted": False}, tmp_path / "measured.mcap")
    np.testing.assert_allclose(kept.joints(), [model.joint_positions(x) for x in poses[:3]], atol=1e-9)
