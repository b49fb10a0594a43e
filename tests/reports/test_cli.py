import json

import numpy as np
import pandas as pd
import pytest

from reports import main

#: DESIGN.md's `fit --json` object: exactly these keys.
# "dof" and "coordinates" (issue 26): the number of coordinates and whether they are a joint's or an end-point's
FIT_KEYS = {"method", "dof", "coordinates", "n_epochs", "K", "K_se", "Ks", "Ka", "ka", "curl", "curl_se", "curl_ci", "curl_p",
            "antisym_ratio", "k_ratio", "ellipse", "B", "M", "heteronymous_feedback", "alpha", "min_ratio", "source",
            "variant", "cov_type", "curl_df", "springlike_version"}
STATIC_KEYS = FIT_KEYS | {"K_df", "curl_reference"}  # the static fit adds each entry's df and its test's reference
CLI_STATIC_KEYS = STATIC_KEYS | {"options"}  # `fit` records the options it used


def _one_line_error(capsys, match):
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert match in lines[0], lines[0]
    return lines[0]


def test_demo_writes_the_report_folder(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    for name in ("recording.csv", "recording.json", "fit.json", "summary.txt", "ellipse.png"):
        assert (out / name).is_file()
        assert name in printed
    fit = json.loads((out / "fit.json").read_text())
    assert set(fit) == STATIC_KEYS
    truth = np.array(json.loads((out / "recording.json").read_text())["truth"]["K"])
    assert np.all(np.abs(np.array(fit["K"]) - truth) < 4 * np.array(fit["K_se"]))
    assert (out / "ellipse.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "Endpoint stiffness K" in (out / "summary.txt").read_text()
    # a second run refuses to overwrite, and says how not to
    assert main(["demo", "--out", str(out)]) == 2
    _one_line_error(capsys, "--force")
    assert main(["demo", "--out", str(out), "--force"]) == 0


def test_protocol_synth_fit_pipeline(tmp_path, capsys):
    sched = tmp_path / "schedule.csv"
    assert main(["protocol", "ramp-hold", "--directions", "6", "--repetitions", "4", "--seed", "3", "-o", str(sched)]) == 0
    assert json.loads((tmp_path / "schedule.json").read_text())["options"]["seed"] == 3
    subject = tmp_path / "subject.json"
    K = [[400.0, -30.0], [50.0, 250.0]]
    subject.write_text(json.dumps({"type": "linear", "name": "S07", "K": K, "B": [[5, 0], [0, 5]],
                                   "M": [[1.2, 0], [0, 1.2]]}))
    rec = tmp_path / "rec.csv"
    assert main(["synth", "--subject", str(subject), "--protocol", str(sched), "-o", str(rec), "--seed", "9"]) == 0
    assert json.loads((tmp_path / "rec.json").read_text())["seed"] == 9
    capsys.readouterr()
    out_json = tmp_path / "fit.json"
    assert main(["fit", str(rec), "--format", "json", "--json", str(out_json)]) == 0
    printed = json.loads(capsys.readouterr().out)
    saved = json.loads(out_json.read_text())
    assert printed == saved and set(saved) == CLI_STATIC_KEYS
    assert saved["n_epochs"] == 24 and saved["method"] == "static"
    assert saved["heteronymous_feedback"] is True  # curl = 80 N/m, ratio 0.12
    assert saved["curl"] == pytest.approx(80.0, abs=4 * saved["curl_se"])
    assert main(["fit", str(rec)]) == 0
    text = capsys.readouterr().out
    assert "subject S07" in text and "Heteronymous feedback: FLAGGED" in text


def test_fit_options_go_into_the_output(tmp_path, capsys):
    rec = tmp_path / "rec.csv"
    assert main(["synth", "-o", str(rec)]) == 0
    capsys.readouterr()
    assert main(["fit", str(rec), "--format", "json", "--alpha", "0.01", "--min-ratio", "0.2"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["alpha"] == 0.01 and out["min_ratio"] == 0.2


def test_column_mapping_from_the_command_line(tmp_path, capsys):
    rec = tmp_path / "rec.csv"
    assert main(["synth", "-o", str(rec), "--seed", "2"]) == 0
    frame = pd.read_csv(rec).rename(columns={"t": "time_s", "x": "HandX", "y": "HandY"})
    frame.to_csv(tmp_path / "lab.csv", index=False)
    capsys.readouterr()
    assert main(["fit", str(tmp_path / "lab.csv"), "--columns", "t=time_s,x=HandX,y=HandY", "--format", "json"]) == 0
    assert json.loads(capsys.readouterr().out)["n_epochs"] == 40


def _frame(n=3000):
    t = np.arange(n) / 1000.0
    return pd.DataFrame({"t": t, "x": 0.0, "y": 0.0, "fx": 0.0, "fy": 0.0, "phase": "rest"})


def test_bad_input_missing_column(tmp_path, capsys):
    path = tmp_path / "bad.csv"
    _frame().drop(columns=["fy"]).to_csv(path, index=False)
    assert main(["fit", str(path)]) == 2
    _one_line_error(capsys, "missing required column(s) fy")


def test_bad_input_non_monotonic_time(tmp_path, capsys):
    frame = _frame()
    frame.loc[100, "t"] = frame.loc[50, "t"]
    path = tmp_path / "bad.csv"
    frame.to_csv(path, index=False)
    assert main(["fit", str(path)]) == 2
    _one_line_error(capsys, "t[100]")


def test_bad_input_one_direction_protocol(tmp_path, capsys):
    sched, rec = tmp_path / "line.csv", tmp_path / "rec.csv"
    assert main(["protocol", "ramp-hold", "--directions", "2", "--start-deg", "45", "-o", str(sched)]) == 0
    assert main(["synth", "--protocol", str(sched), "-o", str(rec)]) == 0
    capsys.readouterr()
    assert main(["fit", str(rec)]) == 2
    _one_line_error(capsys, "one line")


@pytest.mark.parametrize("argv,match", [
    (["fit", "nope.csv"], "no such file"),
    (["fit", "rec.txt"], "unsupported recording format"),
    (["fit", "x.csv", "--method", "wavelet"], "invalid choice"),
    (["synth", "-o", "rec.csv", "--seed", "-4"], "seed"),
    (["protocol", "ramp-hold", "--directions", "0", "-o", "s.csv"], "directions"),
    (["nonsense"], "invalid choice"),
])
def test_bad_usage_one_line_exit_2(tmp_path, monkeypatch, capsys, argv, match):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "rec.txt").write_text("t,x\n")
    assert main(argv) == 2
    _one_line_error(capsys, match)


def test_report_of_a_recording_that_is_not_there_is_refused_before_anything_is_made(tmp_path, monkeypatch, capsys):
    """One missing path among the recordings: one line naming it, exit 2, and no report folder (it used to write a
    report of one failed row, and its line read 'RecordingError: no such file'). A file that is there but cannot be
    read is still the batch's failed row, its line without the class's name."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.csv").write_text("not,a\nrecording\n")
    assert main(["report", "bad.csv", "nope.csv", "nope2.csv", "--out", "rep"]) == 2
    _one_line_error(capsys, "nope.csv: no such file or folder (and 1 more)")
    assert not (tmp_path / "rep").exists()
    assert main(["report", "bad.csv", "--out", "rep"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("springlike: error: bad.csv: ") and "Error:" not in err[0], err


def test_bad_subject_json(tmp_path, capsys):
    subject = tmp_path / "s.json"
    subject.write_text(json.dumps({"type": "linear", "K": [[1, 2], [3]], "B": [[0, 0], [0, 0]]}))
    assert main(["synth", "--subject", str(subject), "-o", str(tmp_path / "r.csv")]) == 2
    _one_line_error(capsys, "'K' must be")
    subject.write_text(json.dumps({"type": "linear", "K": [[1, 0], [0, 1]], "Stiffness": 3}))
    assert main(["synth", "--subject", str(subject), "-o", str(tmp_path / "r.csv")]) == 2
    _one_line_error(capsys, "unknown key(s) Stiffness")
    assert not (tmp_path / "r.csv").exists()


@pytest.mark.parametrize("kind", ["stochastic", "multisine"])
def test_protocol_stochastic_and_multisine(tmp_path, capsys, kind):
    out = tmp_path / f"{kind}.json"
    extra = ["--duration", "5"] if kind == "stochastic" else ["--periods", "1"]
    assert main(["protocol", kind, "--rms", "0.003", "--seed", "4", "-o", str(out), *extra]) == 0
    obj = json.loads(out.read_text())
    assert obj["options"]["protocol"] == kind and obj["options"]["rms_m"] == 0.003 and obj["options"]["seed"] == 4
    assert set(obj["samples"]) == {"t", "x_cmd", "y_cmd", "epoch", "phase"}


@pytest.mark.parametrize("name,extra", [("rec.parquet", []), ("rec.mcap", []), ("rec.mcap", ["--profile", "json"])])
def test_synth_and_fit_every_format(tmp_path, capsys, name, extra):
    rec = tmp_path / name
    assert main(["synth", "-o", str(rec), "--seed", "5", *extra]) == 0
    capsys.readouterr()
    assert main(["fit", str(rec), "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n_epochs"] == 40 and set(out) == CLI_STATIC_KEYS


def test_fit_detects_epochs_or_takes_a_schedule(tmp_path, capsys):
    sched = tmp_path / "s.csv"
    assert main(["protocol", "ramp-hold", "--seed", "2", "-o", str(sched)]) == 0
    rec = tmp_path / "rec.csv"
    assert main(["synth", "--protocol", str(sched), "-o", str(rec), "--seed", "3"]) == 0
    bare = tmp_path / "bare.csv"
    pd.read_csv(rec).drop(columns=["phase", "epoch", "x_cmd", "y_cmd"]).to_csv(bare, index=False)
    capsys.readouterr()
    assert main(["fit", str(bare), "--format", "json"]) == 0
    detected = json.loads(capsys.readouterr().out)
    assert main(["fit", str(bare), "--schedule", str(sched), "--format", "json"]) == 0
    scheduled = json.loads(capsys.readouterr().out)
    assert detected["n_epochs"] == scheduled["n_epochs"] == 40
    np.testing.assert_allclose(detected["K"], scheduled["K"], atol=3 * np.max(scheduled["K_se"]))


def test_fit_mcap_reader_options_and_errors(tmp_path, capsys):
    rec = tmp_path / "rec.mcap"
    assert main(["synth", "-o", str(rec)]) == 0
    capsys.readouterr()
    assert main(["fit", str(rec), "--start", "10", "--end", "30", "--format", "json"]) == 0
    part = json.loads(capsys.readouterr().out)
    assert 10 <= part["n_epochs"] < 40
    assert main(["fit", str(rec), "--pose-topic", "/nope"]) == 2
    _one_line_error(capsys, "topics are: /handle/force (geometry_msgs/msg/WrenchStamped)")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(rec.read_bytes()[: rec.stat().st_size // 2])
    assert main(["fit", str(cut), "--format", "json"]) == 0
    captured = capsys.readouterr()
    assert "springlike: warning:" in captured.err and "truncated" in captured.err
    assert 5 < json.loads(captured.out)["n_epochs"] < 40
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 4)
    assert main(["fit", str(junk)]) == 2
    _one_line_error(capsys, "junk.mcap")


def test_synth_arm_subject_and_population(tmp_path, capsys):
    sched = tmp_path / "short.csv"
    # short holds and rests: the arm simulator's cost is the protocol's length (three simulations below)
    assert main(["protocol", "ramp-hold", "--directions", "4", "--repetitions", "1", "--rest", "0.2", "--hold", "0.4",
                 "--ramp", "0.1", "--return-time", "0.1", "--baseline", "0.2", "-o", str(sched)]) == 0
    arm = tmp_path / "arm.json"
    arm.write_text(json.dumps({"type": "arm", "name": "A1", "reflex": {"position_gain": [[0, 3], [0, 0]]}}))
    rec = tmp_path / "arm.mcap"
    assert main(["synth", "--subject", str(arm), "--protocol", str(sched), "-o", str(rec), "--seed", "4"]) == 0
    capsys.readouterr()
    assert main(["fit", str(rec), "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n_epochs"] == 4
    spread = tmp_path / "spread.json"
    spread.write_text(json.dumps({"cv": {"muscle_stiffness": 0.3, "lengths": 0.05}, "posture_sd_deg": [5, 5]}))
    pop = tmp_path / "pop"
    assert main(["synth", "population", "--n", "3", "--batch", "2", "--spread", str(spread), "--protocol", str(sched),
                 "-o", str(pop), "--seed", "1", "--format", "parquet"]) == 0
    summary = json.loads((pop / "population.json").read_text())
    assert [r["file"] for r in summary["recordings"]] == ["arm-0.parquet", "arm-1.parquet", "arm-2.parquet"]
    ks = [json.loads((pop / f"arm-{i}.json").read_text())["truth"]["K"] for i in range(3)]
    assert ks[0] != ks[1]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"cv": {"stiffnes": 0.3}}))
    assert main(["synth", "population", "--n", "2", "--spread", str(bad), "-o", str(tmp_path / "p2")]) == 2
    _one_line_error(capsys, "spread 'cv'")


def test_fit_dynamic_and_timevarying_from_the_command_line(tmp_path, capsys):
    sched = tmp_path / "ms.csv"
    assert main(["protocol", "multisine", "--periods", "1", "--period", "8", "-o", str(sched)]) == 0
    rec = tmp_path / "rec.parquet"
    assert main(["synth", "--protocol", str(sched), "-o", str(rec)]) == 0
    capsys.readouterr()
    assert main(["fit", str(rec), "--method", "dynamic", "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert FIT_KEYS <= set(out) and {"B_se", "M_se", "cov_type"} <= set(out)
    truth = json.loads((tmp_path / "rec.json").read_text())["truth"]
    np.testing.assert_allclose(out["K"], truth["K"], rtol=0.05, atol=2.0)
    assert np.array(out["M"]).shape == (2, 2)
    assert main(["fit", str(rec), "--method", "dynamic", "--variant", "constrained"]) == 0
    assert "constrained" in capsys.readouterr().out
    assert main(["fit", str(rec), "--method", "timevarying", "--format", "json", "--process-noise", "0.01"]) == 0
    tv = json.loads(capsys.readouterr().out)
    assert tv["tv_method"] == "kalman" and len(tv["K_t"]) == len(tv["t"])
    assert main(["fit", str(rec), "--method", "dynamic", "--variant", "huber"]) == 2
    _one_line_error(capsys, "does not apply to --method dynamic")


def test_fit_joint_space(tmp_path, capsys):
    arm = tmp_path / "arm.json"
    arm.write_text(json.dumps({"type": "arm", "reflex": {"position_gain": [[0, 3], [0, 0]]}}))
    sched = tmp_path / "s.csv"
    assert main(["protocol", "ramp-hold", "--repetitions", "1", "-o", str(sched)]) == 0
    rec = tmp_path / "r.csv"
    assert main(["synth", "--subject", str(arm), "--protocol", str(sched), "-o", str(rec)]) == 0
    capsys.readouterr()
    assert main(["fit", str(rec), "--joint-space", "--format", "json"]) == 0
    js = json.loads(capsys.readouterr().out)["joint_space"]
    assert js["reflex_antisymmetric"] == pytest.approx(1.5, abs=0.3)
    plain = tmp_path / "plain.csv"
    assert main(["synth", "-o", str(plain)]) == 0  # the linear subject: metadata has q_deg and link lengths too
    capsys.readouterr()
    assert main(["fit", str(plain), "--joint-space"]) == 0
    assert "Joint stiffness R" in capsys.readouterr().out


def test_version_and_provenance(tmp_path, capsys):
    from protocols import SPRINGLIKE_VERSION

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"springlike {SPRINGLIKE_VERSION}"
    rec = tmp_path / "rec.csv"
    assert main(["synth", "-o", str(rec), "--seed", "1"]) == 0
    capsys.readouterr()
    assert main(["fit", str(rec), "--format", "json", "--cov", "classical", "--hold-fraction", "0.4"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["springlike_version"] == SPRINGLIKE_VERSION
    assert out["options"] == {"method": "static", "variant": "unconstrained", "cov": "classical",
                              "baseline_window": 0.2, "hold_fraction": 0.4, "alpha": 0.05, "min_ratio": 0.05}


def test_a_refused_output_leaves_nothing_behind(tmp_path, capsys):
    """`fit rec --json new.json --report existing_dir` exited 2 after writing new.json."""
    rec = tmp_path / "rec.csv"
    assert main(["synth", "-o", str(rec), "--seed", "1"]) == 0
    (tmp_path / "rep").mkdir()
    (tmp_path / "rep" / "report.html").write_text("earlier")
    capsys.readouterr()
    assert main(["fit", str(rec), "--json", str(tmp_path / "new.json"), "--report", str(tmp_path / "rep")]) == 2
    _one_line_error(capsys, "report.html: exists")
    assert not (tmp_path / "new.json").exists()
    assert (tmp_path / "rep" / "report.html").read_text() == "earlier"


@pytest.mark.parametrize("argv, match", [
    (["--tv-method", "ensemble"], "--tv-method applies to --method timevarying only"),
    (["--process-noise", "0.1"], "--process-noise applies to --method timevarying --tv-method kalman only"),
])
def test_options_that_would_be_ignored_are_refused(tmp_path, capsys, argv, match):
    assert main(["fit", str(tmp_path / "rec.csv")] + argv) == 2
    _one_line_error(capsys, match)


def test_fit_frf_json(tmp_path, capsys):
    sched, rec = tmp_path / "s.csv", tmp_path / "r.csv"
    assert main(["protocol", "stochastic", "--duration", "40", "-o", str(sched)]) == 0
    assert main(["synth", "--protocol", str(sched), "-o", str(rec), "--seed", "2"]) == 0
    capsys.readouterr()
    assert main(["fit", str(rec), "--method", "frf", "--band", "0.5,8", "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert FIT_KEYS <= set(out)
    assert {"frequencies_hz", "impedance", "impedance_lo", "impedance_hi", "coherence", "band_hz", "instrument",
            "vaf", "B_se", "M_se"} <= set(out)
    n_f = len(out["frequencies_hz"])
    assert np.array(out["impedance"]["re"]).shape == (n_f, 2, 2) == np.array(out["impedance"]["im"]).shape
    assert np.array(out["coherence"]).shape == (n_f, 2) and out["band_hz"] == [0.5, 8.0]
    assert out["instrument"] == "command" and out["vaf"] > 90
    assert out["options"]["band"] == [0.5, 8.0]
    truth = np.array(json.loads(rec.with_suffix(".json").read_text())["truth"]["K"])
    assert np.all(np.abs(np.array(out["K"]) - truth) < 5 * np.array(out["K_se"]) + 0.01 * np.abs(truth).max())


def test_fit_frf_of_a_multisine_is_at_its_excited_lines(tmp_path, capsys):
    sched, rec = tmp_path / "m.csv", tmp_path / "r.csv"
    assert main(["protocol", "multisine", "-o", str(sched)]) == 0
    assert main(["synth", "--protocol", str(sched), "-o", str(rec), "--seed", "3"]) == 0
    capsys.readouterr()
    assert main(["fit", str(rec), "--method", "frf", "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    lines = json.loads(rec.with_suffix(".json").read_text())["protocol"]["frequencies_hz"]
    assert out["spectrum"] == "lines" and out["options"]["spectrum"] == "auto"
    assert set(np.round(out["frequencies_hz"], 6)) <= set(np.round(lines["x"] + lines["y"], 6))
    assert np.array(out["impedance"]["re"]).shape == (len(out["frequencies_hz"]), 2, 2)
    assert main(["fit", str(rec), "--method", "frf", "--spectrum", "welch", "--format", "json"]) == 0
    assert json.loads(capsys.readouterr().out)["spectrum"] == "welch"
    stoch = tmp_path / "s.csv"
    assert main(["protocol", "stochastic", "--duration", "30", "-o", str(stoch)]) == 0
    assert main(["synth", "--protocol", str(stoch), "-o", str(tmp_path / "sr.csv"), "--seed", "3"]) == 0
    capsys.readouterr()
    assert main(["fit", str(tmp_path / "sr.csv"), "--method", "frf", "--spectrum", "lines"]) == 2
    _one_line_error(capsys, "--spectrum lines needs a multisine recording")


def test_fit_with_an_empty_handle_calibration(tmp_path, capsys):
    hand = {"type": "linear", "K": [[340, -25], [15, 235]], "noise": {"force_rms": 0.1, "position_rms": 2e-5}}
    robot = {"type": "linear", "K": [[40, 5], [5, 25]], "noise": {"force_rms": 0.1, "position_rms": 2e-5}}
    for name, subject in (("total", hand), ("empty", robot)):
        (tmp_path / f"{name}.json").write_text(json.dumps(subject))
        assert main(["synth", "--subject", str(tmp_path / f"{name}.json"), "-o", str(tmp_path / f"{name}_rec.csv"),
                     "--seed", "4" if name == "total" else "5"]) == 0
    capsys.readouterr()
    assert main(["fit", str(tmp_path / "total_rec.csv"), "--calibration", str(tmp_path / "empty_rec.csv"),
                 "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["calibration"] == str(tmp_path / "empty_rec.csv")
    K_hand = np.array(hand["K"]) - np.array(robot["K"])
    assert np.all(np.abs(np.array(out["K"]) - K_hand) < 4 * np.array(out["K_se"]))
