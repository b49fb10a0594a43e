"""Property-based fuzzing of the command line (hypothesis): hostile option values and damaged files.

Every run must end with exit 0 or exit 2 and one line on stderr naming what is wrong, never exit 1 or a
traceback; a damaged recording that still fits without a warning must give the intact K within its
standard errors. (The long version, with more examples, is tests/benchmarks/bench_fuzz.py.)
"""

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from reports import main

NUMBERS = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**12, 10**12),
                    st.sampled_from(["0", "-0", "1e-300", "1e300", "nan", "inf", "-1", "abc", "", "1,5", "0x10"]))
RAMP_OPTIONS = ["--directions", "--start-deg", "--amplitude", "--ramp", "--hold", "--return-time", "--rest",
                "--baseline", "--repetitions", "--rate"]
DESIGN_OPTIONS = ["--directions", "--amplitude", "--repetitions", "--hold", "--force-noise", "--position-noise",
                  "--stiffness-cv", "--curl-ratio", "--power", "--alpha", "--force-bandwidth"]
FUZZ = settings(max_examples=25, deadline=20_000, suppress_health_check=[HealthCheck.function_scoped_fixture],
                derandomize=True)


def _check(capsys, code):
    err = capsys.readouterr().err
    assert code in (0, 2), (code, err)
    assert "Traceback" not in err and "internal error" not in err, err
    if code == 2:
        lines = [line for line in err.splitlines() if line.strip() and "warning" not in line]
        assert len(lines) == 1, err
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


@pytest.fixture(scope="module")
def intact(tmp_path_factory):
    folder = tmp_path_factory.mktemp("intact")
    rec = folder / "rec.csv"
    assert main(["synth", "-o", str(rec), "--seed", "3"]) == 0
    out = folder / "fit.json"
    assert main(["fit", str(rec), "--json", str(out)]) == 0
    return rec.read_bytes(), (folder / "rec.json").read_bytes(), json.loads(out.read_text())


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
    out = folder / "fit.json"
    code = main(["fit", str(folder / "rec.csv"), "--json", str(out)])
    err = _check(capsys, code)
    if code == 0 and "warning" not in err:
        fit = json.loads(out.read_text())
        K, K0, se = (np.array(fit["K"]), np.array(good["K"]), np.array(good["K_se"]))
        assert np.all(np.abs(K - K0) <= 4 * se + 1e-9), (kind, K - K0, se)
