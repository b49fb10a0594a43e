"""`springlike fit REC --nwb OUT.nwb` and `springlike export REC... --nwb DIR` (issue 29, item 4): the fit stored
beside the recording is the one `fit --json` writes, `fit OUT.nwb` fits the same recording to the same K,
export writes one file per recording, and bad input is one line with exit status 2 before any work."""

import json

import numpy as np
import pytest

from protocols import ramp_and_hold, read_recording, write_csv
from protocols.formats.nwb import read_nwb_fit
from reports import main
from synthetic import LinearSubject
from tests.reports.test_cli import _one_line_error


@pytest.fixture
def csvs(tmp_path):
    paths = []
    for i, K in enumerate(([[300.0, 10.0], [-20.0, 200.0]], [[250.0, 0.0], [0.0, 350.0]])):
        rec = LinearSubject(K=K, name=f"S0{i}").simulate(ramp_and_hold(directions=4, repetitions=1, seed=i), seed=5 + i)
        paths.append(write_csv(rec, tmp_path / f"rec{i}.csv"))
    return paths


def test_fit_nwb_stores_the_fit_json_and_reads_back(tmp_path, csvs, capsys):
    from pynwb import NWBHDF5IO

    out, js = tmp_path / "fit.nwb", tmp_path / "fit.json"
    assert main(["fit", str(csvs[0]), "--json", str(js), "--nwb", str(out)]) == 0
    written = json.loads(js.read_text())
    assert read_nwb_fit(out) == written
    with NWBHDF5IO(str(out), "r") as io:
        table = io.read().processing["stiffness"]["fit"]
        assert np.array_equal(table["K"].data[0], np.array(written["K"]))
        assert np.array_equal(table["K_se"].data[0], np.array(written["K_se"]))
        assert table["method"].data[0] == "static" and table["curl_p"].data[0] == written["curl_p"]
        assert json.loads(table["json"].data[0])["springlike_version"] == written["springlike_version"]
        assert "B" not in table.colnames  # the static fit has none
    capsys.readouterr()
    # the file is a recording: `fit out.nwb` fits the same samples to the same K
    assert main(["fit", str(out), "--format", "json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["K"] == written["K"] and again["curl_p"] == written["curl_p"]
    assert np.array_equal(read_recording(out).force, read_recording(csvs[0]).force)


def test_export_writes_one_file_per_recording_with_the_fit_when_asked(tmp_path, csvs, capsys):
    out = tmp_path / "nwb"
    assert main(["export", *map(str, csvs), "--nwb", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["rec0.nwb", "rec1.nwb"]
    assert "rec1.nwb: 5300 samples, 4 epochs" in capsys.readouterr().out
    for csv in csvs:
        back, orig = read_recording(out / f"{csv.stem}.nwb"), read_recording(csv)
        assert np.array_equal(back.position, orig.position) and np.array_equal(back.phase, orig.phase)
        assert read_nwb_fit(out / f"{csv.stem}.nwb") is None
    assert main(["export", str(csvs[1]), "--nwb", str(out), "--method", "dynamic", "--force"]) == 0
    fit = read_nwb_fit(out / "rec1.nwb")
    assert fit["method"] == "dynamic" and np.array(fit["B"]).shape == (2, 2)
    assert "its dynamic fit" in capsys.readouterr().out


def test_bad_input_is_one_line_and_exit_2_before_any_work(tmp_path, csvs, capsys):
    import datetime

    from pynwb import NWBHDF5IO, NWBFile, TimeSeries

    out = tmp_path / "nwb"
    assert main(["export", str(csvs[0]), str(tmp_path / "missing.csv"), "--nwb", str(out)]) == 2
    _one_line_error(capsys, "missing.csv: no such file")
    assert not out.exists()  # nothing written: the second input was checked before the first was exported
    (tmp_path / "a-file").write_text("")
    assert main(["export", str(csvs[0]), "--nwb", str(tmp_path / "a-file")]) == 2
    _one_line_error(capsys, "is not a folder")
    assert main(["export", *map(str, csvs), "--nwb", str(out)]) == 0
    assert main(["export", str(csvs[0]), "--nwb", str(out)]) == 2
    _one_line_error(capsys, "exists; pass --force")
    assert main(["export", str(csvs[0]), "--nwb", str(out), "--variant", "symmetric"]) == 2
    _one_line_error(capsys, "--variant applies to a fit: give --method")
    assert main(["fit", str(csvs[0]), "--nwb", str(tmp_path / "fit.h5")]) == 2
    _one_line_error(capsys, "expected a file name ending in .nwb")
    nwb = NWBFile(session_description="another tool's", identifier="x",
                  session_start_time=datetime.datetime(2024, 1, 1, tzinfo=datetime.timezone.utc))
    nwb.add_acquisition(TimeSeries(name="lfp", data=np.zeros(10), unit="V", rate=100.0))
    with NWBHDF5IO(str(tmp_path / "other.nwb"), "w") as io:
        io.write(nwb)
    assert main(["fit", str(tmp_path / "other.nwb")]) == 2
    _one_line_error(capsys, "other.nwb: an NWB file that springlike did not write")
    assert main(["export", str(tmp_path / "other.nwb"), "--nwb", str(tmp_path / "again")]) == 2
    _one_line_error(capsys, "other.nwb: an NWB file that springlike did not write")
