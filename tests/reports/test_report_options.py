"""Issue 25, item 7: `report` takes every option of `fit` that applies to its --method (same names, same
validation, same defaults), and records them per row in an `options` column."""

import json

import pandas as pd
import pytest

from protocols import ramp_and_hold, write_recording
from reports import main
from synthetic import LinearSubject
from tests.ident.cascade_cases import cascade_recording

from .test_cli import _one_line_error

# the module's fixtures are computed once, on one worker, for all its tests (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("report_options")


@pytest.fixture(scope="module")
def ramp(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ramp")
    rec = LinearSubject(K=[[300.0, 20.0], [50.0, 200.0]]).simulate(ramp_and_hold(repetitions=2, seed=5), seed=5)
    return write_recording(rec, folder / "r.csv")


@pytest.fixture(scope="module")
def stoch(tmp_path_factory):
    folder = tmp_path_factory.mktemp("stoch")
    return write_recording(cascade_recording(2, duration=15.0), folder / "s.csv")


@pytest.mark.parametrize("which, argv", [
    ("ramp", ["--method", "static", "--hold-fraction", "0.3", "--baseline-window", "0.15", "--cov", "classical"]),
    ("ramp", ["--method", "static", "--variant", "symmetric"]),
    ("stoch", ["--method", "dynamic", "--cutoff", "20", "--instrument", "none"]),
    ("stoch", ["--method", "frf", "--band", "1,8", "--segment", "2", "--handle-mass", "0.2"]),
    ("stoch", ["--method", "irf", "--max-lag", "0.04"]),
])
def test_a_batch_row_is_the_fit_with_the_same_options(tmp_path, capsys, ramp, stoch, which, argv):
    path = {"ramp": ramp, "stoch": stoch}[which]
    assert main(["fit", str(path), "--json", str(tmp_path / "fit.json")] + argv) == 0
    single = json.loads((tmp_path / "fit.json").read_text())
    assert main(["report", str(path), "--out", str(tmp_path / "b"), "--workers", "1"] + argv) == 0
    capsys.readouterr()
    row = pd.read_csv(tmp_path / "b" / "results.csv").iloc[0]
    assert [row["Kxx"], row["Kxy"], row["Kyx"], row["Kyy"]] == pytest.approx(
        [single["K"][0][0], single["K"][0][1], single["K"][1][0], single["K"][1][1]], rel=1e-12)
    if single.get("M"):
        assert row["Mxx"] == pytest.approx(single["M"][0][0], rel=1e-12)
    recorded = json.loads(row["options"])
    assert recorded == json.loads(json.dumps(single["options"]))  # the same provenance as fit's JSON


@pytest.mark.parametrize("argv, match", [
    (["--cutoff", "1e9"], "--cutoff: expected a number in [0.1, 500] Hz"),
    (["--handle-mass", "0.3"], "--handle-mass applies to the dynamic, frf and irf methods"),
    (["--method", "frf", "--variant", "pd"], "--variant pd does not apply to --method frf"),
    (["--reflex-delay", "0.03"], "--reflex-delay apply to --method cascade only"),
    (["--alpha", "0.9"], "--alpha: expected a number in [1e-12, 0.5]"),
])
def test_report_validates_the_fit_options_as_fit_does(tmp_path, capsys, ramp, argv, match):
    for command in (["fit", str(ramp)], ["report", str(ramp), "--out", str(tmp_path / "o")]):
        assert main(command + argv) == 2
        _one_line_error(capsys, match)
    assert not (tmp_path / "o").exists()


def test_the_parser_knows_the_estimators_variants():
    """reports.fitting writes them out so that --help imports no estimator; they must agree with ident's."""
    from ident import DYNAMIC_VARIANTS, REFLEX_NONLINEARITIES
    from ident.static import VARIANTS
    from reports import fitting

    assert fitting.STATIC_VARIANTS == VARIANTS
    assert fitting.DYNAMIC_VARIANTS == DYNAMIC_VARIANTS
    assert fitting.REFLEX_NONLINEARITIES == REFLEX_NONLINEARITIES
    from ident.timedomain.cascade import REFLEX_DYNAMICS, REFLEX_TERMS

    assert fitting.REFLEX_DYNAMICS == REFLEX_DYNAMICS
    assert fitting.REFLEX_TERMS == REFLEX_TERMS
