"""The MCAP run log: channels and schemas, round trip, crashes, and the ``silpose log`` CLI."""

from __future__ import annotations

import errno
import json
import signal
import subprocess
import sys
import textwrap
import threading
import time

import cv2
import numpy as np
import pytest
from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from silpose.tracking import log_summary, read_log
from silpose.tracking.cli import main
from silpose.tracking.log import QUEUED_FRAMES, Ellipsoid, FrameRecord, Joint, LogReader, RunLog, ViewRecord
from silpose.tracking.log.reader import LogWarning

PARAM_NAMES = ["root_tx", "root_ty", "root_tz", "knee_l"]


def rotation(axis: str, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def pose(axis: str, angle: float, t) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = rotation(axis, angle), t
    return m


def quat_to_matrix(q) -> np.ndarray:
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def make_fit(i: int, rng) -> dict:
    return {"index": i, "time_s": i / 25, "param_names": PARAM_NAMES,
            "params": rng.normal(size=len(PARAM_NAMES)).tolist(),
            "energy": float(10 - i), "terms": {"area": 1.5 * i, "attraction": 0.25},
            "iterations": 3 + i, "lambda": 1e-3, "status": "failed" if i == 2 else "converged",
            "iou": 0.8 + 0.01 * i, "timings_ms": {"silhouette": 2.0, "fit": 8.0 + i}}


def make_record(i: int, rng, size=(48, 64)) -> FrameRecord:
    h, w = size
    # smooth images, so that JPEG keeps them close to the original
    ramp = np.add.outer(np.arange(h), np.arange(w)).astype(np.float64) * 255 / (h + w)
    image = np.dstack([ramp, ramp[::-1], np.full_like(ramp, 40 + i)]).astype(np.uint8)
    mask = rng.random(size) > 0.5
    parts = [Ellipsoid("torso", pose("y", 0.3 * i, [0, 1, 0]), (0.15, 0.3, 0.1), (1, 0, 0, 1)),
             Ellipsoid("head", pose("x", -0.4, [0, 1.6, 0.1 * i]), (0.1, 0.12, 0.1), (0, 1, 0, 0.5))]
    root = pose("y", 0.2 * i, [0.1 * i, 0.9, 0])
    hip = root @ pose("z", 0.5, [0.1, -0.05, 0])
    knee = hip @ pose("x", -0.7 - 0.1 * i, [0, -0.45, 0])
    joints = [Joint("pelvis", None, root), Joint("hip_l", "pelvis", hip), Joint("knee_l", "hip_l", knee)]
    view = ViewRecord(image=image, silhouette=mask, overlay=image[:, ::-1].copy())
    return FrameRecord(index=i, time_s=i / 25, fit=make_fit(i, rng), views=[view], parts=parts, joints=joints,
                       ground_truth={"index": i, "param_names": PARAM_NAMES, "params": [0.0, 0.9, 0, i]})


class JsonDecoderFactory(McapDecoderFactory):
    def decoder_for(self, message_encoding, schema):
        return json.loads if message_encoding == "json" else None


@pytest.fixture
def written(tmp_path, rng):
    path = tmp_path / "run.mcap"
    records = [make_record(i, rng) for i in range(6)]
    with RunLog(path, metadata={"camera": {"fx": 500.0}, "source": "synthetic"}, flush_every=4) as log:
        for rec in records:
            log.write_frame(rec)
    return path, records


EXPECTED_SCHEMAS = {
    "/config": ("silpose.Config", "jsonschema", "json"),
    "/camera/image": ("foxglove.CompressedImage", "protobuf", "protobuf"),
    "/camera/silhouette": ("foxglove.CompressedImage", "protobuf", "protobuf"),
    "/camera/overlay": ("foxglove.CompressedImage", "protobuf", "protobuf"),
    "/model/scene": ("foxglove.SceneUpdate", "protobuf", "protobuf"),
    "/model/transforms": ("foxglove.FrameTransforms", "protobuf", "protobuf"),
    "/ground_truth": ("silpose.GroundTruth", "jsonschema", "json"),
    "/fit": ("silpose.Fit", "jsonschema", "json"),
}


def test_plain_mcap_reader_sees_every_channel_with_its_schema(written):
    path, records = written
    with open(path, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True,
                             decoder_factories=[DecoderFactory(), JsonDecoderFactory()])
        summary = reader.get_summary()
        assert summary.statistics.chunk_count >= 2  # flushed mid-way, then at the end
        assert summary.statistics.message_count == 1 + 7 * len(records)  # /config, then 7 per frame
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == set(EXPECTED_SCHEMAS)
        for topic, (name, schema_enc, msg_enc) in EXPECTED_SCHEMAS.items():
            sc = summary.schemas[channels[topic].schema_id]
            assert (sc.name, sc.encoding, channels[topic].message_encoding) == (name, schema_enc, msg_enc)
            if schema_enc == "jsonschema":
                assert json.loads(sc.data)["type"] == "object"
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert json.loads(meta["silpose"]["camera"]) == {"fx": 500.0}
        assert meta["silpose"]["source"] == "synthetic"
        assert "mcap" in json.loads(meta["silpose"]["versions"])
        decoded = list(reader.iter_decoded_messages())

    by_topic: dict[str, list] = {}
    for _, channel, message, obj in decoded:
        by_topic.setdefault(channel.topic, []).append((message, obj))
    assert by_topic["/config"][0][1]["camera"] == {"fx": 500.0}
    for i, rec in enumerate(records):
        t = int(round(rec.time_s * 1e9))
        for topic in EXPECTED_SCHEMAS.keys() - {"/config"}:
            message, _ = by_topic[topic][i]
            assert (message.log_time, message.sequence) == (t, rec.index)
        assert by_topic["/fit"][i][1] == rec.fit
        assert by_topic["/ground_truth"][i][1] == rec.ground_truth

        img = by_topic["/camera/image"][i][1]
        assert (img.format, img.frame_id, img.timestamp.ToNanoseconds()) == ("jpeg", "camera", t)
        back = cv2.imdecode(np.frombuffer(img.data, np.uint8), cv2.IMREAD_COLOR)
        assert np.abs(back.astype(int) - rec.views[0].image).mean() < 3
        sil = by_topic["/camera/silhouette"][i][1]
        assert sil.format == "png"
        np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(sil.data, np.uint8), 0) > 0, rec.views[0].silhouette)
        assert by_topic["/camera/overlay"][i][1].format == "jpeg"

        (entity,) = by_topic["/model/scene"][i][1].entities
        assert entity.frame_id == "world" and len(entity.spheres) == len(rec.parts)
        for sphere, part in zip(entity.spheres, rec.parts):
            np.testing.assert_allclose([sphere.size.x, sphere.size.y, sphere.size.z],
                                       2 * np.asarray(part.semi_axes))
            p = sphere.pose
            np.testing.assert_allclose([p.position.x, p.position.y, p.position.z], part.pose[:3, 3])
            np.testing.assert_allclose(quat_to_matrix(p.orientation), part.pose[:3, :3], atol=1e-9)
            np.testing.assert_allclose([sphere.color.r, sphere.color.g, sphere.color.b, sphere.color.a],
                                       part.colour)

        # chaining the parent-relative transforms from "world" gives back the world poses
        tfs = by_topic["/model/transforms"][i][1].transforms
        assert [(tf.parent_frame_id, tf.child_frame_id) for tf in tfs] == [
            ("world", "pelvis"), ("pelvis", "hip_l"), ("hip_l", "knee_l")]
        world = {"world": np.eye(4)}
        for tf in tfs:
            rel = np.eye(4)
            rel[:3, :3] = quat_to_matrix(tf.rotation)
            rel[:3, 3] = tf.translation.x, tf.translation.y, tf.translation.z
            world[tf.child_frame_id] = world[tf.parent_frame_id] @ rel
        for joint in rec.joints:
            np.testing.assert_allclose(world[joint.name], joint.pose, atol=1e-9)


