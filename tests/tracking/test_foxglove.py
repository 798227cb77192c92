"""What Foxglove reads in a run log: the camera's calibration and frame, the 2D annotations
on each image, the layout in docs/, and every channel decoded by Foxglove's own TypeScript
reader (``@mcap/core``, when node and npm are here)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest

from silpose.engine import BodyModel, Camera, render_silhouette
from silpose.tracking import log_summary
from silpose.tracking.cli import main
from silpose.tracking.log import CHANNELS, FIT_SCHEMA, LogReader

ROOT = Path(__file__).resolve().parents[2]
NODE_DIR = Path(__file__).parent / "node"
NETWORK_ERRORS = ("ENOTFOUND", "EAI_AGAIN", "ETIMEDOUT", "ENETUNREACH", "ECONNREFUSED", "ECONNRESET")


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("foxglove") / "demo.mcap"
    assert main(["track", "-o", str(path), "--frames", "3"]) == 0
    return path


@pytest.fixture(scope="module")
def messages(demo) -> dict[str, list]:
    """Every message of the demo log decoded by mcap-python: topic → [(log_time, content)]."""
    reader = LogReader(demo)
    out: dict[str, list] = {}
    for msg in reader.messages():
        out.setdefault(msg.topic, []).append((msg.log_time, msg.schema, reader.decode(msg)))
    return out


def quat_matrix(q) -> np.ndarray:
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_calibration_matches_the_camera_and_its_images(messages):
    camera = Camera.from_dict(messages["/config"][0][2]["camera"])
    images = messages["/camera/image"]
    calibrations = messages["/camera/calibration"]
    assert {s for _, s, _ in calibrations} == {"foxglove.CameraCalibration"}
    assert [t for t, _, _ in calibrations] == [t for t, _, _ in images]  # one per image, same stamp
    for (_, _, cal), (_, _, img) in zip(calibrations, images):
        assert cal.frame_id == img.frame_id == "camera"
        assert (cal.width, cal.height) == (camera.width, camera.height)
        np.testing.assert_allclose(np.reshape(cal.K, (3, 3)), [[camera.fx, 0, camera.cx],
                                                               [0, camera.fy, camera.cy], [0, 0, 1]])
        np.testing.assert_allclose(np.reshape(cal.P, (3, 4))[:, :3], np.reshape(cal.K, (3, 3)))
        assert cal.distortion_model == "plumb_bob" and list(cal.D) == [0.0] * 5
    # the camera frame in the transforms sits at the camera's centre, looking along its axis
    tf = {t.child_frame_id: t for t in messages["/model/transforms"][0][2].transforms}
    cam = tf["camera"]
    assert cam.parent_frame_id == "world"
    np.testing.assert_allclose([cam.translation.x, cam.translation.y, cam.translation.z],
                               camera.center, atol=1e-9)
    np.testing.assert_allclose(quat_matrix(cam.rotation), camera.R.T, atol=1e-9)
    up = quat_matrix(tf["world"].rotation) @ [0, 1, 0]  # the floor frame has world's y up as z
    assert tf["world"].parent_frame_id == "floor"
    np.testing.assert_allclose(up, [0, 0, 1], atol=1e-12)


def test_annotations_draw_the_fitted_model(messages):
    model = BodyModel.default()
    camera = Camera.from_dict(messages["/config"][0][2]["camera"])
    fits = {t: fit for t, _, fit in messages["/fit"]}
    image_times = [t for t, _, _ in messages["/camera/image"]]
    assert [t for t, _, _ in messages["/camera/annotations"]] == image_times
    for t, schema, ann in messages["/camera/annotations"]:
        assert schema == "foxglove.ImageAnnotations"
        fit = fits[t]
        x = np.array(fit["params"])
        kinds = {}
        for p in ann.points:
            kinds.setdefault(p.type, []).append(np.array([(q.x, q.y) for q in p.points]))
            assert p.timestamp.ToNanoseconds() == t
        joints = model.joint_positions(x)  # projected here by hand: K (R X + t), then Foxglove's +0.5
        cam_pts = joints @ camera.R.T + camera.t
        uv = cam_pts[:, :2] / cam_pts[:, 2:] * [camera.fx, camera.fy] + [camera.cx, camera.cy] + 0.5
        np.testing.assert_allclose(kinds[1][0], uv, atol=1e-6)                # POINTS: every joint
        bones = kinds[4][0]                                                   # LINE_LIST: bone ends
        assert len(bones) == 2 * (len(model.parts) - 1 + 5)
        assert all(np.min(np.linalg.norm(uv - b, axis=1)) < 1e-6 for b in bones)
        loops = kinds[2]                                                      # LINE_LOOP: outlines
        drawn = np.zeros((camera.height, camera.width), np.uint8)
        model_loops = [c for c in ann.points if c.type == 2 and c.thickness == 2.0]
        cv2.fillPoly(drawn, [np.round(np.array([(q.x, q.y) for q in c.points]) - 0.5).astype(np.int32)
                             for c in model_loops], 1)
        mask = render_silhouette(model, x, camera)
        iou = (drawn.astype(bool) & mask).sum() / (drawn.astype(bool) | mask).sum()
        assert iou > 0.95, f"the model's outline encloses its silhouette with IoU {iou:.3f}"
        assert len(loops) > len(model_loops)  # the observed silhouette's outline too
        assert ann.texts[0].text.startswith(f"frame {fit['index']}  {fit['status']}  IoU {fit['iou']:.3f}")


def test_layout_shows_the_logs_channels():
    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    panels = layout["configById"]

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)
    image = next(v for k, v in panels.items() if k.startswith("Image!"))["imageMode"]
    assert (image["imageTopic"], image["calibrationTopic"]) == ("/camera/image", "/camera/calibration")
    assert image["annotations"]["/camera/annotations"]["visible"]
    scene = next(v for k, v in panels.items() if k.startswith("3D!"))
    assert scene["topics"]["/model/scene"]["visible"] and scene["topics"]["/camera/calibration"]["visible"]
    assert scene["followTf"] == "floor"
    paths = [p["value"] for k, v in panels.items() if k.startswith("Plot!") for p in v["paths"]]
    assert sorted(paths) == ["/fit.energy", "/fit.iou"]
    assert all(p.split(".")[1] in FIT_SCHEMA["properties"] for p in paths)
    topics = {image["imageTopic"], image["calibrationTopic"], *image["annotations"], *scene["topics"],
              *(p.split(".")[0] for p in paths)}
    assert topics <= set(CHANNELS)


def _npm_ci() -> None:
    """Install the node script's locked packages into its gitignored node_modules (kept
    between runs; npm's cache serves them offline once fetched)."""
    stamp = NODE_DIR / "node_modules" / ".package-lock.json"
    lock = NODE_DIR / "package-lock.json"
    if stamp.is_file() and stamp.stat().st_mtime >= lock.stat().st_mtime:
        return
    done = subprocess.run(["npm", "ci", "--no-audit", "--no-fund", "--prefer-offline"], cwd=NODE_DIR,
                          capture_output=True, text=True, timeout=300)
    if done.returncode != 0:
        if any(code in done.stdout + done.stderr for code in NETWORK_ERRORS):
            pytest.skip("npm could not reach its registry and has no cached copy of @mcap/core: "
                        "the TypeScript reader check is skipped")
        pytest.fail(f"npm ci failed:\n{done.stdout}\n{done.stderr}")


