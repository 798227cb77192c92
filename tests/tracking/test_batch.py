"""``silpose batch`` on a local Ray with 2 workers: the logs and the summary against
``log_summary``, a rerun that skips, a source that fails alone, a worker killed mid-task;
source discovery; the in-process fallback without Ray."""

import csv
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path

import pytest
import ray

from silpose.errors import UserError
from silpose.tracking.batch import FIELDS, Sequence, discover, run_batch
from silpose.tracking.cli import main
from silpose.tracking.log import log_summary
from silpose.tracking.tracker import TrackerConfig

FRAMES = 6
#: A cheap automatic start: the tests are about the batch, not the start.
QUICK = TrackerConfig(start_headings_deg=(-90.0, 0.0, 90.0, 180.0), start_refine=1)
LINUX = sys.platform.startswith("linux")


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield
    finally:
        ray.shutdown()


def _holder(path: str) -> int | None:
    """The pid of another process that has ``path`` open (Linux /proc)."""
    for pid in filter(str.isdigit, os.listdir("/proc")):
        if int(pid) == os.getpid():
            continue
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
            if any(os.readlink(f"/proc/{pid}/fd/{fd}") == path for fd in fds):
                return int(pid)
        except OSError:
            continue
    return None


def _run_and_kill(seqs, out, victim, retries):
    """``run_batch`` in a thread; SIGKILL the worker once it writes ``victim``. (rows, the pid killed)."""
    got = {}
    run = threading.Thread(target=lambda: got.update(rows=run_batch(
        seqs, out, workers=2, frames=FRAMES, images=False, config=QUICK, retries=retries, progress=False)))
    run.start()
    killed = None
    deadline = time.monotonic() + 60
    while LINUX and killed is None and run.is_alive() and time.monotonic() < deadline:
        pid = _holder(victim)  # the worker writing the log: mid-task
        if pid is not None:
            os.kill(pid, signal.SIGKILL)
            killed = pid
        time.sleep(0.05)
    run.join(180)
    return got["rows"], killed


def sequences(outdir, broken):
    """Three short sequences (the demo, a motion-capture clip, the demo under another name)
    and an unreadable video."""
    found = discover(["demo", "mocap:walk", broken], outdir)
    return [*found[:2], Sequence("demo-b", "demo", str(Path(outdir, "demo-b.mcap"))), found[2]]


@pytest.fixture(scope="module")
def first_run(local_ray, tmp_path_factory):
    """The batch of :func:`sequences`, the first one's worker killed (SIGKILL) while it writes its log."""
    tmp = tmp_path_factory.mktemp("batch")
    broken = tmp / "broken.mp4"
    broken.write_bytes(b"not a video")
    out = tmp / "out"
    seqs = sequences(out, broken)
    rows, killed = _run_and_kill(seqs, out, seqs[0].output, retries=2)
    return out, seqs, rows, killed


