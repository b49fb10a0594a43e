"""Property-based fuzzing of the command line (hypothesis): hostile option values and damaged files.

Every run must end with exit 0 or exit 2 and one line on stderr naming what is wrong, never exit 1 or a
traceback, and within 2 minutes; a damaged recording that still fits without a warning must give the intact K within its
standard errors. (The long version, with more examples, is tests/benchmarks/bench_fuzz.py.)
"""

import json
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from reports import main

# the module's fixtures are computed once, on one worker, for all its tests (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("fuzz")

NUMBERS = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**12, 10**12),
                    st.sampled_from(["0", "-0", "1e-300", "1e300", "nan", "inf", "-1", "abc", "", "1,5", "0x10"]))
RAMP_OPTIONS = ["--directions", "--start-deg", "--amplitude", "--ramp", "--hold", "--return-time", "--rest",
                "--baseline", "--repetitions", "--rate"]
DESIGN_OPTIONS = ["--directions", "--amplitude", "--repetitions", "--hold", "--force-noise", "--position-noise",
                  "--stiffness-cv", "--curl-ratio", "--power", "--alpha", "--force-bandwidth"]
# The suite's short run: 25 derandomised examples per property. tests/benchmarks/bench_fuzz.py sets
# SPRINGLIKE_FUZZ_EXAMPLES (and SPRINGLIKE_FUZZ_RANDOM=1 for fresh random examples) for the long one.
FUZZ = settings(max_examples=int(os.environ.get("SPRINGLIKE_FUZZ_EXAMPLES", "25")), deadline=120_000,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
                derandomize=not os.environ.get("SPRINGLIKE_FUZZ_RANDOM"), database=None)


class _Intact(tuple):
    """A fixture's files and fit; a short repr, so that hypothesis's report of a failure stays readable."""

    def __repr__(self) -> str:
        return "<intact recording>"


def _check(capsys, code):
    err = capsys.readouterr().err
    assert code in (0, 2), (code, err)
    assert "Traceback" not in err and "internal error" not in err, err
    if code == 2:  # one line, and no warning before it (warnings are dropped when a command fails)
        lines = [line for line in err.splitlines() if line.strip()]
        assert len(lines) == 1 and lines[0].startswith("springlike: error: "), err
    return err


@FUZZ
@given(opts=st.dictionaries(st.sampled_from(RAMP_OPTIONS), NUMBERS, max_size=4))
def test_protocol_options(tmp_path_factory, capsys, opts):
    out = tmp_path_factory.mktemp("p") / "s.csv"
    argv = ["protocol", "ramp-hold", "-o", str(out)] + [x for k, v in opts.items() for x in (k, str(v))]
    code = main(argv)
    _check(capsys, code)
    if code == 0:  # what was written is a finite schedule a robot can replay
        sidecar = json.loads(out.with_suffix(".json").read_text())
        assert sidecar  # valid JSON (NaN tokens would have failed to parse as strict JSON below)
        json.loads(out.with_suffix(".json").read_text(), parse_constant=lambda c: pytest.fail(f"{c} in sidecar"))
        import pandas as pd

        frame = pd.read_csv(out)
        assert np.all(np.isfinite(frame[["x_cmd", "y_cmd"]].to_numpy())) and frame[["x_cmd", "y_cmd"]].abs().max().max() <= 0.1


@FUZZ
@given(opts=st.dictionaries(st.sampled_from(DESIGN_OPTIONS), NUMBERS, max_size=3))
def test_design_options(capsys, opts):
    argv = ["design"] + [x for k, v in opts.items() for x in (k, str(v))]
    _check(capsys, main(argv))


def _synth_and_fit(folder, name):
    """An intact synthetic recording `folder/name` and its fit's JSON."""
    rec = folder / name
    assert main(["synth", "-o", str(rec), "--seed", "3"]) == 0
    out = folder / "fit.json"
    assert main(["fit", str(rec), "--json", str(out)]) == 0
    return rec, json.loads(out.read_text())


@pytest.fixture(scope="module")
def intact(tmp_path_factory):
    folder = tmp_path_factory.mktemp("intact")
    rec, fit = _synth_and_fit(folder, "rec.csv")
    return _Intact((rec.read_bytes(), (folder / "rec.json").read_bytes(), fit))


@FUZZ
@given(kind=st.sampled_from(["flip", "truncate", "drop_line", "sidecar"]), where=st.floats(0.0, 1.0),
       bit=st.integers(0, 7))
