"""Every docstring example in the package runs, as part of the normal test run."""

import doctest
import importlib
import pkgutil

import pytest

import silpose


def _modules():
    names = ["silpose"] + [m.name for m in pkgutil.iter_modules(silpose.__path__, "silpose.")]
    for package in ("silpose.kernels", "silpose.engine", "silpose.tracking"):
        path = importlib.import_module(package).__path__
        names += [package] + [m.name for m in pkgutil.walk_packages(path, package + ".")]
    for name in names:
        if ".benchmarks" in name:
            continue  # benchmark suites have no examples; importing them needs the peers
        yield name


def _with_examples():
    finder = doctest.DocTestFinder(exclude_empty=True)
    out = []
    for name in _modules():
        module = importlib.import_module(name)
        tests = [t for t in finder.find(module, name) if t.examples]
        if tests:
            out.append(pytest.param(name, id=name))
    return out


MODULES = _with_examples()


def test_there_are_examples_to_run():
    finder = doctest.DocTestFinder(exclude_empty=True)
    count = sum(len(t.examples) for name in _modules() for t in finder.find(importlib.import_module(name), name))
    assert len(MODULES) >= 8 and count >= 10


@pytest.mark.parametrize("name", MODULES)
def test_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE,
                             verbose=False, report=True)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"
