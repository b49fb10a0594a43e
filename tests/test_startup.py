"""Issue 28, item 1: the command line parses and dispatches before it loads a heavy library. Structural, not
a timing (the timings are tests/benchmarks/bench_startup.py): after `springlike --help`, `fit --help`,
`report --help` and a usage error, none of pandas, cvxpy, matplotlib, dask or scipy.stats is loaded."""

import json
import subprocess
import sys

import pytest

HEAVY = ("pandas", "cvxpy", "matplotlib", "dask", "scipy.stats", "pyarrow", "ezc3d", "h5py", "statsmodels")

_PROBE = """
import contextlib, io, json, sys
from reports.cli import main
with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
    code = main(sys.argv[1:])
print(json.dumps({"code": code, "loaded": [m for m in %r if m in sys.modules]}))
""" % (HEAVY,)


@pytest.mark.parametrize("argv", [["--help"], ["fit", "--help"], ["report", "--help"], ["design", "--help"],
                                  ["fit"], ["fit", "x.csv", "--method", "nonsense"]])
def test_parsing_loads_no_heavy_library(argv):
    out = subprocess.run([sys.executable, "-c", _PROBE, *argv], capture_output=True, text=True, check=True)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["code"] in (0, 2)
    assert result["loaded"] == [], result


def test_the_importable_names_are_the_packages_public_names():
    """Each package's lazy table names real objects of its modules, and `from package import name` works."""
    import importlib

    for package in ("protocols", "ident", "synthetic", "reports"):
        mod = importlib.import_module(package)
        for name in mod.__all__:
            assert getattr(mod, name) is not None, (package, name)
        assert set(mod.__all__) <= set(dir(mod))
        with pytest.raises(AttributeError, match="no attribute 'nope'"):
            getattr(mod, "nope")


def test_the_parsers_written_out_choices_are_the_librarys():
    from protocols import PROFILES, STOCHASTIC_KINDS, TIME_SOURCES
    from reports import argtypes

    assert (argtypes.PROFILES, argtypes.STOCHASTIC_KINDS, argtypes.TIME_SOURCES) == (PROFILES, STOCHASTIC_KINDS,
                                                                                     TIME_SOURCES)