def test_damaged_csv(tmp_path_factory, capsys, intact, kind, where, bit):
    data, sidecar, good = intact
    folder = tmp_path_factory.mktemp("d")
    data, sidecar = bytearray(data), bytearray(sidecar)
    if kind == "flip":
        data[int(where * (len(data) - 1))] ^= 1 << bit
    elif kind == "truncate":
        data = data[: int(where * len(data))]
    elif kind == "drop_line":
        lines = bytes(data).split(b"\n")
        del lines[min(int(where * len(lines)), len(lines) - 1)]
        data = bytearray(b"\n".join(lines))
    else:
        sidecar[int(where * (len(sidecar) - 1))] ^= 1 << bit
    (folder / "rec.csv").write_bytes(bytes(data))
    (folder / "rec.json").write_bytes(bytes(sidecar))
    _fit_damaged(capsys, folder / "rec.csv", good, kind)


def _fit_damaged(capsys, path, good, kind):
    """Exit 0 or 2; an exit 0 without a warning must give the intact K within 4 standard errors: the
    intact fit's, or the damaged one's when larger (a file cut at an epoch's end is an honest fit of
    fewer epochs)."""
    out = path.with_name("fit.json")
    code = main(["fit", str(path), "--json", str(out)])
    err = _check(capsys, code)
    if code == 2:
        assert path.name in err, err  # every error line names the file (ten MCAP messages did not)
    if code == 0 and "warning" not in err:
        fit = json.loads(out.read_text())
        K, K0 = np.array(fit["K"]), np.array(good["K"])
        se = np.maximum(np.array(good["K_se"]), np.array(fit["K_se"]))
        assert np.all(np.abs(K - K0) <= 4 * se + 1e-9), (kind, K - K0, se)


@pytest.fixture(scope="module")
def intact_mcap(tmp_path_factory):
    rec, fit = _synth_and_fit(tmp_path_factory.mktemp("intact_mcap"), "rec.mcap")
    return _Intact((rec.read_bytes(), fit))


