"""``silpose bench``: every task timed for our implementation and its peers in one run.

A suite is a function registered with :func:`suite`; it returns rows built by
:func:`compare`, which warms every implementation up (Taichi compiles on the
first call; that time is reported as ``compile_ms``, never mixed into the
median), then times the implementations alternately so that machine noise hits
them alike. Suite modules live in ``silpose.tracking.benchmarks`` and are found
automatically. A suite registered with ``opt_in=True`` (a long soak) runs only
when named, never in the default run.
"""

from __future__ import annotations

import importlib
import json
import os
import pkgutil
import platform
import statistics
import time
from dataclasses import asdict, dataclass, field
from typing import Callable

SUITES: dict[str, list[Callable[[bool], list["Row"]]]] = {}
#: Suites that run only when named (``silpose bench --suite NAME``).
OPT_IN: set[str] = set()


def suite(name: str, *, opt_in: bool = False):
    """Register ``fn(quick: bool) -> list[Row]`` as part of the suite ``name``.

    Several modules may add to one suite (``kernels`` has a module per kernel).
    ``opt_in`` leaves the suite out of the default run (all suites but these).
    """

    def register(fn):
        SUITES.setdefault(name, []).append(fn)
        if opt_in:
            OPT_IN.add(name)
        return fn

    return register


@dataclass
class Row:
    suite: str
    task: str
    impl: str
    size: str
    median_ms: float | None = None
    min_ms: float | None = None
    max_ms: float | None = None
    repeats: int = 0
    compile_ms: float | None = None
    ratio_to: dict = field(default_factory=dict)
    accuracy: dict = field(default_factory=dict)
    note: str = ""


class Skip(Exception):
    """Raised by an implementation whose peer library is not installed."""


def _ms(fn) -> float:
    t = time.perf_counter()
    fn()
    return (time.perf_counter() - t) * 1e3


def compare(suite_name: str, task: str, size: str, impls: dict[str, Callable[[], object]],
            *, repeats: int = 7, accuracy: dict[str, dict] | None = None,
            notes: dict[str, str] | None = None) -> list[Row]:
    """Time ``impls`` (ours first, then peers) alternately after a warm-up.

    Each callable is run once to warm up (its time is ``compile_ms``) and then
    ``repeats`` times, interleaved with the others. ``ratio_to`` of the first
    row holds ours/peer for every peer that ran. An implementation that raises
    :class:`Skip` (or ``ImportError``) becomes a row with a note, not a crash.
    """
    accuracy = accuracy or {}
    notes = notes or {}
    rows, live = {}, {}
    for name, fn in impls.items():
        row = Row(suite_name, task, name, size, accuracy=accuracy.get(name, {}),
                  note=notes.get(name, ""))
        try:
            row.compile_ms = _ms(fn)
            live[name] = []
        except (Skip, ImportError) as exc:
            row.note = f"skipped: {exc}"
        rows[name] = row
    for _ in range(repeats):
        for name in live:
            live[name].append(_ms(impls[name]))
    for name, times in live.items():
        row = rows[name]
        row.median_ms = statistics.median(times)
        row.min_ms, row.max_ms, row.repeats = min(times), max(times), len(times)
    ours = rows[next(iter(impls))]
    if ours.median_ms:
        for name, row in rows.items():
            if row is not ours and row.median_ms:
                ours.ratio_to[name] = round(ours.median_ms / row.median_ms, 3)
    return list(rows.values())


def machine() -> dict:
    from silpose.kernels import runtime

    import taichi
    import numpy

    return {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "taichi": taichi.__version__,
        "numpy": numpy.__version__,
        "arch": runtime.arch(),
        "threads": runtime.threads(),
        "date": time.strftime("%Y-%m-%d"),
    }


def discover() -> None:
    from silpose.tracking import benchmarks

    for info in pkgutil.iter_modules(benchmarks.__path__):
        importlib.import_module(f"{benchmarks.__name__}.{info.name}")


def _fmt(v, nd=2):
    return "-" if v is None else f"{v:.{nd}f}"


def table(rows: list[Row]) -> str:
    head = ("suite", "task", "impl", "size", "median ms", "min", "max", "ours/peer", "accuracy / note")
    lines = [head]
    for r in rows:
        ratio = ", ".join(f"{v:.2f}x vs {k}" for k, v in r.ratio_to.items())
        acc = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                        for k, v in r.accuracy.items())
        lines.append((r.suite, r.task, r.impl, r.size, _fmt(r.median_ms), _fmt(r.min_ms),
                      _fmt(r.max_ms), ratio, "; ".join(x for x in (acc, r.note) if x)))
    widths = [max(len(str(line[i])) for line in lines) for i in range(len(head))]
    out = ["  ".join(str(c).ljust(w) for c, w in zip(line, widths)).rstrip() for line in lines]
    out.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(out)


def chosen(names: list[str] | None) -> list[str]:
    """The suites to run: ``names`` (checked), else every suite but the :data:`OPT_IN` ones."""
    discover()
    unknown = sorted(set(names or []) - set(SUITES))
    if unknown:
        raise ValueError(f"unknown bench suite(s) {unknown}; available: {sorted(SUITES)}")
    return list(names) if names else [n for n in SUITES if n not in OPT_IN]


def run(names: list[str] | None = None, *, quick: bool = False, json_path: str | None = None,
        echo: Callable[[str], None] = print) -> dict:
    """Run the named suites (when ``None``, all but the :data:`OPT_IN` ones), print the
    table, optionally write JSON."""
    rows: list[Row] = []
    for name in chosen(names):
        echo(f"# suite {name}{' (quick)' if quick else ''}")
        got = [row for fn in SUITES[name] for row in fn(quick)]
        echo(table(got))
        rows.extend(got)
    report = {"machine": machine(), "quick": quick, "results": [asdict(r) for r in rows]}
    if json_path:
        with open(json_path, "w") as fh:
            json.dump(report, fh, indent=2)
        echo(f"wrote {json_path}")
    return report