def test_read_log_gives_the_records_back(written):
    path, records = written
    frames = list(read_log(path, images=True))
    assert [f.index for f in frames] == [r.index for r in records]
    for f, r in zip(frames, records):
        assert f.time_s == pytest.approx(r.time_s)
        assert f.fit == r.fit and f.ground_truth == r.ground_truth
        np.testing.assert_array_equal(f.silhouette, r.views[0].silhouette)
        assert f.image.shape == r.views[0].image.shape and f.overlay.shape == r.views[0].overlay.shape
    assert all(f.image is None for f in read_log(path))  # images only on request


def test_summary_statistics(written):
    path, records = written
    s = log_summary(path)
    assert (s["frames"], s["truncated"], s["problem"]) == (6, False, None)
    assert s["time_span_s"] == pytest.approx([0.0, 5 / 25])
    counts = {c["topic"]: c["messages"] for c in s["channels"]}
    assert counts["/fit"] == 6 and counts["/config"] == 1
    st = s["stats"]
    assert st["mean_iou"] == pytest.approx(np.mean([r.fit["iou"] for r in records]))
    assert st["mean_energy"] == pytest.approx(7.5)
    assert st["failures"] == 1 and st["status_counts"] == {"converged": 5, "failed": 1}
    assert st["mean_ms"] == pytest.approx(10.0 + 2.5)
    assert s["config"]["source"] == "synthetic"


