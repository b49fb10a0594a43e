"""The conformance test every reader passes: write, read, compare, write again, read again."""

import numpy as np
import pytest

from protocols import Recording, ramp_and_hold, read_recording, write_recording
from synthetic import LinearSubject

# the module's fixtures are computed once, on one worker, for all its tests (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("readers")

FORMATS = [("csv", {}), ("parquet", {}), ("mcap", {"profile": "ros2"}), ("mcap", {"profile": "json"}),
           ("mcap", {"profile": "ros2", "compression": "lz4"}), ("mcap", {"profile": "ros2", "compression": "none"}),
           ("nwb", {})]


@pytest.fixture(scope="module")
def recording():
    rec = LinearSubject(K=[[300, 10], [-20, 200]], name="S<01>").simulate(
        ramp_and_hold(directions=4, repetitions=2, seed=2), seed=7)
    q = np.column_stack([0.7 + 0.01 * np.sin(rec.t), 1.5 + 0.01 * np.cos(rec.t)])
    return Recording(t=rec.t, position=rec.position, force=rec.force, commanded=rec.commanded, joint_angles=q,
                     epoch=rec.epoch, phase=rec.phase, metadata=rec.metadata)


def _same(a: Recording, b: Recording) -> None:
    np.testing.assert_allclose(a.t, b.t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.position, b.position, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(a.force, b.force, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(a.joint_angles, b.joint_angles, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(a.phase, b.phase)
    np.testing.assert_array_equal(a.epoch, b.epoch)
    assert a.metadata["truth"] == b.metadata["truth"]
    assert a.metadata["subject"] == b.metadata["subject"]


@pytest.mark.parametrize("suffix,options", FORMATS, ids=[f"{s}-{'-'.join(o.values())}" for s, o in FORMATS])
def test_reader_conformance(tmp_path, recording, suffix, options):
    first = write_recording(recording, tmp_path / f"one.{suffix}", **options)
    back = read_recording(first)
    _same(recording, back)
    assert back.metadata["source"] == str(first)
    assert len(back.epochs) == len(recording.epochs)
    second = write_recording(back, tmp_path / f"two.{suffix}", **options)
    _same(back, read_recording(second))


@pytest.mark.parametrize("suffix", ["csv", "parquet", "mcap"])
def test_time_range(tmp_path, recording, suffix):
    path = write_recording(recording, tmp_path / f"r.{suffix}")
    from protocols import DataWarning

    with pytest.warns(DataWarning, match="ends during the hold of .*dropped that epoch"):  # 4.5 s is inside a hold
        part = read_recording(path, start=2.0, end=4.5)
    keep = (recording.t >= 2.0 - 1e-9) & (recording.t <= 4.5 + 1e-9)
    np.testing.assert_allclose(part.t, recording.t[keep], atol=1e-9)
    np.testing.assert_allclose(part.force, recording.force[keep], rtol=1e-9)


def test_option_that_does_not_apply(tmp_path, recording):
    from protocols import RecordingError

    path = write_recording(recording, tmp_path / "r.csv")
    with pytest.raises(RecordingError, match="force_topic do not apply to .csv"):
        read_recording(path, force_topic="/f")


#: Lab formats carry no phase labels (epochs are detected on reading) and C3D stores float32.
LAB_FORMATS = [("c3d", 1e-6), ("mat", 1e-12)]


@pytest.mark.parametrize("suffix,rtol", LAB_FORMATS, ids=[s for s, _ in LAB_FORMATS])
def test_lab_format_conformance(tmp_path, recording, suffix, rtol):
    """Write, read, compare to the format's precision; write the read recording again: it reads back the same."""
    first = write_recording(recording, tmp_path / f"one.{suffix}")
    back = read_recording(first)
    np.testing.assert_allclose(back.t, recording.t - recording.t[0], rtol=0, atol=1e-9)
    for name in ("position", "force", "commanded", "joint_angles"):
        np.testing.assert_allclose(getattr(back, name), getattr(recording, name), rtol=rtol, atol=rtol)
    assert back.metadata["truth"] == recording.metadata["truth"]
    assert back.metadata["source"] == str(first)
    assert len(back.epochs) == len(recording.epochs)  # detected from the command: the same epochs
    second = read_recording(write_recording(back, tmp_path / f"two.{suffix}"))
    for name in ("t", "position", "force", "commanded", "joint_angles", "phase", "epoch"):
        np.testing.assert_array_equal(getattr(second, name), getattr(back, name))


def test_paths_that_are_not_files_are_one_line(tmp_path):
    """A folder with a file's suffix, a symbolic-link loop and a FIFO each say what they are; before, the
    loop and the FIFO were 'no such file' and the folder a complaint about rosbag2 metadata."""
    import os

    from protocols import RecordingError

    (tmp_path / "rec.csv").mkdir()
    (tmp_path / "loop.mat").symlink_to(tmp_path / "loop.mat")
    os.mkfifo(tmp_path / "pipe.c3d")
    for name, match in [("rec.csv", "is a folder, expected a .csv file"), ("loop.mat", "a symbolic link loop"),
                        ("pipe.c3d", "a FIFO, not a recording file"), ("none.csv", "no such file")]:
        with pytest.raises(RecordingError, match=match):
            read_recording(tmp_path / name)


def test_a_spike_or_a_gap_in_a_valid_file_is_named_in_a_warning(tmp_path):
    """Issue 14, item 1: a flipped digit (one force sample 40 N off) and a lost stretch of messages are
    valid files that fit silently to a K many SEs off; the fuzzing found both. Each is now a DataWarning."""
    from protocols import DataWarning, write_csv

    rec = LinearSubject(K=[[300, 10], [10, 200]]).simulate(ramp_and_hold(directions=4, repetitions=2, seed=1), seed=3)
    force = rec.force.copy()
    i = int(np.flatnonzero(rec.phase == "hold")[100])
    force[i, 1] += 40.0
    spiky = Recording(t=rec.t, position=rec.position, force=force, phase=rec.phase, metadata=rec.metadata)
    with pytest.warns(DataWarning, match=rf"force y has 1 isolated spike\(s\), the largest 4\d(\.\d)? N at t = {rec.t[i]:.3f} s"):
        read_recording(write_csv(spiky, tmp_path / "spike.csv"))
    keep = np.ones(rec.n_samples, bool)
    rest = np.flatnonzero(rec.phase == "rest")
    run = rest[: np.flatnonzero(np.diff(rest) > 1)[0] + 1]  # the first rest between epochs
    keep[run[len(run) // 5 : 4 * len(run) // 5]] = False  # a stretch of it lost
    lost = rec.t[run[4 * len(run) // 5]] - rec.t[run[len(run) // 5 - 1]]
    holey = Recording(t=rec.t[keep], position=rec.position[keep], force=rec.force[keep], phase=rec.phase[keep],
                      metadata=rec.metadata)
    with pytest.warns(DataWarning, match=rf"the time base has 1 gap\(s\) longer than 5 samples, the longest {lost:.3g} s"):
        read_recording(write_csv(holey, tmp_path / "gap.csv"))
