"""Hostile and absurd command-line values: each is one line and exit 2, before anything is made or written."""

import pytest

from reports import main

from .test_cli import _one_line_error


@pytest.mark.parametrize("argv, match", [
    (["protocol", "ramp-hold", "--start-deg", "nan"], "--start-deg: expected a number in [-360, 360] deg, got 'nan'"),
    (["protocol", "ramp-hold", "--amplitude", "1e300"], "--amplitude: expected a number in [1e-06, 0.5] m or rad"),
    (["protocol", "ramp-hold", "--amplitude", "0.3"], "--amplitude: expected at most 0.1 m for a hand's steps"),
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
    (["--force-noise", "0"], "--force-noise: expected a number in [1e-06, 100] N"),
    (["--force-noise", "1e-300"], "--force-noise: expected a number in [1e-06, 100] N"),  # was a ZeroDivisionError
    (["--alpha", "1e-320"], "--alpha: expected a number in [1e-12, 0.5]"),
    (["--max-seconds", "5"], "--max-seconds bounds the simulated fits of --cascade"),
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
    (["--alpha", "1e-320"], "--alpha: expected a number in [1e-12, 0.5]"),  # leaked "invalid value encountered in log"
    (["--alpha", "0.7"], "--alpha: expected a number in [1e-12, 0.5]"),
    (["--min-ratio", "inf"], "--min-ratio: expected a number in [0, 10]"),
    (["--method", "dynamic", "--delay", "nan"], "--delay: expected a number in [-1, 1] s"),
    (["--handle-mass", "0.3"], "--handle-mass applies to the dynamic, frf and irf methods"),
    (["--method", "frf", "--band", "5,1"], "--band: expected LO,HI in Hz"),
    (["--baseline-window", "1e-12"], "--baseline-window: expected a number in [0.001, 60] s"),
    (["--start", "nan"], "--start: expected a number in [0, 1e+07] s"),
    (["--start", "1e300"], "--start: expected a number in [0, 1e+07] s"),
    (["--method", "dynamic", "--cutoff", "1e-300"], "--cutoff: expected a number in [0.1, 500] Hz"),
    (["--method", "timevarying", "--process-noise", "1e300"], "--process-noise: expected a number in [0.0001, 3]"),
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


def test_an_empty_time_range_is_refused_before_reading(tmp_path, capsys):
    assert main(["fit", str(tmp_path / "missing.csv"), "--start", "5", "--end", "1"]) == 2
    _one_line_error(capsys, "the time range is empty: --start 5 s is not before --end 1 s")


@pytest.mark.parametrize("argv, match", [
    (["--n", "100000"], "samples written (--n x the protocol's samples): 4,850,000,000 is more than the limit"),
    (["--n", "1000", "--batch", "1000"], "lower --batch (at most 550 for this protocol)"),
])
def test_a_population_over_its_size_budget_is_refused_before_anything_is_made(tmp_path, capsys, argv, match):
    """Issue 14, item 2: 100,000 subjects of the standard protocol would be 4.85e9 samples (about 500 GB
    of CSV); 1000 simulated together would take about 750 GiB of memory."""
    out = tmp_path / "pop"
    assert main(["synth", "population", "-o", str(out)] + argv) == 2
    _one_line_error(capsys, match)
    assert not out.exists()


def test_the_output_must_fit_on_the_disk(tmp_path, monkeypatch, capsys):
    import shutil
    from collections import namedtuple

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(10**9, 10**9 - 10**6, 10**6))  # 1 MB free
    out = tmp_path / "pop"
    assert main(["synth", "population", "--n", "3", "-o", str(out)]) == 2
    _one_line_error(capsys, "the output would take about 0.0 GiB and the disk has 0.0 GiB free; lower --n")
    assert not out.exists()


def test_a_simulation_over_its_memory_budget_is_refused():
    from protocols import BudgetError
    from protocols.budget import MAX_SIMULATION_BYTES, check_simulation, simulation_bytes

    n = int(MAX_SIMULATION_BYTES / 320 / 4)  # the largest single-subject simulation
    check_simulation(n, 1, "")
    with pytest.raises(BudgetError, match="more than the limit of 8 GiB; shorten it"):
        check_simulation(n + 1000, 1, "shorten it")
    assert simulation_bytes(48_500, 50) == pytest.approx(320 * 48_500 * 53)


def test_a_failing_command_says_one_line_even_after_a_warning(tmp_path, capsys):
    """Issue 14, item 10: the warning (the last epoch was cut) is dropped when the command then fails;
    when it succeeds, the warning is printed."""
    import pandas as pd

    from protocols import ramp_and_hold, write_csv
    from synthetic import LinearSubject

    rec = LinearSubject(K=[[300, 0], [0, 200]]).simulate(ramp_and_hold(directions=4, repetitions=1, seed=0), seed=0)
    path = write_csv(rec, tmp_path / "r.csv")
    frame = pd.read_csv(path)
    last = rec.epochs[-1]
    frame[frame["t"] < 0.5 * (last.hold_start + last.hold_end)].to_csv(path, index=False)  # cut in the last hold
    assert main(["fit", str(path), "--baseline-window", "59"]) == 2
    _one_line_error(capsys, "no epochs with a full baseline window")
    assert main(["fit", str(path)]) == 0
    captured = capsys.readouterr()
    assert "springlike: warning:" in captured.err and "dropped that epoch" in captured.err
    assert "springlike static fit" in captured.out


def test_design_is_bounded_in_time(capsys):
    """Issue 24, item 5: `--optimal 200` gave no output after 5 minutes and `--cascade --estimate-delay
    --draws 10000` would have taken about 30 minutes with no warning. The first is now computed over the two
    numbers it depends on; the second is refused, before any work, with the largest --draws that fits."""
    assert main(["design", "--cascade", "--estimate-delay", "--draws", "10000"]) == 2
    line = _one_line_error(capsys, "simulated fits of 30 s records) would take about")
    assert "more than the limit of 600 s (--max-seconds); at most --draws" in line
    assert main(["design", "--cascade", "--duration", "3600"]) == 2
    _one_line_error(capsys, "a --duration of at most")
    assert main(["design", "--optimal", "200"]) == 0
    assert "D-optimal directions for 200 epochs" in capsys.readouterr().out


def test_design_with_the_quietest_noise_and_no_encoder_noise(capsys):
    """--force-noise near 0 with --position-noise 0 failed in the root finding ('f(a) and f(b) must have
    different signs', exit 1)."""
    assert main(["design", "--force-noise", "1e-6", "--position-noise", "0"]) == 0
    assert "min ratio" in capsys.readouterr().out
