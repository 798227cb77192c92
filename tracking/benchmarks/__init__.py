"""Benchmark suites; every module here registers one or more with ``bench.suite``."""
