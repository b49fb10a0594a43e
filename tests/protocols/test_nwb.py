"""NWB files (issue 29, item 4): a recording written with `write_recording(rec, "x.nwb")` reads back the same
recording to the last bit, for a joint, the plane and space, with and without command, joint angles and
epochs; the file is an NWB file that pynwb opens, with SI units declared and the epochs as its trials; a
damaged or another tool's NWB file is one clear RecordingError."""

import datetime
import json

import numpy as np
import pytest

from protocols import RecordingError, Recording, ramp_and_hold, read_recording, to_jsonable, write_recording
from synthetic import LinearSubject

ARRAYS = ("t", "position", "force", "commanded", "joint_angles", "epoch", "phase")
#: (dof, K, directions, amplitude, coordinates): a joint's (rad, N m), the plane's and space's (m, N).
CASES = {1: ([[40.0]], 2, 0.03, "joint"), 2: ([[300.0, 10.0], [-20.0, 200.0]], 4, 0.008, "endpoint"),
         3: (np.diag([300.0, 200.0, 150.0]), "axes", 0.008, "endpoint")}


def _recording(dof: int, *, full: bool) -> Recording:
    K, directions, amplitude, coordinates = CASES[dof]
    rec = LinearSubject(K=K, name=f"S<{dof}>").simulate(
        ramp_and_hold(directions, amplitude, repetitions=1, rest=0.2, hold=0.3, seed=dof, dof=dof), seed=10 + dof)
    meta = {**rec.metadata, "coordinates": coordinates, "condition": "baseline", "nan_is_null": float("nan")}
    if coordinates == "joint":
        meta["units"] = {"t": "s", "position": "rad", "force": "N*m"}
    if not full:
        return Recording(t=rec.t, position=rec.position, force=rec.force, metadata=meta)
    q = np.column_stack([0.7 + 0.01 * np.sin(rec.t), 1.5 + 0.01 * np.cos(rec.t)])
    return Recording(t=rec.t + 0.125, position=rec.position, force=rec.force, commanded=rec.commanded,
                     joint_angles=q, epoch=rec.epoch, phase=rec.phase, metadata=meta)


def _expected_metadata(rec: Recording, path) -> dict:
    """The metadata read back: the recording's as JSON (NaN becomes null), its source the .nwb file."""
    meta = json.loads(json.dumps(to_jsonable({k: v for k, v in rec.metadata.items() if k != "source"})))
    return {**meta, "source": str(path)}


@pytest.mark.parametrize("full", [True, False], ids=["command-joints-epochs", "bare"])
@pytest.mark.parametrize("dof", [1, 2, 3])
def test_round_trip_to_the_last_bit(tmp_path, dof, full):
    rec = _recording(dof, full=full)
    path = write_recording(rec, tmp_path / "r.nwb")
    back = read_recording(path)
    for name in ARRAYS:
        a, b = getattr(rec, name), getattr(back, name)
        assert (a is None) == (b is None), name
        if a is not None:
            assert a.dtype.kind == b.dtype.kind and np.array_equal(a, b), name
    assert back.metadata == _expected_metadata(rec, path)
    assert back.metadata["nan_is_null"] is None
    if full:
        assert back.epochs == rec.epochs
    # and again: the recording read back writes and reads back the same once more
    again = read_recording(write_recording(back, tmp_path / "again.nwb"))
    for name in ARRAYS:
        if getattr(back, name) is not None:
            assert np.array_equal(getattr(again, name), getattr(back, name)), name


@pytest.mark.parametrize("dof", [1, 2, 3])
def test_pynwb_opens_it_with_si_units_and_the_epochs_as_trials(tmp_path, dof):
    from pynwb import NWBHDF5IO

    rec = _recording(dof, full=True)
    path = write_recording(rec, tmp_path / "r.nwb")
    pos_unit, force_unit = ("rad", "N*m") if dof == 1 else ("m", "N")
    with NWBHDF5IO(str(path), "r") as io:
        nwb = io.read()
        acq = nwb.acquisition
        assert {n: acq[n].unit for n in acq} == {"position": pos_unit, "force": force_unit,
                                                  "commanded_position": pos_unit, "joint_angles": "rad"}
        assert all(acq[n].conversion == 1.0 for n in acq)
        assert np.array_equal(acq["position"].timestamps[:], rec.t)
        assert np.array_equal(acq["force"].data[:], rec.force)
        assert acq["position"].data.shape == (rec.n_samples, dof)
        assert nwb.subject.subject_id == f"S<{dof}>"
        assert nwb.session_start_time == datetime.datetime(2023, 11, 14, 22, 13, 20, tzinfo=datetime.timezone.utc)
        trials = nwb.trials.to_dataframe()
        assert len(trials) == len(rec.epochs) > 0
        for (_, row), e in zip(trials.iterrows(), rec.epochs):
            assert (row.start_time, row.stop_time, row.hold_start, row.hold_end) == (e.onset, e.end, e.hold_start,
                                                                                     e.hold_end)
            assert row.amplitude == e.amplitude and row.direction_deg == e.direction_deg
            assert np.array_equal(row.direction, e.direction)
        assert "stiffness" not in nwb.processing