def test_foxglove_typescript_reader_decodes_every_channel(demo, messages):
    if not (shutil.which("node") and shutil.which("npm")):
        pytest.skip("node and npm are not installed: the @mcap/core (TypeScript) reader check is skipped")
    _npm_ci()
    done = subprocess.run(["node", "decode.mjs", os.fspath(demo)], cwd=NODE_DIR, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["footer"]
    summary = {c["topic"]: c for c in log_summary(demo)["channels"]}
    assert out["topics"].keys() == summary.keys()
    for topic, got in out["topics"].items():
        assert got["count"] == summary[topic]["messages"] > 0, topic
        assert got["schema"] == summary[topic]["schema"] == CHANNELS[topic].schema
    cal = out["topics"]["/camera/calibration"]["last"]["message"]
    py_cal = messages["/camera/calibration"][-1][2]
    assert cal["frame_id"] == "camera" and cal["K"] == list(py_cal.K) and cal["P"] == list(py_cal.P)
    ann = out["topics"]["/camera/annotations"]["last"]["message"]
    py_ann = messages["/camera/annotations"][-1][2]
    assert [(p["type"], len(p["points"])) for p in ann["points"]] == \
        [(("UNKNOWN", "POINTS", "LINE_LOOP", "LINE_STRIP", "LINE_LIST")[p.type], len(p.points))
         for p in py_ann.points]
    assert ann["texts"][0]["text"] == py_ann.texts[0].text
    fit = out["topics"]["/fit"]["last"]["message"]
    assert fit["iou"] == messages["/fit"][-1][2]["iou"]
