"""The tracker on the built-in demo: prediction, automatic start, failures, the run log, the CLI."""

import threading

import numpy as np
import pytest

from silpose.engine import BodyModel, draw_model, render_silhouette
from silpose.engine.fit import FitResult
from silpose.engine.silhouette import SilhouetteExtractor
from silpose.tracking import read_log
from silpose.tracking.cli import main
from silpose.tracking.demo import DemoSource
from silpose.tracking.log import CHANNELS, log_summary
from silpose.tracking.sources import Frame
from silpose.engine.metrics import pose_errors
from silpose.tracking.run import track
from silpose.tracking.start import headings_facing
from silpose.tracking import tracker as tracker_module
from silpose.tracking.tracker import Tracker, TrackerConfig

MODEL = BodyModel.default()
#: A cheap automatic start for the tests that are not about it.
QUICK_START = TrackerConfig(start_headings_deg=(90.0,), start_refine=1)


def truth_pose(demo, index):
    """The demo's true joint parameters on the tracker's own shape and proportions."""
    x = MODEL.rest_pose()
    x[: MODEL.n_joint] = demo.truth(index)[: MODEL.n_joint]
    return x


def iou(a, b):
    return (a & b).sum() / (a | b).sum()


class Edited:
    """The demo with some frames replaced: ``empty`` frames show the bare background;
    iterating past ``interrupt_at`` raises KeyboardInterrupt (a Ctrl-C)."""

    def __init__(self, demo, empty=(), interrupt_at=None):
        self.demo, self.empty, self.interrupt_at = demo, set(empty), interrupt_at
        self.name, self.fps, self.size = "edited demo", demo.fps, demo.size
        self.camera, self.background = demo.camera, demo.background

    def __len__(self):
        return len(self.demo)

    def __iter__(self):
        for f in self.demo:
            if f.index == self.interrupt_at:
                raise KeyboardInterrupt
            yield Frame(f.index, f.time_s, self.demo.background.copy()) if f.index in self.empty else f


class Crowded:
    """The demo with a second, nearer person standing still on the left of the walker."""

    def __init__(self, demo):
        self.demo, self.name, self.fps, self.size = demo, "crowded demo", demo.fps, demo.size
        self.camera, self.background = demo.camera, demo.background
        self.other = MODEL.pose(root_tx=-1.6, root_tz=1.2, l_shoulder_z=0.5, r_shoulder_z=0.4)

    def __len__(self):
        return len(self.demo)

    def __iter__(self):
        for f in self.demo:
            yield Frame(f.index, f.time_s, draw_model(MODEL, self.other, self.camera, background=f.image))


def fit(iou_value, energy=1.0):
    return FitResult(MODEL.rest_pose(), energy, {}, 3, True, "xtol", iou=iou_value)


# ----------------------------------------------------------------------------- parts, no fit needed
def test_constant_velocity_prediction_is_clipped_to_the_limits():
    tr = Tracker(MODEL, DemoSource(frames=1).camera, SilhouetteExtractor(),
                 config=TrackerConfig(velocity=1.0, root_velocity=1.0))
    a = MODEL.pose(l_knee=0.2, root_tx=0.0)
    b = MODEL.pose(l_knee=0.5, root_tx=0.1)
    tr.good.extend([(4, a), (5, b)])
    p = tr.predict(6)
    assert p[MODEL.index["l_knee"]] == pytest.approx(0.8) and p[MODEL.index["root_tx"]] == pytest.approx(0.2)
    assert tr.predict(7)[MODEL.index["root_tx"]] == pytest.approx(0.3)          # over a gap, per frame
    tr.good.extend([(6, MODEL.pose(l_knee=2.5))])
    assert tr.predict(7)[MODEL.index["l_knee"]] == pytest.approx(MODEL.limits[1][MODEL.index["l_knee"]])
    damped = Tracker(MODEL, DemoSource(frames=1).camera, SilhouetteExtractor(),
                     config=TrackerConfig(velocity=0.5, root_velocity=0.25))
    damped.good.extend([(4, a), (5, b)])
    assert damped.predict(6)[MODEL.index["l_knee"]] == pytest.approx(0.65)
    assert damped.predict(6)[MODEL.index["root_tx"]] == pytest.approx(0.125)   # the root's own damping
    shaped = MODEL.pose(b, **{"chest.a1": 0.2})
    damped.good.extend([(5, a), (6, shaped)])
    assert damped.predict(7)[MODEL.index["chest.a1"]] == pytest.approx(0.2)  # shape is not extrapolated


