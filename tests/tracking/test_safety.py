"""Issue 19, never lose a user's data: each numbered case as the issue reports it, with the new behaviour.

Outputs are checked against inputs (also through links) and refused if they exist unless
``--overwrite``; arguments are checked before the output is touched; one writer per log;
write errors and SIGTERM end in one line with the log readable; bad inputs name what is wrong.
"""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader

from silpose.engine import BodyModel, Camera
from silpose.errors import UserError
from silpose.kernels.fmm import distance_transform
from silpose.tracking import bench
from silpose.tracking.cli import main
from silpose.tracking.log import LogWarning, LogWriteError, RunLog, log_summary, read_log
from silpose.tracking.outputs import check_outputs, lock_output
from silpose.tracking.sources import VideoSource

CLI = [sys.executable, "-m", "silpose.tracking.cli"]


def one_line_error(capsys, *words) -> str:
    """The one line of stderr (beside the progress bar of ``track``) that says what went wrong."""
    lines = [ln for ln in capsys.readouterr().err.strip().splitlines() if "frame/s]" not in ln]
    assert len(lines) == 1 and lines[0].startswith("silpose: error: "), lines
    err = lines[0]
    for w in words:
        assert w in err, err
    return err


def video(path: Path, frames: int = 6) -> Path:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25, (64, 48))
    for i in range(frames):
        w.write(np.full((48, 64, 3), 20 * i, np.uint8))
    w.release()
    return path


@pytest.fixture(scope="module")
def precious(tmp_path_factory) -> Path:
    """A 3-frame demo run log, as a user's earlier result."""
    path = tmp_path_factory.mktemp("precious") / "precious.mcap"
    assert main(["track", "-o", str(path), "--frames", "3", "--no-images"]) == 0
    return path


# ----------------------------------------------------------------------------- 1. -o against the inputs
def test_1_track_onto_its_own_video_is_refused(tmp_path, capsys):
    src = video(tmp_path / "same.avi")
    before = src.read_bytes()
    for extra in ([], ["--overwrite"]):
        assert main(["track", str(src), "-o", str(src), *extra]) == 2
        one_line_error(capsys, "--output", "is an input")
    link = tmp_path / "link.avi"
    link.symlink_to(src)
    hard = tmp_path / "hard.avi"
    os.link(src, hard)
    for out in (link, hard):  # the same file through a symbolic or a hard link
        assert main(["track", str(src), "-o", str(out), "--overwrite"]) == 2
        one_line_error(capsys, "is an input")
    assert src.read_bytes() == before


def test_1_output_onto_the_init_pose_is_refused(tmp_path, capsys):
    init = tmp_path / "pose.json"
    init.write_text(json.dumps({"root_ty": 0.9}))
    before = init.read_bytes()
    assert main(["track", "-o", str(init), "--init", str(init), "--frames", "1", "--overwrite"]) == 2
    one_line_error(capsys, "is an input")
    assert init.read_bytes() == before


def test_1_output_onto_an_image_of_the_input_folder_is_refused(tmp_path, capsys):
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(3):
        cv2.imwrite(str(folder / f"f{i}.png"), np.full((48, 64, 3), 50 * i, np.uint8))
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    assert main(["track", str(folder), "-o", str(folder / "f1.png"), "--overwrite"]) == 2
    one_line_error(capsys, "is an input")
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before


def test_1_export_onto_its_own_log_is_refused(precious, tmp_path, capsys):
    before = precious.read_bytes()
    assert main(["log", "export", str(precious), "-o", str(precious), "--overwrite"]) == 2
    one_line_error(capsys, "is an input")
    for sub in ("render", "plot"):
        assert main(["log", sub, str(precious), "-o", str(precious), "--overwrite"]) == 2
        one_line_error(capsys, "is an input")
    assert precious.read_bytes() == before


def test_check_outputs_compares_files_not_names(tmp_path):
    a = tmp_path / "a.txt"
    a.write_text("x")
    (tmp_path / "sub").mkdir()
    check_outputs([tmp_path / "new.txt"], [a, None])
    with pytest.raises(UserError, match="is an input"):  # another spelling of the same path
        check_outputs([tmp_path / "sub" / ".." / "a.txt"], [a], overwrite=True)
    with pytest.raises(UserError, match="exists"):
        check_outputs([a], [])
    check_outputs([a], [], overwrite=True)
    with pytest.raises(UserError, match="given twice"):
        check_outputs([tmp_path / "o", tmp_path / "o"], [])
    with pytest.raises(UserError, match="folder"):
        check_outputs([tmp_path / "sub"], [], overwrite=True)
    check_outputs([os.devnull], [])  # a device is written to, not replaced


# ----------------------------------------------------------------------------- 2. validated before touched
def test_2_bad_arguments_leave_an_existing_log_as_it_was(precious, capsys):
    before = precious.read_bytes()
    assert main(["track", "-o", str(precious), "--roi", "10,10,0,0", "--overwrite"]) == 2
    one_line_error(capsys, "--roi")
    assert main(["track", "-o", str(precious), "--frames", "1"]) == 2  # exists, no --overwrite
    one_line_error(capsys, "exists", "--overwrite")
    assert precious.read_bytes() == before
    assert log_summary(precious)["frames"] == 3


