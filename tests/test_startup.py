"""Issue 28, item 1: the command line parses and dispatches before it loads a heavy library. Structural, not
a timing (the timings are tests/benchmarks/bench_startup.py): after `springlike --help`, `fit --help`,
`report --help` and a usage error, none of pandas, cvxpy, matplotlib, dask or scipy.stats is loaded."""

import json
import subprocess
import sys

import pytest

HEAVY = ("pandas", "cvxpy", "matplotlib", "dask", "scipy.stats", "pyarrow", "ezc3d", "h5py", "statsmodels", "pynwb",
         "hdmf")

_PROBE = """
import contextlib, io, json, sys
from reports.cli import main
with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
    code = main(sys.argv[1:])
print(json.dumps({"code": code, "loaded": [m for m in %r if m in sys.modules]}))
""" % (HEAVY,)


@pytest.mark.parametrize("argv", [["--help"], ["fit", "--help"], ["report", "--help"], ["design", "--help"],
                                  ["fit"], ["fit", "x.csv", "--method", "nonsense"], ["export", "--help"]])
def test_parsing_loads_no_heavy_library(argv):
    out = subprocess.run([sys.executable, "-c", _PROBE, *argv], capture_output=True, text=True, check=True)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["code"] in (0, 2)
    assert result["loaded"] == [], result


def test_a_csv_fit_loads_no_nwb_library(tmp_path):
    """Issue 29, item 4: pynwb (and hdmf) load when a .nwb file is read or written, not for a CSV fit; nor
    does scipy.stats (issue 28: 0.54 s of the fit's start-up; the p-values come from scipy.special)."""
    from protocols import ramp_and_hold, write_csv
    from synthetic import LinearSubject

    rec = write_csv(LinearSubject(K=[[300, 0], [0, 200]]).simulate(ramp_and_hold(directions=4, repetitions=1),
                                                                    seed=1), tmp_path / "r.csv")
    probe = _PROBE.replace(repr(HEAVY), repr(("pynwb", "hdmf", "scipy.stats", "cvxpy", "matplotlib")))
    out = subprocess.run([sys.executable, "-c", probe, "fit", str(rec)], capture_output=True, text=True, check=True)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result == {"code": 0, "loaded": []}, result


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


def test_a_name_shared_with_its_module_stays_the_function():
    """`protocols.stochastic` is a function and a module: importing the module first must not shadow it."""
    import subprocess
    import sys

    code = ("import protocols.stochastic, protocols.schedule; from protocols import multisine, stochastic; "
            "assert callable(stochastic) and callable(multisine), stochastic")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True).returncode == 0
