"""``silpose bench``: the report's structure, an unknown suite's error, the basin's trials (no timings asserted)."""

import json

import numpy as np

import pytest

from silpose.tracking.cli import main

FIELDS = {"suite", "task", "impl", "size", "median_ms", "min_ms", "max_ms", "repeats", "ratio_to", "accuracy"}


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    assert main(["bench", "--quick", "--suite", "geometry", "--suite", "kernels", "--json", str(out)]) == 0
    return json.loads(out.read_text())


def test_machine(report):
    machine = report["machine"]
    assert {"arch", "cpus", "taichi", "date"} <= set(machine)
    assert isinstance(machine["cpus"], int) and machine["cpus"] > 0
    assert report["quick"] is True


def test_results(report):
    results = report["results"]
    assert results
    assert {r["suite"] for r in results} == {"geometry", "kernels"}
    for r in results:
        assert FIELDS <= set(r), r
        assert isinstance(r["ratio_to"], dict) and isinstance(r["accuracy"], dict)
        if r["median_ms"] is not None:
            assert r["repeats"] > 0 and r["min_ms"] <= r["median_ms"] <= r["max_ms"]
    assert any(r["ratio_to"] for r in results)


def test_the_track_suite_reports_one_view_and_four(tmp_path):
    """Each view count's frame row with its accuracy and a row per stage, the log's drawing among them."""
    out = tmp_path / "track.json"
    assert main(["bench", "--quick", "--suite", "track", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["results"]
    frames = {r["size"]: r for r in rows if r["task"] == "frame (tracked)"}
    assert list(frames) == ["demo 5 frames 640x480", "demo 5 frames 640x480, 4 views"]
    for size, row in frames.items():
        assert row["accuracy"]["fps_tracked"] > 0 and row["accuracy"]["mean_iou"] > 0.6, row
        stages = {r["task"] for r in rows if r["size"] == size}
        assert {"stage extract", "stage fit", "stage log", "stage write"} <= stages


def test_unknown_suite(capsys):
    assert main(["bench", "--quick", "--suite", "no-such-suite"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("silpose: error:") and "no-such-suite" in err
    assert len(err.splitlines()) == 1


def test_a_batch_of_nearest_queries_answers_as_each_alone(report):
    row = next(r for r in report["results"] if r["task"] == "nearest node per pixel, a batch"
               and r["impl"] == "silpose.nearest_points_batch")
    assert row["accuracy"]["same_as_alone"] is True and row["ratio_to"]


def test_a_basin_trial_is_the_same_whatever_the_count_and_first_skips_trials():
    from silpose.engine import BodyModel, Camera
    from silpose.tracking.benchmarks.basin import random_trials
    model = BodyModel.default(rings=6, segments=8)
    camera = Camera.look_at((0, 1.0, 4.0), (0, 0.9, 0), width=64, height=48)
    three = random_trials(model, camera, 3, 20.0)
    later = random_trials(model, camera, 2, 20.0, first=1)
    for a, b in zip(three[1:], later):
        assert all(np.array_equal(u, v) for u, v in zip(a, b))
    assert not np.array_equal(three[0][0], later[0][0])