def test_session_metadata_is_taken_from_the_recording_and_the_defaults_are_deterministic(tmp_path):
    from pynwb import NWBHDF5IO

    rec = _recording(2, full=False)
    told = Recording(t=rec.t, position=rec.position, force=rec.force,
                     metadata={**rec.metadata, "session_description": "arm posture 3", "identifier": "lab-0042",
                               "session_start_time": "2024-03-05T09:30:00+01:00"})
    ids = []
    for name, r in (("a", rec), ("b", rec), ("told", told)):
        with NWBHDF5IO(str(write_recording(r, tmp_path / f"{name}.nwb")), "r") as io:
            nwb = io.read()
            ids.append((nwb.identifier, nwb.session_description, nwb.session_start_time.isoformat()))
    assert ids[0] == ids[1] and ids[0][0] != ids[2][0]
    assert ids[2] == ("lab-0042", "arm posture 3", "2024-03-05T09:30:00+01:00")
    assert read_recording(tmp_path / "told.nwb").metadata["identifier"] == "lab-0042"


def test_a_time_range_reads_those_samples(tmp_path):
    rec = _recording(2, full=True)
    path = write_recording(rec, tmp_path / "r.nwb")
    part = read_recording(path, start=1.0, end=2.5)
    keep = (rec.t >= 1.0) & (rec.t <= 2.5)
    assert np.array_equal(part.t, rec.t[keep]) and np.array_equal(part.force, rec.force[keep])


def test_damaged_and_foreign_files_are_one_line(tmp_path):
    from pynwb import NWBHDF5IO, NWBFile, TimeSeries

    good = write_recording(_recording(2, full=True), tmp_path / "good.nwb")
    data = good.read_bytes()
    (tmp_path / "cut.nwb").write_bytes(data[: len(data) // 2])
    (tmp_path / "text.nwb").write_text("t,x,fx\n0,0,0\n")
    nwb = NWBFile(session_description="an LFP session", identifier="other",
                  session_start_time=datetime.datetime(2024, 1, 1, tzinfo=datetime.timezone.utc))
    nwb.add_acquisition(TimeSeries(name="lfp", data=np.zeros(10), unit="V", rate=100.0))
    with NWBHDF5IO(str(tmp_path / "other.nwb"), "w") as io:
        io.write(nwb)
    for name, match in [("cut.nwb", "cut.nwb: damaged or not a valid NWB file"),
                        ("text.nwb", "text.nwb: damaged or not a valid NWB file .not an HDF5 file"),
                        ("other.nwb", "other.nwb: an NWB file that springlike did not write"),
                        ("none.nwb", "none.nwb: no such file")]:
        with pytest.raises(RecordingError, match=match) as info:
            read_recording(tmp_path / name)
        assert "\n" not in str(info.value)
    # info describes the foreign file but offers no fit command that would fail
    from protocols.formats.describe import describe
    from reports.info_cli import render

    other = describe(tmp_path / "other.nwb")
    assert other.fit_command is None and other.to_dict()["fittable"] is False
    assert "fit with" not in render(other) and "springlike cannot fit it" in render(other)
    assert describe(good).fit_command == f"springlike fit {good}"


def test_metadata_that_is_not_json_is_refused_before_writing(tmp_path):
    rec = _recording(1, full=False)
    odd = Recording(t=rec.t, position=rec.position, force=rec.force, metadata={"when": datetime.date(2024, 1, 1)})
    with pytest.raises(RecordingError, match="metadata cannot be written as JSON"):
        write_recording(odd, tmp_path / "odd.nwb")
    assert list(tmp_path.iterdir()) == []


def test_info_describes_it_without_fitting(tmp_path):
    from protocols.formats.describe import describe

    path = write_recording(_recording(2, full=True), tmp_path / "r.nwb")
    info = describe(path)
    assert info.format.startswith("NWB") and info.library == "pynwb"
    names = {c["name"]: c["unit"] for c in info.channels}
    assert names["acquisition/position"] == "m" and names["acquisition/force"] == "N"
    assert info.perturbation["epochs"] == 4 and info.fit_command == f"springlike fit {path}"