def test_failure_detection():
    tr = Tracker(MODEL, DemoSource(frames=1).camera, SilhouetteExtractor(), config=TrackerConfig())
    assert tr.failed(fit(0.3)) and not tr.failed(fit(0.7))          # no track yet: only min_iou
    tr.ious.extend([0.92, 0.9, 0.91, 0.9, 0.93])                    # a clean track: 0.7 has failed
    assert tr.failed(fit(0.7)) and not tr.failed(fit(0.8))
    assert tr.weak(fit(0.85)) and not tr.weak(fit(0.89))            # a little under the usual: searched
    tr.lose()
    tr.ious.extend([0.7, 0.72, 0.68, 0.7, 0.69])                    # real footage: 0.7 is usual
    assert not tr.failed(fit(0.65)) and tr.failed(fit(0.5)) and not tr.weak(fit(0.69))
    assert tr.failed(fit(float("nan"))) and tr.failed(fit(0.9, float("nan")))
    tr.energies.extend([1.0, 1.2, 0.9])
    # an energy jump fails a fit that is weak too (under the usual 0.7 - 0.03), not one at the usual IoU
    assert tr.failed(fit(0.6, energy=4.5)) and not tr.failed(fit(0.6, energy=3.0))
    assert not tr.failed(fit(0.9, energy=4.5))


def test_the_views_around_the_body_fit_without_the_area_and_hold_the_heading_less():
    """One or two views keep the area term and the root's 3° pull; three or more leave the area out and
    pull the root by 10°; a setting given in the config wins in any number of views."""
    cams = DemoSource(frames=1, views=4).cameras
    for views, terms, root_deg in ((1, ("area", "attraction", "explanation"), 3.0),
                                   (2, ("area", "attraction", "explanation"), 3.0),
                                   (3, ("attraction", "explanation"), 10.0), (4, ("attraction", "explanation"), 10.0)):
        tr = Tracker(MODEL, cams[:views], [SilhouetteExtractor() for _ in range(views)])
        assert tr._options()["terms"] == terms
        assert np.allclose(np.degrees(tr._reference_sigma[3:6]), root_deg)
    tr = Tracker(MODEL, cams, [SilhouetteExtractor() for _ in cams],
                 config=TrackerConfig(terms=("area", "attraction"), reference_sigma_root_deg=5.0))
    assert tr._options()["terms"] == ("area", "attraction")
    assert np.allclose(np.degrees(tr._reference_sigma[3:6]), 5.0)


def test_the_views_are_extracted_in_threads_as_one_after_another(monkeypatch):
    """Views of their own extractors go through the extraction threads, and come out as they would
    one after another: the same silhouettes, subjects and fits."""
    pool, workers = tracker_module._EXTRACTION, set()

    class Noted:      # the tracker's threads, noting which ran each view
        def map(self, fn, items):
            def noted(v):
                workers.add(threading.get_ident())
                return fn(v)
            return pool.map(noted, items)

    class Serial:
        map = staticmethod(map)

    demo = DemoSource(frames=2, views=2, start=30)
    frames, runs = list(demo), []
    for executor in (Noted(), Serial()):
        monkeypatch.setattr(tracker_module, "_EXTRACTION", executor)
        tr = Tracker(MODEL, demo.cameras, [SilhouetteExtractor(b) for b in demo.backgrounds],
                     config=QUICK_START, init=truth_pose(demo, 30))
        runs.append([tr.step(f.index, f.views) for f in frames])
    assert workers and threading.get_ident() not in workers
    for threaded, serial in zip(*runs):
        assert all(np.array_equal(a, b) for a, b in zip(threaded.silhouettes, serial.silhouettes))
        assert [s.area for s in threaded.subjects] == [s.area for s in serial.subjects]
        assert np.array_equal(threaded.params, serial.params)


def test_a_restart_of_a_person_still_followed_keeps_the_way_they_faced():
    """Failures until a fresh start: while the subject is followed, the start's headings stay within
    90° of the last fit's (a silhouette cannot tell front from back); once it is not, all of them."""
    turned = MODEL.pose(root_ry=np.radians(-160))
    failed = FitResult(turned, 1.0, {}, 3, True, "xtol", iou=0.1)
    for state, expected in (("tracking", (-150, -120, -90, 120, 150, 180)), ("lost", None)):
        tr = Tracker(MODEL, DemoSource(frames=1).camera, SilhouetteExtractor(), config=TrackerConfig())
        tr.identity[0].state = state
        tr.good.append((0, turned))
        index = 1
        while tr.good:
            assert tr._judge(index, failed, recovered=False) == "failed"
            index += 1
        assert index - 1 == TrackerConfig().reinit_after * (4 if state == "tracking" else 1)
        assert headings_facing(tr.config.start_headings_deg, tr._facing) == (expected or tr.config.start_headings_deg)
        tr.lose()                                             # the person gone: any heading again
        assert tr._facing is None


