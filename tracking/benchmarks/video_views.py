"""Bench ``video_views``: a multi-view mocap run through the video path gives the mocap run's poses.

A 4-view :class:`~silpose.tracking.mocap.MocapSource` is tracked twice: as
itself, and as what a user of a real rig would have, written by
:func:`export_views` (one lossless FFV1 video per view, its cameras as a
TOML calibration, each view's empty room as a PNG) and read back through
:func:`~silpose.tracking.views.open_views` with those backgrounds, as
``silpose track V1 V2 V3 V4 --calibration CALIB.toml --background B1 ...``
does. The score is the distance between the two runs' logged joints
(:func:`logged_joints`), frame by frame: mean and max, mm.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from silpose.tracking.bench import Row, suite

CLIPS = ("walk", "run")
#: The lossless codec the videos are written with (FFmpeg's FFV1, in AVI).
FOURCC, SUFFIX = "FFV1", ".avi"


def export_views(source, folder) -> tuple[list[Path], Path, list[Path]]:
    """Write a multi-view source as a rig's files in ``folder``: one video per view
    (named by :func:`~silpose.tracking.run.view_names`), ``calibration.toml`` and one
    background PNG per view. Returns (videos, calibration, backgrounds), in view order."""
    import cv2

    from silpose.engine import save_calibration
    from silpose.engine.calibration import CalibratedView
    from silpose.tracking.run import view_names

    folder, names = Path(folder), view_names(source)
    videos = [folder / f"{name}{SUFFIX}" for name in names]
    writers = [cv2.VideoWriter(str(p), cv2.VideoWriter_fourcc(*FOURCC), source.fps, tuple(source.size))
               for p in videos]
    if not all(w.isOpened() for w in writers):
        raise RuntimeError(f"OpenCV cannot write {FOURCC} video here")
    try:
        for frame in source:
            for writer, image in zip(writers, frame.images):
                writer.write(image)
    finally:
        for writer in writers:
            writer.release()
    calibration = folder / "calibration.toml"
    save_calibration(calibration, [CalibratedView(n, c) for n, c in zip(names, source.cameras)])
    backgrounds = [folder / f"{name}_background.png" for name in names]
    for path, image in zip(backgrounds, source.backgrounds):
        cv2.imwrite(str(path), image)
    return videos, calibration, backgrounds


def logged_joints(path) -> dict[int, dict[str, np.ndarray]]:
    """Each frame's world joint positions (m) in a run log, by frame index and joint name:
    its ``/model/transforms`` (parent-relative) chained from ``world``."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory
    from scipy.spatial.transform import Rotation

    frames = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, _, message, decoded in reader.iter_decoded_messages(topics=["/model/transforms"]):
            world, joints = {"world": np.eye(4)}, {}
            for tf in decoded.transforms:
                if tf.parent_frame_id not in world:     # the floor's frame, above the world
                    continue
                rel = np.eye(4)
                q = tf.rotation
                rel[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
                rel[:3, 3] = tf.translation.x, tf.translation.y, tf.translation.z
                world[tf.child_frame_id] = world[tf.parent_frame_id] @ rel
                joints[tf.child_frame_id] = world[tf.child_frame_id][:3, 3]
            frames[message.sequence] = joints
    return frames


def joint_differences(a, b, names) -> np.ndarray:
    """(frames, joints) distances in mm between two :func:`logged_joints` of the same frames."""
    if sorted(a) != sorted(b):
        raise ValueError(f"the runs log different frames: {sorted(a)} and {sorted(b)}")
    return 1e3 * np.array([[np.linalg.norm(a[k][n] - b[k][n]) for n in names] for k in sorted(a)])


def compare_runs(clip: str, frames: int, folder, *, width: int = 640, height: int = 480) -> tuple[dict, str]:
    """Track ``clip``'s 4-view mocap source and its exported videos; (accuracy, note)."""
    from silpose.engine import BodyModel
    from silpose.tracking.mocap import MocapSource
    from silpose.tracking.run import track
    from silpose.tracking.views import open_views

    folder = Path(folder)
    source = MocapSource(clip, 4, frames=frames, width=width, height=height)
    videos, calibration, backgrounds = export_views(source, folder)
    t0 = time.perf_counter()
    track(source, folder / "mocap.mcap", progress=False, images=False)
    t1 = time.perf_counter()
    track(open_views(videos, calibration), folder / "video.mcap", background=backgrounds, progress=False,
          images=False)
    t2 = time.perf_counter()
    names = [p.joint for p in BodyModel.default().parts]
    d = joint_differences(logged_joints(folder / "mocap.mcap"), logged_joints(folder / "video.mcap"), names)
    acc = {"mean_mm": round(float(d.mean()), 3), "max_mm": round(float(d.max()), 3), "frames": len(d)}
    return acc, f"mocap run {t1 - t0:.0f} s, video run {t2 - t1:.0f} s"


def rows(clips=CLIPS, frames: int = 20) -> list[Row]:
    """One row per clip: the video path against its mocap source, ``frames`` frames of 4 views."""
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for clip in clips:
            folder = Path(tmp) / clip
            folder.mkdir()
            acc, note = compare_runs(clip, frames, folder)
            out.append(Row("video_views", clip, "silpose", f"4 views, {acc['frames']} frames 640x480",
                           accuracy=acc, note=note))
    return out


@suite("video_views", opt_in=True)
def bench_video_views(quick: bool) -> list[Row]:
    return rows(CLIPS[:1], 4) if quick else rows()