def test_images_can_be_left_out_or_subsampled(tmp_path, rng):
    counts = {}
    for images, every in ((False, 1), (True, 3)):
        path = tmp_path / f"{images}-{every}.mcap"
        with RunLog(path, metadata={}, images=images, image_every=every) as log:
            for i in range(7):
                log.write_frame(make_record(i, rng))
        counts[images] = {c["topic"]: c["messages"] for c in log_summary(path)["channels"]}
    assert not {"/camera/image", "/camera/silhouette", "/camera/overlay"} & set(counts[False])
    assert counts[False]["/fit"] == 7
    assert counts[True]["/camera/image"] == counts[True]["/camera/overlay"] == 3  # frames 0, 3, 6


def test_bad_records_are_refused_at_the_door(tmp_path, rng):
    with RunLog(tmp_path / "r.mcap", metadata={}) as log:
        rec = make_record(0, rng)
        rec.fit = {**rec.fit, "index": 5}
        with pytest.raises(ValueError, match="fit\\['index'\\]"):
            log.write_frame(rec)
        rec = make_record(1, rng)
        rec.joints = [Joint("knee", "hip", np.eye(4))]
        with pytest.raises(ValueError, match="unknown parent"):
            log.write_frame(rec)
        rec = make_record(2, rng)
        rec.fit = {**rec.fit, "energy": np.float32(1.0)}  # not JSON: nothing of the frame is written
        with pytest.raises(TypeError):
            log.write_frame(rec)
        log.write_frame(make_record(3, rng))
    s = log_summary(tmp_path / "r.mcap")
    assert s["frames"] == 1 and {c["topic"]: c["messages"] for c in s["channels"]}["/camera/image"] == 1
    with pytest.raises(ValueError, match="compression"):
        RunLog(tmp_path / "s.mcap", metadata={}, compression="gzip")


