"""The ``real`` bench suite says so, and skips, when the footage is not installed."""

from silpose.tracking.benchmarks import real


def test_real_suite_skips_without_the_footage(monkeypatch, tmp_path):
    monkeypatch.setenv("SILPOSE_VTEST", str(tmp_path / "missing.avi"))
    rows = real.bench_real(quick=True)
    assert len(rows) == 1 and rows[0].median_ms is None
    assert rows[0].note.startswith("skipped:") and "apt-get install opencv-doc" in rows[0].note
