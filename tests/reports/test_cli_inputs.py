"""Hostile and absurd command-line values: each is one line and exit 2, before anything is made or written."""

import pytest

from reports import main

from .test_cli import _one_line_error


@pytest.mark.parametrize("argv, match", [
    (["protocol", "ramp-hold", "--start-deg", "nan"], "--start-deg: expected a number in [-360, 360] deg, got 'nan'"),
    (["protocol", "ramp-hold", "--amplitude", "1e300"], "--amplitude: expected a number in (0, 0.1] m"),
    (["protocol", "ramp-hold", "--directions", "1e8"], "--directions: expected an integer in [1, 360]"),
    (["protocol", "ramp-hold", "--repetitions", "1e8"], "--repetitions: expected an integer in [1, 1000]"),
    (["protocol", "ramp-hold", "--rate", "1e9"], "--rate: expected a number in [1, 100000] Hz"),
    (["protocol", "ramp-hold", "--hold", "1e7"], "--hold: expected a number in (0, 600] s"),
    (["protocol", "stochastic", "--duration", "1e9"], "--duration: expected a number in (0, 36000] s"),
    (["protocol", "stochastic", "--taper", "1e6"], "--taper: expected a number in (0, 600] s"),
    (["protocol", "multisine", "--period", "1e7"], "--period: expected a number in (0, 3600] s"),
])
def test_protocol_options_are_bounded(tmp_path, capsys, argv, match):
    out = tmp_path / "s.csv"
    assert main(argv + ["-o", str(out)]) == 2
    _one_line_error(capsys, match)
    assert not out.exists()


@pytest.mark.parametrize("argv, match", [
    (["--curl-ratio", "0"], "--curl-ratio: expected a number in [0.001, 10]"),
    (["--curl-ratio", "-1"], "--curl-ratio: expected a number in [0.001, 10]"),
    (["--curl-ratio", "nan"], "--curl-ratio: expected a number in [0.001, 10]"),
    (["--force-noise", "0"], "--force-noise: expected a number in (0, 100] N"),
    (["--directions", "0"], "--directions: expected an integer in [2, 360]"),
    (["--repetitions", "0"], "--repetitions: expected an integer in [1, 1000]"),
    (["--optimal", "1e6"], "--optimal: expected an integer in [2, 200]"),
])
def test_design_refuses_values_it_used_to_hang_on_or_replace(capsys, argv, match):
    """--curl-ratio 0 and 1e-7 hung (over 10 minutes), --force-noise 0 was a ZeroDivisionError, and
    --directions 0 / --repetitions 0 quietly became 8 and 5."""
    assert main(["design"] + argv) == 2
    _one_line_error(capsys, match)


def test_design_of_a_zero_stiffness_is_a_clear_error(tmp_path, capsys):
    path = tmp_path / "k.json"
    path.write_text('{"K": [[0, 0], [0, 0]]}')
    assert main(["design", "--stiffness", str(path)]) == 2
    _one_line_error(capsys, "k.json: K's symmetric part is zero")


@pytest.mark.parametrize("argv, match", [
    (["--min-ratio", "-1"], "--min-ratio: expected a number in [0, 10]"),
    (["--min-ratio", "inf"], "--min-ratio: expected a number in [0, 10]"),
    (["--method", "dynamic", "--delay", "nan"], "--delay: expected a number in [-1, 1] s"),
    (["--handle-mass", "0.3"], "--handle-mass applies to the dynamic and frf methods"),
    (["--method", "frf", "--band", "5,1"], "--band: expected LO,HI in Hz"),
])
def test_fit_options_are_validated(tmp_path, capsys, argv, match):
    assert main(["fit", str(tmp_path / "missing.csv")] + argv) == 2
    _one_line_error(capsys, match)


@pytest.mark.parametrize("argv, match", [
    (["synth", "--n", "5"], "--n applies to 'synth population' only"),
    (["synth", "population", "--subject", "/nonexistent.json"], "--subject does not apply to it"),
    (["report", "a.csv", "--resume", "--force"], "not both"),
    (["report", "a.csv", "--scheduler", "notanaddress"], "--scheduler: expected a Dask scheduler address"),
])
def test_conflicting_or_ignored_options_are_refused(tmp_path, capsys, argv, match):
    out = tmp_path / "out"
    assert main(argv + (["-o", str(out)] if argv[0] == "synth" else ["--out", str(out)])) == 2
    _one_line_error(capsys, match)
    assert not out.exists()  # nothing left behind