def test_logs_complete_and_summary_matches_each_log(first_run):
    out, seqs, rows, _ = first_run
    assert [r["name"] for r in rows] == [s.name for s in seqs]
    with open(out / "summary.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    assert tuple(table[0]) == FIELDS and len(table) == len(seqs)
    report = json.loads((out / "summary.json").read_text())
    assert report["mode"] == "ray" and report["sequences"] == rows
    for row, csv_row, seq in zip(rows[:3], table, seqs):
        s = log_summary(seq.output)
        assert row["status"] == "ok" and not s["truncated"]
        assert row["frames"] == s["frames"] == FRAMES
        assert row["mean_iou"] == pytest.approx(s["stats"]["mean_iou"], rel=1e-12)
        assert row["failures"] == s["stats"]["failures"]
        assert float(csv_row["mean_iou"]) == row["mean_iou"] and int(csv_row["frames"]) == FRAMES
        assert row["fps"] > 0 and row["joint_3d_mm"] is not None  # both sources have a ground truth


def test_unreadable_source_fails_alone(first_run):
    out, seqs, rows, _ = first_run
    bad = rows[3]
    assert bad["status"] == "failed" and bad["frames"] is None
    assert "cannot open video" in bad["error"] and "broken.mp4" in bad["error"]
    assert "\n" not in bad["error"]
    assert not Path(seqs[3].output).exists()


def test_rerun_skips_every_complete_log(first_run, capsys):
    out, seqs, rows, _ = first_run
    stamps = [os.stat(s.output).st_mtime_ns for s in seqs[:3]]
    again = run_batch(seqs, out, workers=2, frames=FRAMES, images=False, config=QUICK, progress=False)
    assert [r["status"] for r in again] == ["skipped"] * 3 + ["failed"]
    assert [os.stat(s.output).st_mtime_ns for s in seqs[:3]] == stamps
    for before, after in zip(rows[:3], again):  # read back from the logs: the tracker's own numbers
        for key in ("frames", "failures", "recoveries", "fps"):
            assert after[key] == before[key], key
        for key in ("mean_iou", "joint_2d_px", "joint_3d_mm", "joint_angle_deg"):
            assert after[key] == pytest.approx(before[key], rel=1e-9), key
    # the command line names the demo alike and finds its log complete
    assert main(["batch", "demo", "-o", str(out), "--frames", str(FRAMES), "--no-images"]) == 0
    assert "0 tracked, 1 skipped" in capsys.readouterr().out


def test_truncated_log_is_redone(local_ray, tmp_path):
    seq = Sequence("cut", "demo", str(tmp_path / "cut.mcap"))
    run_batch([seq], tmp_path, frames=3, images=False, config=QUICK, progress=False)
    data = Path(seq.output).read_bytes()
    Path(seq.output).write_bytes(data[: len(data) // 2])
    with pytest.warns(Warning, match="truncated"):
        assert log_summary(seq.output)["truncated"]
    [row] = run_batch([seq], tmp_path, frames=3, images=False, config=QUICK, progress=False)
    s = log_summary(seq.output)
    assert row["status"] == "ok" and not s["truncated"] and s["frames"] == 3


def test_worker_killed_mid_task_is_retried(first_run):
    out, seqs, rows, killed = first_run
    if not LINUX:
        pytest.skip("the worker is found through /proc")
    assert killed is not None, "never saw the worker write its log"
    s = log_summary(seqs[0].output)
    assert rows[0]["status"] == "ok", rows[0]["error"]
    assert not s["truncated"] and s["frames"] == rows[0]["frames"] == FRAMES


def test_worker_killed_beyond_retries_fails_alone(local_ray, tmp_path):
    if not LINUX:
        pytest.skip("the worker is found through /proc")
    seq = Sequence("doomed", "demo", str(tmp_path / "doomed.mcap"))
    [row], killed = _run_and_kill([seq], tmp_path, seq.output, retries=0)
    assert killed is not None
    assert row["status"] == "failed" and "Worker" in row["error"] and "\n" not in row["error"]


def test_without_ray_runs_in_process(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray fails
    [row] = run_batch(["demo"], tmp_path, frames=2, images=False, config=QUICK, progress=False)
    assert "one after another in this process" in capsys.readouterr().err
    assert row["status"] == "ok" and log_summary(row["log"])["frames"] == 2
    assert json.loads((tmp_path / "summary.json").read_text())["mode"] == "in-process"
    with pytest.raises(UserError, match="Ray is not installed"):
        run_batch(["demo"], tmp_path, address="auto", progress=False)


# ----------------------------------------------------------------------------- discovery
def test_discover_names_globs_and_lists(tmp_path):
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
        (tmp_path / sub / "clip.mp4").write_bytes(b"")
    (tmp_path / "frames").mkdir()
    (tmp_path / "list.txt").write_text("# clips\na/clip.mp4\n\nframes  # a folder\nmocap:walk\n")
    seqs = discover([str(tmp_path / "*" / "clip.mp4"), str(tmp_path / "list.txt"), "demo"], tmp_path / "o")
    assert [s.name for s in seqs] == ["clip", "clip-2", "frames", "mocap-walk", "demo"]
    assert seqs[0].source == str(tmp_path / "a" / "clip.mp4")  # named once, though listed twice
    assert seqs[2].source == str(tmp_path / "frames")
    assert seqs[1].output == str(tmp_path / "o" / "clip-2.mcap")
    assert [s.name for s in discover(["demo", "demo"], tmp_path)] == ["demo"]


@pytest.mark.parametrize("arg, message", [("nope.mp4", "no such source"), ("*.nothing", "no sources match")])
def test_bad_sources_refused_before_anything_runs(tmp_path, monkeypatch, capsys, arg, message):
    monkeypatch.chdir(tmp_path)
    assert main(["batch", arg, "-o", "out"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("silpose: error:") and message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_bad_values_name_the_flag(tmp_path, capsys):
    assert main(["batch", "demo", "-o", str(tmp_path), "--workers", "0"]) == 2
    assert "--workers must be" in capsys.readouterr().err