def test_pose_errors_vanish_at_the_truth_only():
    demo = DemoSource(frames=1)
    zero = pose_errors(demo.model, demo.truth(0), demo.camera, demo.truth(0), demo.truth_joints(0))
    assert all(v == pytest.approx(0.0, abs=1e-9) for v in zero.values())
    off = pose_errors(demo.model, demo.model.pose(demo.truth(0), l_knee=1.0), demo.camera,
                      demo.truth(0), demo.truth_joints(0))
    assert off["joint_angle_deg"] == pytest.approx(np.degrees(1.0 - demo.truth(0)[MODEL.index["l_knee"]]) / 28)
    assert off["joint_2d_px"] > 0.5 and off["joint_3d_mm"] > 5


# ----------------------------------------------------------------------------- with the fit
@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    demo = DemoSource(frames=3)
    path = tmp_path_factory.mktemp("run") / "run.mcap"
    summary = track(demo, path, init=truth_pose(demo, 0), progress=False)
    return demo, path, summary


def test_log_has_every_channel_and_matches_the_tracker(short_run):
    demo, path, summary = short_run
    info = log_summary(path)
    assert not info["truncated"] and info["frames"] == summary.frames == 3
    assert {c["topic"] for c in info["channels"]} == set(CHANNELS)
    assert info["config"]["camera"] == demo.camera.to_dict()
    frames = list(read_log(path, images=True))
    assert [f.index for f in frames] == [0, 1, 2]
    errors = []
    for f in frames:
        fit = f.fit
        assert fit["param_names"] == MODEL.param_names and fit["status"] != "no_person"
        assert set(fit["timings_ms"]) == {"predict", "extract", "smooth", "distance", "fit", "log"}
        assert set(fit["terms"]) >= {"area", "attraction"}
        assert f.image.shape == f.overlay.shape == (480, 640, 3) and f.silhouette.dtype == bool
        # the logged iou is that of the logged params against the logged silhouette
        model_mask = render_silhouette(MODEL, np.array(fit["params"]), demo.camera)
        assert iou(model_mask, f.silhouette) == pytest.approx(fit["iou"], abs=1e-6)
        # and the logged errors those of the logged params against the logged truth
        gt = f.ground_truth
        assert np.allclose(gt["params"], demo.truth(f.index)) and np.allclose(gt["joints"], demo.truth_joints(f.index))
        again = pose_errors(MODEL, np.array(fit["params"]), demo.camera, np.array(gt["params"]), np.array(gt["joints"]))
        assert again == pytest.approx(gt["errors"])
        errors.append(again["joint_2d_px"])
    assert summary.mean_iou == pytest.approx(np.mean([f.fit["iou"] for f in frames]))
    assert summary.joint_2d_px == pytest.approx(np.mean(errors))
    assert frames[0].fit["mode"] == "start" and frames[1].fit["mode"] == "track"
    assert frames[1].fit["subject"]["reason"] == "largest overlap with prior"


def test_no_person_is_logged_and_tracking_resumes(tmp_path):
    demo = DemoSource(frames=5)
    source = Edited(demo, empty={2})
    summary = track(source, tmp_path / "gap.mcap", init=truth_pose(demo, 0), images=False,
                    progress=False, config=QUICK_START)
    fits = [f.fit for f in read_log(tmp_path / "gap.mcap")]
    assert [f["status"] == "no_person" for f in fits] == [False, False, True, False, False]
    assert fits[2]["params"] == [] and fits[2]["iou"] is None and fits[2]["subject"] is None
    assert fits[3]["mode"] == "start" and fits[4]["mode"] == "track"       # automatic start again
    assert fits[3]["iou"] > 0.7 and fits[4]["iou"] > 0.7
    assert summary.no_person == 1 and summary.starts == 2


def test_ctrl_c_closes_the_log_first(tmp_path, capsys):
    demo = DemoSource(frames=5)
    path = tmp_path / "cut.mcap"
    with pytest.raises(KeyboardInterrupt):
        track(Edited(demo, interrupt_at=2), path, init=truth_pose(demo, 0), images=False, progress=False)
    info = log_summary(path)
    assert not info["truncated"] and info["frames"] == 2
    assert f"2 frames in {path}" in capsys.readouterr().err


