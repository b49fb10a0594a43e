import json

import numpy as np
import pandas as pd
import pytest

from protocols import Recording, RecordingError, label_epochs, parse_columns, ramp_and_hold, read_csv, read_recording, write_csv
from synthetic import LinearSubject


@pytest.fixture
def recording():
    sched = ramp_and_hold(directions=4, repetitions=2, seed=5)
    return LinearSubject(K=[[300, 10], [10, 200]], name="S01").simulate(sched, seed=5)


def test_round_trip(tmp_path, recording):
    path = write_csv(recording, tmp_path / "trial.csv")
    assert (tmp_path / "trial.json").exists()
    back = read_recording(path)
    for name in ("t", "position", "force", "commanded"):
        np.testing.assert_allclose(getattr(back, name), getattr(recording, name), rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(back.epoch, recording.epoch)
    np.testing.assert_array_equal(back.phase, recording.phase)
    assert back.metadata["subject"] == "S01"
    assert back.metadata["truth"]["K"] == [[300.0, 10.0], [10.0, 200.0]]
    assert back.metadata["source"] == str(path)
    assert len(back.epochs) == len(recording.epochs)


def test_no_overwrite_without_force(tmp_path, recording):
    path = write_csv(recording, tmp_path / "trial.csv")
    before = path.read_bytes()
    with pytest.raises(FileExistsError, match="--force"):
        write_csv(recording, path)
    assert path.read_bytes() == before
    write_csv(recording, path, force=True)
    assert not list(tmp_path.glob(".*tmp"))


def test_column_mapping_and_force_sign(tmp_path, recording):
    path = write_csv(recording, tmp_path / "trial.csv")
    frame = pd.read_csv(path).rename(columns={"t": "time_s", "x": "HandX", "fx": "Fx"})
    frame["Fx"] *= -1
    frame["fy"] *= -1
    frame.to_csv(tmp_path / "lab.csv", index=False)
    mapping = parse_columns("t=time_s, x=HandX,fx=Fx")
    back = read_csv(tmp_path / "lab.csv", columns=mapping, force_sign=-1)
    np.testing.assert_allclose(back.force, recording.force, rtol=1e-9, atol=1e-12)
    assert back.metadata["force_sign"] == -1.0


def _write(tmp_path, frame, name="bad.csv"):
    frame.to_csv(tmp_path / name, index=False)
    return tmp_path / name


def test_missing_column(tmp_path):
    path = _write(tmp_path, pd.DataFrame({"t": [0, 1], "x": [0, 0], "y": [0, 0], "fx": [0, 0]}))
    with pytest.raises(RecordingError, match="missing required column.*fy"):
        read_csv(path)


def test_non_monotonic_time_names_the_sample(tmp_path):
    frame = pd.DataFrame({"t": [0.0, 0.001, 0.002, 0.0015], "x": 0.0, "y": 0.0, "fx": 0.0, "fy": 0.0})
    with pytest.raises(RecordingError, match=r"strictly increasing.*t\[3\]"):
        read_csv(_write(tmp_path, frame))


def test_nan_names_the_sample(tmp_path):
    frame = pd.DataFrame({"t": [0.0, 0.001, 0.002], "x": [0.0, np.nan, 0.0], "y": 0.0, "fx": 0.0, "fy": 0.0})
    with pytest.raises(RecordingError, match="non-finite value at sample 1"):
        read_csv(_write(tmp_path, frame))


def test_text_in_numeric_column(tmp_path):
    frame = pd.DataFrame({"t": [0.0, 0.001], "x": ["0.1", "abc"], "y": 0.0, "fx": 0.0, "fy": 0.0})
    with pytest.raises(RecordingError, match="'x' is not numeric: row 1"):
        read_csv(_write(tmp_path, frame))


def test_bad_phase_label(tmp_path):
    frame = pd.DataFrame({"t": [0.0, 0.001], "x": 0.0, "y": 0.0, "fx": 0.0, "fy": 0.0, "phase": ["rest", "push"]})
    with pytest.raises(RecordingError, match="'phase' at sample 1.*'push'"):
        read_csv(_write(tmp_path, frame))


def test_wrong_suffix_and_missing_file(tmp_path):
    (tmp_path / "x.txt").write_text("t,x\n")
    with pytest.raises(RecordingError, match="unsupported recording format '.txt'"):
        read_recording(tmp_path / "x.txt")
    # a missing file is missing, whatever its suffix (it was 'unsupported recording format' for a .txt or none)
    for name in ("nope.csv", "nope.txt", "nope_dir"):
        with pytest.raises(RecordingError, match=f"{name}: no such file"):
            read_recording(tmp_path / name)


def test_bad_sidecar(tmp_path, recording):
    path = write_csv(recording, tmp_path / "trial.csv")
    (tmp_path / "trial.json").write_text("{not json")
    with pytest.raises(RecordingError, match="trial.json: sidecar metadata is not valid JSON"):
        read_csv(path)


def test_epochs_from_phase_alone():
    phase = ["baseline", "ramp", "hold", "return", "rest", "ramp", "ramp", "hold", "return", "ramp", "hold"]
    np.testing.assert_array_equal(label_epochs(phase), [-1, 0, 0, 0, -1, 1, 1, 1, 1, 2, 2])
    with pytest.raises(RecordingError, match="begin with 'ramp'"):
        label_epochs(["rest", "hold", "return"])


def test_recording_validation():
    with pytest.raises(RecordingError, match="shape"):
        Recording(t=[0, 1, 2], position=np.zeros((2, 2)), force=np.zeros((3, 2)))
    with pytest.raises(RecordingError, match="at least 2 samples"):
        Recording(t=[0], position=np.zeros((1, 2)), force=np.zeros((1, 2)))
    rec = Recording(t=[0, 1], position=np.zeros((2, 2)), force=np.zeros((2, 2)), metadata={"source": "r.csv"})
    with pytest.raises(RecordingError, match="r.csv: no 'phase' labels"):
        rec.epochs
    json.dumps(rec.metadata)


@pytest.mark.parametrize("column, value, match", [
    ("fx", 1e300, r"'force' is implausible at sample 2: \|force\| = 1e\+300 N, expected at most 10000 N"),
    ("x", 350.0, r"'position' is implausible at sample 2: \|position\| = 350 m, .*not in m\?"),  # mm read as m
])
def test_implausible_values_name_the_file_and_sample(tmp_path, recording, column, value, match):
    """One fx = 1e300 used to fit curl = 2.9e163 +/- nan with exit 0 (or a LinAlgError)."""
    path = write_csv(recording, tmp_path / "trial.csv")
    frame = pd.read_csv(path)
    frame.loc[2, column] = value
    frame.to_csv(path, index=False)
    with pytest.raises(RecordingError, match=f"trial.csv: {match}"):
        read_recording(path)


def test_time_step_below_a_microsecond_is_refused(tmp_path):
    frame = pd.DataFrame({"t": [0.0, 1e-300, 2e-300], "x": 0.0, "y": 0.0, "fx": 0.0, "fy": 0.0})
    with pytest.raises(RecordingError, match=r"implausible time step at sample 1: 1e-300 s, expected at least 1e-06 s"):
        read_csv(_write(tmp_path, frame))


def test_a_recording_cut_during_a_ramp_drops_its_last_epoch_and_fits_the_rest(tmp_path, recording):
    """It used to be refused whole: "epoch 7 has no 'hold' samples"."""
    import warnings

    from ident import fit_static
    from protocols import DataWarning

    path = write_csv(recording, tmp_path / "trial.csv")
    frame = pd.read_csv(path)
    last = recording.epochs[-1]
    cut = frame[frame["t"] < last.onset + 0.05]  # inside the last epoch's ramp
    cut.to_csv(path, index=False)
    with pytest.warns(DataWarning, match=r"trial.csv: the recording ends during the ramp of epoch 7 .*dropped"):
        back = read_recording(path)
    assert len(back.epochs) == len(recording.epochs) - 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert fit_static(back).n_epochs == len(recording.epochs) - 1
    # cut during the return: the hold is whole, the epoch stays
    frame[frame["t"] < last.end - 0.02].to_csv(path, index=False)
    assert len(read_recording(path).epochs) == len(recording.epochs)


def test_messages_carry_no_numpy_reprs(tmp_path, recording):
    path = write_csv(recording, tmp_path / "trial.csv")
    frame = pd.read_csv(path)
    frame.loc[5, "phase"] = "HOLD!"
    frame.to_csv(path, index=False)
    with pytest.raises(RecordingError) as info:
        read_recording(path)
    assert "'HOLD!'" in str(info.value) and "np." not in str(info.value)


@pytest.mark.parametrize("field, value, match", [
    ("posture", {"x": 0.0, "y": 0.4, "q_deg": [1e308, "NaN"]}, r"'posture.q_deg' must be a list of finite joint angles"),
    ("posture", {"q_deg": [45, "ninety"]}, r"'posture.q_deg' must be .*got \[45, 'ninety'\]"),
    ("truth", {"K": [[1, 2, 3], [4, 5, 6]]}, r"'truth.K' must be a finite 1x1, 2x2 or 3x3 matrix"),
    ("force_sign", "minus", r"'force_sign' must be 1 or -1, but got 'minus'"),
    ("link_lengths_m", [0.3, -0.33], r"'link_lengths_m' must be a list of link lengths"),
    ("sampling_rate_hz", 0, r"'sampling_rate_hz' must be a positive number"),
    ("subject", 17, r"'subject' must be a string, but got 17"),
])
def test_sidecar_fields_are_validated(tmp_path, recording, field, value, match):
    """Wrong-type sidecar fields used to be ignored (13 kinds), or to fail later as an internal error."""
    path = write_csv(recording, tmp_path / "trial.csv")
    side = path.with_suffix(".json")
    meta = json.loads(side.read_text())
    meta[field] = value
    side.write_text(json.dumps(meta))
    with pytest.raises(RecordingError, match=f"trial.json: metadata field {match}"):
        read_recording(path)


def test_a_deeply_nested_sidecar_is_one_line(tmp_path, recording):
    """100,000 levels of nesting were a RecursionError (exit 1)."""
    path = write_csv(recording, tmp_path / "trial.csv")
    path.with_suffix(".json").write_text('{"a": ' + "[" * 100_000 + "]" * 100_000 + "}")
    with pytest.raises(RecordingError, match="nested too deeply"):
        read_recording(path)
    path.with_suffix(".json").write_text('{"a": ' + "[" * 40 + "]" * 40 + "}")
    with pytest.raises(RecordingError, match="nested more than 32 levels"):
        read_recording(path)


def test_temp_files_of_killed_writers_are_removed_by_the_next_write(tmp_path):
    """A killed `synth -o x.mcap` left its 23-39 MB temporary file behind for good."""
    import os
    import subprocess
    import sys

    from protocols import write_text

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".x.mcap.{dead.pid}.abcd1234.tmp"
    live = tmp_path / f".x.mcap.{os.getpid()}.efgh5678.tmp"  # a writer still running: left alone
    other = tmp_path / f".y.mcap.{dead.pid}.ijkl.tmp"  # another file's: not this write's business
    for p in (stale, live, other):
        p.write_bytes(b"partial")
    write_text(tmp_path / "x.mcap", "done")
    assert not stale.exists() and live.exists() and other.exists()
    assert (tmp_path / "x.mcap").read_text() == "done"
    assert [p.name for p in tmp_path.glob(".x.mcap.*.tmp")] == [live.name]


def test_csv_in_mm_recovers_K_with_units(tmp_path, recording):
    """A CSV written in mm (the sidecar says nothing of units): --units position=mm gives the K of the SI file."""
    from ident import fit_static
    from protocols import DataWarning

    si = fit_static(read_recording(write_csv(recording, tmp_path / "si.csv"))).K
    frame = pd.DataFrame({"t": recording.t, "x": 1e3 * recording.position[:, 0], "y": 1e3 * recording.position[:, 1],
                          "fx": recording.force[:, 0], "fy": recording.force[:, 1], "phase": recording.phase})
    frame.to_csv(tmp_path / "mm.csv", index=False, float_format="%.12g")
    with pytest.raises(RecordingError, match=r"'position' is implausible .*--units position=mm"):
        read_recording(tmp_path / "mm.csv")  # 450 "m" from the shoulder
    rec = read_recording(tmp_path / "mm.csv", units="position=mm,force=N")
    assert rec.metadata["units"]["position"] == "m" and rec.metadata["units_in_file"]["position"] == "mm"
    np.testing.assert_allclose(fit_static(rec).K, si, rtol=0, atol=1e-6)  # the two files round to 10 and 12 digits
    # relative to the posture and in mm, every sample is within the 10 m bound, but the +/-8 mm steps span 16 "m"
    frame["x"] -= frame["x"].iloc[0]
    frame["y"] -= frame["y"].iloc[0]
    frame.to_csv(tmp_path / "rel.csv", index=False)
    with pytest.warns(DataWarning, match=r"spans 16\.\d+ m, which looks like mm read as m; if so, pass --units position=mm"):
        read_recording(tmp_path / "rel.csv")


def test_declared_units_and_disagreement(tmp_path, recording):
    from protocols import DataWarning

    path = write_csv(recording, tmp_path / "r.csv")
    side = json.loads((tmp_path / "r.json").read_text())
    side["units"]["force"] = "kN"  # the sidecar declares kN: declared units win over the SI default
    (tmp_path / "r.json").write_text(json.dumps(side))
    np.testing.assert_allclose(read_recording(path).force, 1e3 * recording.force, rtol=1e-9)
    with pytest.warns(DataWarning, match="declares force in kN, but --units says N; using N"):
        np.testing.assert_allclose(read_recording(path, units="force=N").force, recording.force, rtol=1e-9)
    with pytest.raises(RecordingError, match="unknown position unit 'furlong'"):
        read_recording(path, units="position=furlong")