def test_not_an_mcap_file(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_text("hello, I am text\n")
    with pytest.raises(ValueError, match="not an MCAP file"):
        log_summary(bad)


# ----------------------------------------------------------------------------- the writer thread
FRAME_TOPICS = ["/camera/image", "/camera/silhouette", "/camera/overlay", "/model/scene", "/model/transforms",
                "/ground_truth", "/fit"]


def patch_imencode(monkeypatch, before=lambda: None) -> list[int]:
    """Make cv2.imencode call ``before`` first; returns the ids of the threads it ran on."""
    threads, real = [], cv2.imencode

    def imencode(*args, **kwargs):
        threads.append(threading.get_ident())
        before()
        return real(*args, **kwargs)

    monkeypatch.setattr(cv2, "imencode", imencode)
    return threads


def test_the_writer_thread_writes_what_writing_frame_by_frame_does(tmp_path, rng, monkeypatch):
    threads = patch_imencode(monkeypatch)
    records = [make_record(i, rng) for i in range(6)]
    for name in ("queued", "stepwise"):
        with RunLog(tmp_path / f"{name}.mcap", metadata={"source": "synthetic"}, flush_every=4) as log:
            for rec in records:
                log.write_frame(rec)
                if name == "stepwise":
                    log.flush()  # each frame written before the next is handed over
    queued, stepwise = (list(LogReader(tmp_path / f"{name}.mcap").messages())
                        for name in ("queued", "stepwise"))
    assert queued == stepwise  # topics, schemas, sequence numbers, log times and bytes
    assert [m.topic for m in queued] == ["/config"] + FRAME_TOPICS * len(records)  # /fit last
    assert [(m.sequence, m.log_time) for m in queued[1:]] == [
        (r.index, int(round(r.time_s * 1e9))) for r in records for _ in FRAME_TOPICS]
    assert len(threads) == 2 * 3 * len(records) and threading.get_ident() not in threads


def test_a_deferred_overlay_is_drawn_on_the_writer_thread_into_the_same_file(tmp_path, rng):
    """A view's overlay given as a function: called by the writer thread, and the file the same, byte
    for byte, as with the picture given; one that draws no picture stops the writer, said to the caller."""
    records = [make_record(i, rng) for i in range(3)]
    drawn_on = []

    def later(picture):
        drawn_on.append(threading.get_ident())
        return picture

    for name, deferred in (("given", False), ("deferred", True)):
        with RunLog(tmp_path / f"{name}.mcap", metadata={"source": "synthetic"}) as log:
            for rec in records:
                view = rec.views[0]
                overlay = (lambda picture=view.overlay: later(picture)) if deferred else view.overlay
                log.write_frame(FrameRecord(rec.index, rec.time_s, rec.fit, [ViewRecord(
                    view.name, view.image, view.silhouette, overlay)], rec.parts, rec.joints, rec.ground_truth))
    given, deferred = (list(LogReader(tmp_path / f"{name}.mcap").messages()) for name in ("given", "deferred"))
    assert deferred == given
    assert len(drawn_on) == len(records) and threading.get_ident() not in drawn_on
    rec = records[0]
    view = ViewRecord(image=rec.views[0].image, overlay=lambda: np.zeros((4, 4), np.float32))
    with pytest.raises(RuntimeError, match="overlay must be uint8"):
        with RunLog(tmp_path / "bad.mcap", metadata={}) as log:
            log.write_frame(FrameRecord(0, 0.0, rec.fit, [view]))


def test_a_full_queue_makes_write_frame_wait(tmp_path, rng, monkeypatch):
    gate = threading.Event()
    patch_imencode(monkeypatch, gate.wait)
    records = [make_record(i, rng) for i in range(QUEUED_FRAMES + 3)]
    returned = []
    with RunLog(tmp_path / "r.mcap", metadata={}) as log:
        producer = threading.Thread(target=lambda: [returned.append(log.write_frame(r)) for r in records])
        producer.start()
        try:
            deadline = time.monotonic() + 30
            while len(returned) < QUEUED_FRAMES + 1 and time.monotonic() < deadline:
                time.sleep(0.01)
            producer.join(0.2)
            # one frame held in the encoder, QUEUED_FRAMES queued: the next one waits for room
            assert producer.is_alive() and len(returned) == QUEUED_FRAMES + 1
        finally:
            gate.set()
            producer.join()
    assert [f.index for f in read_log(tmp_path / "r.mcap")] == [r.index for r in records]


def test_flush_and_close_wait_for_every_queued_frame(tmp_path, rng, monkeypatch):
    gate = threading.Event()
    patch_imencode(monkeypatch, gate.wait)
    path = tmp_path / "r.mcap"
    log = RunLog(path, metadata={}, flush_every=100)
    for i in range(3):
        log.write_frame(make_record(i, rng))
    assert (log.frames_written, log.frames_flushed) == (3, 0)  # the writer waits on the gate
    threading.Timer(0.1, gate.set).start()
    log.flush()
    assert log.frames_flushed == 3
    with pytest.warns(LogWarning, match="truncated"):     # no footer yet
        assert [f.index for f in read_log(path)] == [0, 1, 2]  # in the file, which is still open
    gate.clear()
    for i in (3, 4):
        log.write_frame(make_record(i, rng))
    threading.Timer(0.1, gate.set).start()
    log.close()
    assert log.frames_flushed == 5
    s = log_summary(path)
    assert (s["frames"], s["truncated"]) == (5, False)


def test_a_writer_thread_error_is_raised_in_the_caller(tmp_path, rng, monkeypatch):
    def broken():
        raise ValueError("no encoder today")

    path = tmp_path / "r.mcap"
    log = RunLog(path, metadata={})
    log.write_frame(make_record(0, rng))
    log.flush()
    patch_imencode(monkeypatch, broken)
    log.write_frame(make_record(1, rng))  # queued; fails on the writer thread
    with pytest.raises(RuntimeError, match="no encoder today") as err:
        log.flush()
    assert isinstance(err.value.__cause__, ValueError)
    with pytest.raises(RuntimeError, match="no encoder today"):  # and on every call after
        log.write_frame(make_record(2, rng))
    log.close()  # said already: finishes the file with the frames before the error
    assert log.frames_flushed == 1
    s = log_summary(path)
    assert (s["frames"], s["truncated"]) == (1, False)

    log = RunLog(tmp_path / "s.mcap", metadata={})
    log.write_frame(make_record(0, rng))
    with pytest.raises(RuntimeError, match="no encoder today"):  # said first by close
        log.close()
    log.close()
    assert log_summary(tmp_path / "s.mcap")["frames"] == 0


def test_a_disk_error_surfaces_on_a_later_write_frame(tmp_path, rng, monkeypatch):
    def full():
        raise OSError(errno.ENOSPC, "No space left on device")

    log = RunLog(tmp_path / "r.mcap", metadata={}, flush_every=1)
    monkeypatch.setattr(log, "_sync", full)
    with pytest.raises(RuntimeError, match="No space left") as err:
        # frame 0's flush fails; the queue has room for frame QUEUED_FRAMES + 1 only once
        # the writer has failed, so the call after that one raises
        for i in range(QUEUED_FRAMES + 3):
            log.write_frame(make_record(i, rng))
    assert err.value.__cause__.errno == errno.ENOSPC
    log.close()


def test_ctrl_c_in_the_block_still_writes_every_frame(tmp_path, rng):
    path = tmp_path / "r.mcap"
    with pytest.raises(KeyboardInterrupt):
        with RunLog(path, metadata={}, flush_every=100) as log:
            for i in range(4):
                log.write_frame(make_record(i, rng))
            raise KeyboardInterrupt
    s = log_summary(path)
    assert (s["frames"], s["truncated"], log.frames_flushed) == (4, False, 4)


UNCLOSED = textwrap.dedent("""
    import sys
    import numpy as np
    sys.path.insert(0, {tests!r})
    from test_log import make_record
    from silpose.tracking.log import RunLog

    log = RunLog(sys.argv[1], metadata={{}}, flush_every=100)  # never closed
    for i in range(3):
        log.write_frame(make_record(i, np.random.default_rng(i)))
""")


def test_a_log_never_closed_is_finished_at_exit(tmp_path):
    import pathlib

    path = tmp_path / "unclosed.mcap"
    code = UNCLOSED.format(tests=str(pathlib.Path(__file__).parent))
    proc = subprocess.run([sys.executable, "-c", code, str(path)], timeout=60)
    assert proc.returncode == 0
    s = log_summary(path)
    assert (s["frames"], s["truncated"]) == (3, False)


# ----------------------------------------------------------------------------- crashes
CHILD = textwrap.dedent("""
    import sys, time
    import numpy as np
    sys.path.insert(0, {tests!r})
    from test_log import make_record
    from silpose.tracking.log import RunLog

    rng = np.random.default_rng(0)
    mode = sys.argv[1]
    try:
        with RunLog(sys.argv[2], metadata={{"mode": mode}}, flush_every=2) as log:
            i = 0
            while True:
                if log.write_frame(make_record(i, rng)):  # a flush is queued: wait for it
                    while log.frames_flushed < log.frames_written:
                        time.sleep(0.001)
                    print("flushed", log.frames_flushed, flush=True)
                    if mode == "kill" and log.frames_flushed == 6:
                        log.write_frame(make_record(i + 1, rng))  # never flushed
                        print("waiting", flush=True)
                        time.sleep(60)
                i += 1
                time.sleep(0.01)
    except KeyboardInterrupt:
        print("closed", log.frames_written, flush=True)
""")


def run_child(mode: str, path, until: str, sig: int) -> list[str]:
    import pathlib

    code = CHILD.format(tests=str(pathlib.Path(__file__).parent))
    proc = subprocess.Popen([sys.executable, "-c", code, mode, str(path)],
                            stdout=subprocess.PIPE, text=True)
    lines = []
    try:
        for line in proc.stdout:
            lines.append(line.strip())
            if line.strip() == until:
                proc.send_signal(sig)
                break
        out, _ = proc.communicate(timeout=30)
    finally:
        proc.kill()
    return lines + out.split("\n")


def test_sigkill_leaves_every_flushed_frame_readable(tmp_path, capsys):
    path = tmp_path / "killed.mcap"
    run_child("kill", path, "waiting", signal.SIGKILL)
    with pytest.raises(Exception):  # the plain reader needs the footer
        with open(path, "rb") as fh:
            make_reader(fh).get_summary()
    with pytest.warns(LogWarning, match="truncated"):
        s = log_summary(path)
    assert s["truncated"] and s["frames"] == 6  # the 7th frame was never flushed
    with pytest.warns(LogWarning, match="truncated"):
        assert [f.index for f in read_log(path)] == list(range(6))
    assert s["config"]["mode"] == "kill"
    assert main(["log", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "truncated" in out and "recovered 6 complete frames" in out


def test_sigint_closes_the_file_cleanly(tmp_path):
    path = tmp_path / "interrupted.mcap"
    lines = run_child("int", path, "flushed 4", signal.SIGINT)
    closed = [ln for ln in lines if ln.startswith("closed")]
    assert closed, lines
    written = int(closed[0].split()[1])
    s = log_summary(path)
    assert not s["truncated"] and s["frames"] == written >= 4
    with open(path, "rb") as fh:
        assert make_reader(fh).get_summary().statistics.channel_message_counts


# ----------------------------------------------------------------------------- CLI
def test_cli_info_frames_export_plot_render(written, tmp_path, capsys):
    path, records = written
    assert main(["log", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "6 frames" in out and "truncated" not in out
    assert "foxglove.SceneUpdate" in out and "mean IoU 0.825" in out and "failures 1 of 6" in out

    assert main(["log", "frames", str(path)]) == 0
    rows = capsys.readouterr().out.strip().splitlines()[1:]
    assert [int(r.split()[0]) for r in rows] == [r.index for r in records]
    assert rows[2].split()[2] == "failed"

    csv_path, json_path = tmp_path / "poses.csv", tmp_path / "poses.json"
    assert main(["log", "export", str(path), "-o", str(csv_path)]) == 0
    assert main(["log", "export", str(path), "--format", "json", "-o", str(json_path)]) == 0
    import csv
    table = list(csv.DictReader(open(csv_path)))
    exported = json.loads(json_path.read_text())
    assert len(table) == len(exported) == 6
    for row, obj, rec in zip(table, exported, records):
        for name, value in zip(rec.fit["param_names"], rec.fit["params"]):
            assert float(row[name]) == pytest.approx(value) and obj[name] == value
        assert obj["true.knee_l"] == rec.ground_truth["params"][3]
        assert obj["term.area"] == rec.fit["terms"]["area"] and row["status"] == rec.fit["status"]

    png = tmp_path / "metrics.png"
    assert main(["log", "plot", str(path), "-o", str(png)]) == 0
    assert cv2.imread(str(png)) is not None

    mp4 = tmp_path / "overlay.mp4"
    assert main(["log", "render", str(path), "-o", str(mp4)]) == 0
    cap = cv2.VideoCapture(str(mp4))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 6
    ok, frame = cap.read()
    assert ok and frame.shape == records[0].views[0].overlay.shape


def test_cli_render_without_overlays_is_a_user_error(tmp_path, rng, capsys):
    path = tmp_path / "noimages.mcap"
    with RunLog(path, metadata={}, images=False) as log:
        log.write_frame(make_record(0, rng))
    assert main(["log", "render", str(path), "-o", str(tmp_path / "o.mp4")]) == 2
    assert "no /camera/overlay images" in capsys.readouterr().err


@pytest.mark.parametrize("content", [b"not an mcap file at all\n", b"\x89MCAP0\r\n" + b"\xff" * 40])
def test_cli_on_a_corrupt_log_exits_2_with_one_line(tmp_path, content):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(content)
    proc = subprocess.run([sys.executable, "-m", "silpose.tracking.cli", "log", "frames", str(bad)],
                          capture_output=True, text=True, timeout=60)
    if content.startswith(b"\x89MCAP"):  # the magic, then garbage: no frames, said truncated
        assert proc.returncode == 0 and proc.stdout.strip().splitlines()[1:] == []
        info = subprocess.run([sys.executable, "-m", "silpose.tracking.cli", "log", "info", str(bad)],
                              capture_output=True, text=True, timeout=60)
        assert info.returncode == 0 and "truncated" in info.stdout
    else:
        assert proc.returncode == 2 and proc.stdout == ""
        assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
        assert proc.stderr.startswith("silpose: error: ") and "not an MCAP file" in proc.stderr