# ----------------------------------------------------------------------------- 3. one writer per log
def test_3_a_second_writer_is_refused_and_the_first_log_stays_whole(tmp_path, capsys):
    path = tmp_path / "same.mcap"
    first = RunLog(path, metadata={"run": {"start": 0}})  # holds the lock until closed
    held = path.read_bytes()
    assert main(["track", "-o", str(path), "--frames", "1", "--no-images", "--overwrite"]) == 2
    one_line_error(capsys, "being written by another process")
    with pytest.raises(UserError, match="another process"):
        RunLog(path, metadata={})
    assert path.read_bytes() == held  # the refused writers emptied nothing
    first.close()
    with open(path, "rb") as fh:  # mcap's indexed reader reads the first run's log
        assert make_reader(fh).get_summary().statistics.message_count == 1
    assert not log_summary(path)["truncated"]
    with lock_output(path) as fh:  # free again once closed
        fh.write(b"x")


def test_3_a_writer_in_another_process_is_refused(tmp_path):
    path = tmp_path / "held.mcap"
    code = ("import sys, time; from silpose.tracking.outputs import lock_output; "
            "f = lock_output(sys.argv[1]); print('held', flush=True); time.sleep(30)")
    holder = subprocess.Popen([sys.executable, "-c", code, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(UserError, match="being written by another process"):
            lock_output(path)
    finally:
        holder.kill()
        holder.wait()
    lock_output(path).close()  # the lock dies with its process


# ----------------------------------------------------------------------------- 5. write errors
def test_5_a_full_disk_is_one_line(tmp_path, capsys):
    assert main(["track", "-o", "/dev/full", "--frames", "2", "--no-images"]) == 2
    one_line_error(capsys, "No space left", "/dev/full")


def _limit_file_size(limit: int):
    def apply():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG instead
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return apply


def test_5_a_file_size_limit_mid_run_leaves_the_frames_so_far(precious, tmp_path):
    path = tmp_path / "limited.mcap"
    # the 3-frame log is about a chunk and the summary: allow some 10 frames' chunks
    limit = 2 * precious.stat().st_size
    proc = subprocess.run([*CLI, "track", "-o", str(path), "--frames", "30", "--no-images"],
                          capture_output=True, text=True, timeout=300, preexec_fn=_limit_file_size(limit))
    assert proc.returncode == 2, proc.stderr[-2000:]
    err = proc.stderr.strip().splitlines()[-1]
    assert err.startswith("silpose: error: cannot write the run log") and "File too large" in err
    assert "Traceback" not in proc.stderr
    held = int(err.split("it holds the first ")[1].split()[0])
    with pytest.warns(LogWarning, match="truncated"):
        s = log_summary(path)
    assert s["truncated"] and 0 < s["frames"] == held < 30
    with pytest.warns(LogWarning, match="truncated"):
        assert [f.index for f in read_log(path)] == list(range(held))


def test_5_an_os_error_on_the_writer_thread_is_a_log_write_error(tmp_path, monkeypatch):
    log = RunLog(tmp_path / "r.mcap", metadata={}, flush_every=1)

    def full():
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(log, "_sync", full)
    log._queue.put(log._flush)
    log._queue.join()
    with pytest.raises(LogWriteError, match="No space left on device; it holds the first 0 frames"):
        log.close()


# ----------------------------------------------------------------------------- 6. SIGTERM, early Ctrl-C
def test_6_sigterm_closes_the_log_and_says_where(tmp_path):
    path = tmp_path / "term.mcap"
    proc = subprocess.Popen([*CLI, "track", "-o", str(path), "--frames", "400", "--no-images"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 200
        while time.monotonic() < deadline:  # until a first flush reached the file
            if path.exists() and path.stat().st_size > 0:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    if log_summary(path)["frames"] >= 5:
                        break
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 143, err[-2000:]
    assert "Traceback" not in err and err.strip().splitlines()[-1] == "silpose: terminated"
    said = [ln for ln in err.splitlines() if ln.startswith("interrupted:")]
    frames = int(said[0].split()[1])
    assert said[0].endswith(f"frames in {path}")
    s = log_summary(path)
    assert not s["truncated"] and s["frames"] == frames >= 5  # closed: every frame, and the footer


@pytest.mark.parametrize("delay", [0.0, 0.05, 0.15])
def test_6_ctrl_c_as_the_command_starts_is_one_line(tmp_path, delay):
    code = ("import sys; import silpose.tracking.cli as cli; print('ready', flush=True); "
            "sys.exit(cli.main(sys.argv[1:]))")
    proc = subprocess.Popen([sys.executable, "-c", code, "track", "-o", str(tmp_path / "x.mcap"),
                             "--frames", "2", "--no-images"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 130, err[-2000:]
    assert "Traceback" not in err and err.strip().splitlines()[-1] == "silpose: interrupted"


# ----------------------------------------------------------------------------- 8. ROI outside the image
def test_8_an_roi_outside_the_image_is_refused(tmp_path, capsys):
    out = tmp_path / "roi.mcap"
    for roi in ("2000,2000,10,10", "-50,10,20,20"):
        assert main(["track", "-o", str(out), f"--roi={roi}", "--frames", "1"]) == 2
        one_line_error(capsys, "--roi", "outside the 640x480 frame")
    assert not out.exists()


# ----------------------------------------------------------------------------- 9. the rest of the list
def test_9_a_mesh_node_at_the_camera_centre_is_named(tmp_path, capsys):
    model = BodyModel.default()
    node = model.mesh(model.rest_pose()).vertices[100]
    inside, outside = tmp_path / "inside.json", tmp_path / "outside.json"
    Camera.look_at(node, node + [0, 0, -1.0], width=64, height=48).save(inside)
    Camera.look_at(node + [0, 0, 3.0], node, width=64, height=48).save(outside)
    assert main(["render", "--camera", str(inside), "-o", str(tmp_path / "in.png")]) == 2
    err = one_line_error(capsys, "camera's plane", "inside the body")
    assert "NaN" not in err
    assert not (tmp_path / "in.png").exists()
    assert main(["render", "--camera", str(outside), "-o", str(tmp_path / "out.png")]) == 0
    assert cv2.imread(str(tmp_path / "out.png")).shape == (48, 64, 3)


def test_9_unsupported_image_extensions_are_one_line(tmp_path, capsys):
    mask = tmp_path / "mask.png"
    cv2.imwrite(str(mask), np.pad(np.full((20, 10), 255, np.uint8), 10))
    foo = str(tmp_path / "x.foo")
    for argv in (["render", "-o", foo], ["smooth", str(mask), "-o", foo]):
        assert main(argv) == 2
        one_line_error(capsys, "'.foo'")
    assert not (tmp_path / "x.foo").exists()


@pytest.mark.parametrize("value", ["1e20", "100000000000000000000", "abc"])
def test_9_count_flags_out_of_range_are_one_line(tmp_path, capsys, value):
    with pytest.raises(SystemExit) as exit_:
        main(["track", "-o", str(tmp_path / "x.mcap"), "--frames", value])
    assert exit_.value.code == 2
    one_line_error(capsys, "--frames", value)


def test_9_max_distance_below_zero_is_refused():
    mask = np.zeros((8, 8), bool)
    mask[3, 3] = True
    with pytest.raises(ValueError, match="max_distance"):
        distance_transform(mask, max_distance=-1)
    assert distance_transform(mask, max_distance=0)[3, 3] == 0


CAMERA = {"fx": 500.0, "fy": 500.0, "cx": 319.5, "cy": 239.5, "width": 640, "height": 480}
K = [[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]]


@pytest.mark.parametrize("camera, field", [
    ({**CAMERA, "R": "identity"}, "R"),
    ({**CAMERA, "R": [[1, 0, 0], [0, 1], [0, 0, 1]]}, "R"),
    ({"K": K, "width": 640, "height": 480, "rvec": [0.1, 0.2]}, "rvec"),
    ({**CAMERA, "fx": "abc"}, "fx"),
    ({**CAMERA, "width": "wide"}, "width"),
])
def test_9_a_bad_camera_field_is_named(tmp_path, capsys, camera, field):
    path = tmp_path / "cam.json"
    path.write_text(json.dumps(camera))
    assert main(["render", "--camera", str(path), "-o", str(tmp_path / "r.png")]) == 2
    err = one_line_error(capsys, f"camera {field} must be")
    assert "numpy" not in err and "could not convert" not in err


def test_9_a_binary_init_file_is_named(tmp_path, capsys):
    init = tmp_path / "pose.bin.json"
    init.write_bytes(bytes(range(256)))
    assert main(["track", "-o", str(tmp_path / "x.mcap"), "--init", str(init), "--frames", "1"]) == 2
    one_line_error(capsys, str(init), "binary")


def test_9_a_video_that_claims_more_frames_warns_how_many_were_read(tmp_path):
    import struct

    data = bytearray(video(tmp_path / "ten.avi", frames=10).read_bytes())
    for tag, offset in ((b"avih", 16), (b"strh", 32)):  # the frame counts of the AVI header
        at = data.find(tag) + 8 + offset
        assert struct.unpack_from("<I", data, at) == (10,)
        struct.pack_into("<I", data, at, 20)
    claims = tmp_path / "claims.avi"
    claims.write_bytes(data)
    source = VideoSource(claims)
    assert len(source) == 20  # as the container says
    with pytest.warns(UserWarning, match="claims 20 frames but ends after 10: read 10 of the 20"):
        assert len(list(source)) == 10


# ----------------------------------------------------------------------------- the soak
def test_the_soak_runs_only_when_named():
    default = bench.chosen(None)  # finds the suites first
    assert "soak" in bench.OPT_IN and "soak" not in default
    assert set(default) == set(bench.SUITES) - bench.OPT_IN
    assert bench.chosen(["soak"]) == ["soak"]
