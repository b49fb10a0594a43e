"""Issue 24, item 1: a batch keeps every warning its fits raise, for every method, and --strict makes them errors.

A C3D with one damaged sample gave Kyx = 67.8 N/m against 50.4 intact; `fit` warned about the spike, but
`report` said nothing anywhere. Each recording here is fitted intact and with one force sample damaged.
"""

import numpy as np
import pandas as pd
import pytest

from protocols import Recording, ramp_and_hold, write_recording
from reports import main
from reports.batch import COLUMNS, WARNING_SEPARATOR, run_batch
from synthetic import LinearSubject
from tests.ident.cascade_cases import cascade_recording

# the module's fixtures are computed once, on one worker, for all its tests (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("batch_warnings")


def _spiked(rec: Recording, where: float = 0.6) -> Recording:
    """`rec` with one force sample ruined (a flipped exponent digit: +25 N on fx)."""
    force = np.array(rec.force)
    force[int(where * rec.n_samples), 0] += 25.0
    return Recording(t=rec.t, position=rec.position, force=force, commanded=rec.commanded,
                     joint_angles=rec.joint_angles, epoch=rec.epoch, phase=rec.phase, metadata=rec.metadata)


@pytest.fixture(scope="module")
def ramp_pair(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ramp")
    rec = LinearSubject(K=[[300.0, 20.0], [50.0, 200.0]]).simulate(ramp_and_hold(repetitions=2, seed=1), seed=4)
    return [write_recording(rec, folder / "intact.c3d"), write_recording(_spiked(rec), folder / "damaged.c3d")]


@pytest.fixture(scope="module")
def stochastic_pair(tmp_path_factory):
    folder = tmp_path_factory.mktemp("stochastic")
    rec = cascade_recording(3, duration=12.0)
    return [write_recording(rec, folder / "intact.csv"), write_recording(_spiked(rec), folder / "damaged.csv")]


def _check_rows(rows, method):
    assert [r["method"] for r in rows] == [method, method]
    intact, damaged = rows
    assert intact["error"] is None and damaged["error"] is None, (intact["error"], damaged["error"])
    assert "isolated spike" not in intact["warnings"]
    assert "force x has 1 isolated spike(s)" in damaged["warnings"], damaged["warnings"]
    assert not damaged["warnings"].startswith(("damaged.csv", "damaged.c3d"))  # the file column names the file


@pytest.mark.parametrize("method, options", [
    ("dynamic", {}), ("frf", {"segment": 2.0}), ("irf", {}), ("cascade", {"delay": 0.03}),
    ("timevarying", {"process_noise": 0.05}),
])
def test_every_continuous_method_keeps_the_warning(tmp_path, stochastic_pair, method, options):
    res = run_batch(stochastic_pair, tmp_path / method, method=method, options=options, workers=1)
    _check_rows(res.rows, method)
    assert res.n_warned >= 1 and res.n_failed == 0


def test_the_warning_is_in_every_output_of_the_batch(tmp_path, ramp_pair):
    out = tmp_path / "b"
    res = run_batch(ramp_pair, out, workers=1)
    _check_rows(res.rows, "static")
    for table in (pd.read_csv(out / "results.csv", keep_default_na=False), pd.read_parquet(out / "results.parquet")):
        assert list(table.columns) == COLUMNS
        assert "isolated spike" in table.loc[1, "warnings"] and "isolated spike" not in table.loc[0, "warnings"]
    html = (out / "report.html").read_text()
    assert html.count('class="badge"') == sum(1 for r in res.rows if r["warnings"])
    assert "force x has 1 isolated spike(s)" in html and 'id="n-warned"' in html
    # the damaged fit is reported as it is (its K moved), beside the warning that says why it cannot be trusted
    assert res.rows[1]["Kxx"] != res.rows[0]["Kxx"]


def test_report_counts_the_recordings_that_warned(tmp_path, ramp_pair, capsys):
    assert main(["report", *map(str, ramp_pair), "--out", str(tmp_path / "a"), "--workers", "1"]) == 0
    err = capsys.readouterr().err
    assert "springlike: warning: 1 of 2 recordings had warnings; see the warnings column" in err


def test_strict_makes_a_warning_the_rows_error(tmp_path, ramp_pair, capsys):
    assert main(["report", *map(str, ramp_pair), "--out", str(tmp_path / "s"), "--workers", "1", "--strict"]) == 2
    err = capsys.readouterr().err
    assert "damaged.c3d: warning (--strict): force x has 1 isolated spike(s)" in err
    table = pd.read_csv(tmp_path / "s" / "results.csv", keep_default_na=False)
    assert table.loc[0, "error"] == "" and table.loc[0, "Kxx"] != ""
    assert table.loc[1, "error"].startswith("warning (--strict): ") and table.loc[1, "Kxx"] == ""


def test_fit_strict_refuses_a_warning_and_writes_nothing(tmp_path, ramp_pair, capsys):
    out = tmp_path / "fit.json"
    assert main(["fit", str(ramp_pair[1]), "--json", str(out)]) == 0
    assert "isolated spike" in capsys.readouterr().err
    out.unlink()
    assert main(["fit", str(ramp_pair[1]), "--json", str(out), "--strict"]) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and "isolated spike" in lines[0] and "--strict" in lines[0], lines
    assert not out.exists()
    assert main(["fit", str(ramp_pair[0]), "--strict"]) == 0


def test_warnings_of_one_recording_are_distinct_and_joined():
    """Two identical messages count once; different ones are joined by the separator, in order."""
    import warnings

    from reports.batch import _kept

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for text in ("a.csv: first", "a.csv: first", "second"):
            warnings.warn(text, UserWarning)
        warnings.warn("about the software", DeprecationWarning)
    assert WARNING_SEPARATOR.join(_kept(caught, "a.csv")) == "first | second"