def test_cli_track_demo_and_errors(tmp_path, capsys):
    demo = DemoSource(frames=1)
    pose = tmp_path / "pose.json"
    MODEL.save_pose(pose, truth_pose(demo, 0))
    out = tmp_path / "cli.mcap"
    assert main(["track", "-o", str(out), "--frames", "1", "--init", str(pose), "--no-images"]) == 0
    printed = capsys.readouterr().out
    assert "1 frames" in printed and "against the truth" in printed
    assert log_summary(out)["frames"] == 1
    (tmp_path / "bad.mp4").write_bytes(b"not a video")
    for argv in (["track", str(tmp_path / "missing.mp4")], ["track", str(tmp_path / "bad.mp4")],
                 ["track", "--roi", "1,2,3"], ["track", "--init", str(tmp_path / "none.json")]):
        assert main(argv + ["-o", str(tmp_path / "x.mcap")]) == 2
        err = capsys.readouterr().err
        assert err.startswith("silpose: error: ") and err.count("\n") == 1 and "Traceback" not in err


def test_demo_tracked_with_the_automatic_start_meets_the_targets(tmp_path):
    """30 frames of the demo from the automatic start: mean IoU >= 0.9, joints within 5 px."""
    summary = track(None, tmp_path / "demo.mcap", frames=30, images=False, progress=False)
    print(summary)
    assert summary.frames == 30 and summary.no_person == 0
    assert summary.mean_iou >= 0.9
    assert summary.joint_2d_px <= 5.0


def test_with_two_people_the_tracker_keeps_to_its_subject(tmp_path):
    demo = DemoSource(frames=4)
    crowd = Crowded(demo)
    other = render_silhouette(MODEL, crowd.other, demo.camera)
    walker = [render_silhouette(demo.model, demo.truth(i), demo.camera) for i in range(4)]
    # no roi: the largest person-sized component, here the nearer bystander
    tr = Tracker(MODEL, demo.camera, SilhouetteExtractor(demo.background), config=QUICK_START,
                 init=truth_pose(demo, 0))
    first = tr.step(0, next(iter(crowd)).image)
    assert first.subject.candidates == 2 and iou(first.silhouette, other) > 0.8
    # a roi on the walker picks it, and the prediction keeps to it frame after frame
    ys, xs = np.nonzero(walker[0])
    roi = (int(xs.min()), int(ys.min()), int(np.ptp(xs)) + 1, int(np.ptp(ys)) + 1)
    track(crowd, tmp_path / "crowd.mcap", roi=roi, init=truth_pose(demo, 0), progress=False,
          config=QUICK_START)
    frames = list(read_log(tmp_path / "crowd.mcap", images=["silhouette"]))
    assert len(frames) == 4
    for f in frames:
        assert f.fit["subject"]["candidates"] == 2 and f.fit["subject"]["reason"]
        assert iou(f.silhouette, walker[f.index]) > 0.9 and iou(f.silhouette, other) < 0.05
        assert f.fit["iou"] > 0.85


def test_a_turning_walker_is_followed_round_the_turn(tmp_path):
    """Frames 40-149 of the demo from the true pose: the walker turns from 109° to 203°. With the
    search held to the prediction the fit put the turn in its twists and fell to IoU 0.81 over the
    last 50 frames; free of it, and with the body's turns among its starts, the heading follows."""
    demo = DemoSource(frames=110, start=40)
    track(None, tmp_path / "turn.mcap", start=40, frames=110, init=truth_pose(demo, 40), images=False,
          progress=False)
    frames = list(read_log(tmp_path / "turn.mcap"))
    assert len(frames) == 110 and not [f.index for f in frames if f.fit["status"] == "failed"]
    assert np.mean([f.fit["iou"] for f in frames[-50:]]) >= 0.85
    ry = MODEL.index["root_ry"]
    assert abs(np.degrees(frames[-1].fit["params"][ry] - demo.truth(149)[ry])) < 30


def test_after_a_resize_the_next_fit_has_no_reference(monkeypatch):
    """The poses kept are of the body before: its root stood where that body's silhouette fitted
    (nearer or farther along the ray than the new body's), and 5 cm of pull held the next fits there."""
    from silpose.engine.body_size import scaled_body

    demo = DemoSource(frames=3)
    tr = Tracker(MODEL, demo.camera, SilhouetteExtractor(demo.background), config=QUICK_START,
                 init=truth_pose(demo, 0))
    referenced, fit = [], tr._fit
    monkeypatch.setattr(tr, "_fit", lambda *a, reference=None, **k: referenced.append(reference is not None)
                        or fit(*a, reference=reference, **k))
    frames = list(demo)
    tr.step(0, frames[0].image)
    tr.resize(*scaled_body(MODEL, 0.95, 1.0))
    tr.step(1, frames[1].image)
    tr.step(2, frames[2].image)
    assert referenced == [True, False, True]