def _records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, start, end) of the top-level records of an MCAP file."""
    import struct

    pos, out = 8, []
    while pos + 9 <= len(data) - 8:
        op, length = struct.unpack_from("<BQ", data, pos)
        out.append((op, pos, pos + 9 + length))
        pos += 9 + length
    return out


@FUZZ
@given(kind=st.sampled_from(["flip", "truncate", "drop_record", "duplicate_record", "swap_records", "zero_run"]),
       where=st.floats(0.0, 1.0), other=st.floats(0.0, 1.0), bit=st.integers(0, 7))
def test_damaged_mcap(tmp_path_factory, capsys, intact_mcap, kind, where, other, bit):
    """Issue 14, item 11: byte flips, truncations and structural damage (a record dropped, repeated, two
    records swapped, a run of zeros) anywhere in an MCAP file: header, chunks, indexes, summary, footer."""
    data, good = intact_mcap
    data = bytearray(data)
    records = _records(bytes(data))
    i, j = int(where * (len(records) - 1)), int(other * (len(records) - 1))
    if kind == "flip":
        data[int(where * (len(data) - 1))] ^= 1 << bit
    elif kind == "truncate":
        data = data[: int(where * len(data))]
    elif kind == "drop_record":
        _, a, b = records[i]
        del data[a:b]
    elif kind == "duplicate_record":
        _, a, b = records[i]
        data[b:b] = data[a:b]
    elif kind == "swap_records":
        (_, a, b), (_, c, d) = sorted([records[i], records[j]], key=lambda r: r[1])
        if b <= c:
            data = data[:a] + data[c:d] + data[b:c] + data[a:b] + data[d:]
    else:
        start = int(where * (len(data) - 1))
        data[start : start + 64] = bytes(len(data[start : start + 64]))
    folder = tmp_path_factory.mktemp("m")
    (folder / "rec.mcap").write_bytes(bytes(data))
    _fit_damaged(capsys, folder / "rec.mcap", good, kind)


FIT_OPTIONS = {"static": ["--baseline-window", "--hold-fraction", "--min-ratio", "--alpha", "--start", "--end"],
               "dynamic": ["--cutoff", "--delay", "--start", "--end", "--handle-mass"],
               "frf": ["--segment", "--start", "--end", "--handle-mass"],
               "irf": ["--max-lag", "--start", "--end"]}


@FUZZ
@given(method=st.sampled_from(sorted(FIT_OPTIONS)), data=st.data())
def test_fit_options(tmp_path_factory, capsys, intact, method, data):
    """Hostile numbers for every numeric option of `fit`, on an intact recording."""
    folder = tmp_path_factory.mktemp("f")
    (folder / "rec.csv").write_bytes(intact[0])
    (folder / "rec.json").write_bytes(intact[1])
    opts = data.draw(st.dictionaries(st.sampled_from(FIT_OPTIONS[method]), NUMBERS, max_size=3))
    argv = ["fit", str(folder / "rec.csv"), "--method", method] + [x for k, v in opts.items() for x in (k, str(v))]
    _check(capsys, main(argv))


def _bag_files(folder, rec):
    """`rec` as a rosbag2 sqlite3 file and a ROS 1 bag, written by rosbags (tests/protocols/bag_helpers)."""
    import shutil

    from tests.protocols.bag_helpers import messages, write_rosbag1, write_rosbag2

    write_rosbag2(messages(rec), folder / "bag2")
    shutil.copy(next((folder / "bag2").glob("*.db3")), folder / "rec.db3")
    write_rosbag1(messages(rec, ros1=True), folder / "rec.bag")
    return {".db3": (folder / "rec.db3").read_bytes(), ".bag": (folder / "rec.bag").read_bytes()}


@pytest.fixture(scope="module")
def intact_formats(tmp_path_factory):
    """One intact recording in every other format a reader takes, with the intact fit of each."""
    from protocols import ramp_and_hold, write_recording
    from synthetic import LinearSubject

    folder = tmp_path_factory.mktemp("formats")
    rec = LinearSubject.from_arm(np.radians([45.0, 90.0])).simulate(ramp_and_hold(repetitions=2, seed=3), seed=3)
    files = {}
    for suffix in (".mat", ".c3d", ".parquet"):
        path = write_recording(rec, folder / f"rec{suffix}")
        files[suffix] = (path.read_bytes(), path.with_suffix(".json").read_bytes())
        path.with_suffix(".json").unlink()
    files.update({k: (v, None) for k, v in _bag_files(folder, rec).items()})
    fits = {}
    for suffix, (data, side) in files.items():
        sub = folder / suffix[1:]
        sub.mkdir()
        (sub / f"rec{suffix}").write_bytes(data)
        if side:
            (sub / "rec.json").write_bytes(side)
        assert main(["fit", str(sub / f"rec{suffix}"), "--json", str(sub / "fit.json")]) == 0
        fits[suffix] = json.loads((sub / "fit.json").read_text())
    return _Intact((files, fits))


@FUZZ
@given(suffix=st.sampled_from([".mat", ".c3d", ".parquet", ".db3", ".bag"]),
       kind=st.sampled_from(["flip", "flip", "truncate", "zero_run"]), where=st.floats(0.0, 1.0), bit=st.integers(0, 7))
def test_damaged_lab_files(tmp_path_factory, capsys, intact_formats, suffix, kind, where, bit):
    """Issue 24, item 4: byte flips, truncations and zeroed runs of a MATLAB (compressed), C3D, Parquet,
    sqlite3 bag and ROS 1 bag file. A compressed .mat gave 'internal error: Error -3 while decompressing
    data' (24 of 42 mutants) and a sqlite3 bag 'CorruptError: database disk image is malformed' (3 of 42):
    now exit 2 naming the file, or a fit that is the intact one within its errors unless it warns."""
    files, fits = intact_formats
    data, side = files[suffix]
    data = bytearray(data)
    if kind == "flip":
        data[int(where * (len(data) - 1))] ^= 1 << bit
    elif kind == "truncate":
        data = data[: int(where * len(data))]
    else:
        start = int(where * (len(data) - 1))
        data[start : start + 64] = bytes(len(data[start : start + 64]))
    folder = tmp_path_factory.mktemp("lab")
    path = folder / f"rec{suffix}"
    path.write_bytes(bytes(data))
    if side:
        (folder / "rec.json").write_bytes(side)
    out = folder / "fit.json"
    code = main(["fit", str(path), "--json", str(out)])
    err = _check(capsys, code)
    if code == 2:
        assert str(path) in err, err  # every error line names the file
    elif "warning" not in err:
        fit = json.loads(out.read_text())
        good = fits[suffix]
        K, K0 = np.array(fit["K"]), np.array(good["K"])
        se = np.maximum(np.array(good["K_se"]), np.array(fit["K_se"]))
        assert np.all(np.abs(K - K0) <= 4 * se + 1e-9), (suffix, kind, K - K0, se)
