"""Issue 25, item 1: `springlike info FILE...`, one screen per file for every format, ending with the fit
command that reads it; `--format json` for machines; exit 0 on a readable file even without a
perturbation, exit 2 and one line on an unreadable one."""

import json
import shlex

import numpy as np
import pytest

from protocols import Recording, ramp_and_hold, stochastic, write_recording
from reports import main
from synthetic import LinearSubject

from .test_cli import _one_line_error

# the module's fixtures are computed once, on one worker, for all its tests (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("info")


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    from tests.protocols.bag_helpers import messages, write_rosbag1, write_split

    folder = tmp_path_factory.mktemp("info")
    rec = LinearSubject(K=[[300.0, 10.0], [30.0, 200.0]]).simulate(ramp_and_hold(directions=4, repetitions=2, seed=2),
                                                                   seed=2)
    out = {s: write_recording(rec, folder / s / f"rec.{s}") for s in ("csv", "parquet", "mcap", "c3d", "mat")}
    out["split"] = write_split(messages(rec), folder / "split", parts=2)
    out["bag"] = write_rosbag1(messages(rec, ros1=True), folder / "rec.bag")
    cont = LinearSubject(K=[[300.0, 0.0], [0.0, 200.0]]).simulate(stochastic(0.002, 10.0, 10.0, seed=3), seed=3)
    bare = Recording(t=cont.t, position=cont.position, force=cont.force, commanded=cont.commanded)
    out["continuous"] = write_recording(bare, folder / "stoch.csv")
    return out


@pytest.mark.parametrize("which, fmt", [("csv", "CSV"), ("parquet", "Parquet"), ("mcap", "MCAP"), ("c3d", "C3D"),
                                        ("mat", "MATLAB v5"), ("split", "rosbag2, sqlite3 storage (2 file(s))"),
                                        ("bag", "ROS 1 bag")])
def test_info_describes_every_format_and_its_fit_command_runs(files, capsys, tmp_path, which, fmt):
    path = files[which]
    assert main(["info", str(path)]) == 0
    text = capsys.readouterr().out
    assert fmt in text and "duration" in text and "8 epoch(s)" in text
    assert "directions 0, 90, 180, 270 deg; amplitudes 8 mm" in text
    command = text.strip().splitlines()[-1].split("fit with", 1)[1].strip()
    argv = shlex.split(command)
    assert argv[:3] == ["springlike", "fit", str(path)]
    assert main(argv[1:] + ["--json", str(tmp_path / "fit.json")]) == 0  # the command a person copies works
    capsys.readouterr()
    assert json.loads((tmp_path / "fit.json").read_text())["n_epochs"] == 8


def test_info_json_and_a_continuous_perturbation(files, capsys):
    assert main(["info", str(files["continuous"]), "--format", "json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["perturbation"]["kind"] == "continuous"
    assert obj["fit_command"].endswith("--method frf")
    names = [c["name"] for c in obj["channels"]]
    assert names[:5] == ["t", "x", "y", "fx", "fy"]
    assert obj["rates_hz"]["samples"] == pytest.approx(1000.0)


def test_info_lists_topics_with_types_and_counts(files, capsys):
    assert main(["info", str(files["mcap"]), "--format", "json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    topics = {c["name"]: c for c in obj["channels"] if c["kind"] == "topic"}
    assert topics["/handle/force"]["type"] == "geometry_msgs/msg/WrenchStamped"
    assert topics["/handle/force"]["messages"] == pytest.approx(obj["duration_s"] * 1000, abs=2)


def test_info_of_several_files_and_an_unreadable_one(files, capsys, tmp_path):
    bad = tmp_path / "bad.c3d"
    bad.write_bytes(b"not a c3d file at all" * 40)
    assert main(["info", str(files["csv"]), str(bad)]) == 2
    captured = capsys.readouterr()
    assert "CSV" in captured.out
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert len(lines) == 1 and "bad.c3d" in lines[0]
    assert main(["info", str(tmp_path / "missing.csv")]) == 2
    _one_line_error(capsys, "missing.csv: no such file")


def test_info_of_a_matlab_nldat_names_its_channels(tmp_path, capsys):
    import matio
    from matio.utils.matclass import MatlabOpaque

    cell = lambda items: np.array([[np.array([s]) for s in items]], dtype=object)  # noqa: E731
    props = {"chanNames": cell(["pos1", "tq1"]), "chanUnits": cell(["Default Units"]),
             "domainIncr": np.array([[0.001]]), "domainStart": np.array([[0.0]]), "domainName": np.array(["Time (s)"]),
             "domainValues": np.array([[np.nan]]), "dataSet": np.random.default_rng(0).normal(size=(3000, 2)),
             "dataSize": np.array([[3000.0, 2.0]]), "comment": np.array(["cat2"]), "version": np.array(["2.01"])}
    matio.save_to_mat(str(tmp_path / "ankle.mat"), {"z_pf2": MatlabOpaque(props, "nldat")}, version="v7")
    assert main(["info", str(tmp_path / "ankle.mat"), "--format", "json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    (var,) = obj["channels"]
    assert var["class"] == "nldat" and var["channels"] == ["pos1", "tq1"] and var["domainIncr_s"] == 0.001
    assert "--columns x=z_pf2:pos1,fx=z_pf2:tq1" in obj["fit_command"]
    assert obj["duration_s"] == pytest.approx(2.999)


def test_a_bad_units_option_is_the_commands_error(files, capsys):
    """A unit nobody knows is the command's bad input, as in fit (one line, exit 2), not a file described with
    'not read as a recording'."""
    assert main(["info", str(files["csv"]), "--units", "position=furlong"]) == 2
    _one_line_error(capsys, "--units: unknown position unit 'furlong'")
    assert capsys.readouterr().out == ""
