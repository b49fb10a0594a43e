import numpy as np
import pytest

from protocols import ScheduleError, ramp_and_hold, read_schedule, write_schedule


def test_defaults_follow_design():
    """DESIGN.md: 8 directions every 45 deg, 8 mm, ramp 0.1, hold 0.5, return 0.1, rest 0.5 s, 5 repetitions."""
    s = ramp_and_hold()
    assert s.n_epochs == 40 and s.rate == 1000.0
    dirs = sorted({round(e.direction_deg) % 360 for e in s.epochs})
    assert dirs == list(range(0, 360, 45))
    for e in s.epochs:
        assert e.amplitude == pytest.approx(0.008)
        assert e.hold_start - e.onset == pytest.approx(0.1)
        assert e.hold_end - e.hold_start == pytest.approx(0.5 - 1e-3)
        assert e.end - e.hold_end == pytest.approx(0.1)
    hold = s.phase == "hold"
    np.testing.assert_allclose(np.hypot(*s.displacement[hold].T), 0.008)
    assert np.all(s.displacement[s.phase == "rest"] == 0.0)
    assert np.all(s.epoch[np.isin(s.phase, ["rest", "baseline"])] == -1)


def test_every_repetition_holds_every_direction_and_seed_sets_order():
    a, b, c = ramp_and_hold(seed=1), ramp_and_hold(seed=1), ramp_and_hold(seed=2)
    order = [round(e.direction_deg) for e in a.epochs]
    assert order == [round(e.direction_deg) for e in b.epochs]
    assert order != [round(e.direction_deg) for e in c.epochs]
    for rep in range(5):
        assert sorted(order[8 * rep : 8 * rep + 8]) == sorted(order[:8])
    assert a.options["seed"] == 1


def test_ramp_is_smooth():
    s = ramp_and_hold(directions=[0.0], repetitions=1)
    v = np.gradient(s.displacement[:, 0], s.t)
    dt, amp, ramp = 1e-3, 0.008, 0.1
    # minimum jerk: peak acceleration 10/sqrt(3) A/T^2, so one sample changes v by at most that times dt
    # (5 % for the discretisation); a linear ramp would jump by A/T = 0.08 m/s at its corners
    assert np.abs(np.diff(v)).max() < 1.05 * 10 / np.sqrt(3) * amp / ramp**2 * dt
    assert np.abs(v).max() == pytest.approx(1.875 * amp / ramp, rel=1e-3)  # min-jerk peak speed


@pytest.mark.parametrize("suffix", [".csv", ".json"])
def test_write_read_round_trip(tmp_path, suffix):
    s = ramp_and_hold(directions=4, amplitude=[0.005, 0.01], repetitions=2, seed=3)
    path = write_schedule(s, tmp_path / f"schedule{suffix}")
    back = read_schedule(path)
    np.testing.assert_allclose(back.t, s.t)
    np.testing.assert_allclose(back.displacement, s.displacement, atol=1e-12)
    np.testing.assert_array_equal(back.epoch, s.epoch)
    assert [round(e.direction_deg, 6) for e in back.epochs] == [round(e.direction_deg, 6) for e in s.epochs]
    assert back.options["seed"] == 3
    with pytest.raises(FileExistsError):
        write_schedule(s, path)


@pytest.mark.parametrize("kwargs,match", [({"directions": 0}, "directions"), ({"amplitude": -1}, "amplitude"),
                                          ({"repetitions": 0}, "repetitions"), ({"hold": 0.0}, "hold")])
def test_bad_options(kwargs, match):
    with pytest.raises(ScheduleError, match=match):
        ramp_and_hold(**kwargs)


@pytest.mark.parametrize("make, match", [
    (lambda: ramp_and_hold(start_deg=float("nan")), "'start_deg'"),
    (lambda: ramp_and_hold(amplitude=1e300), r"'amplitude'.*in \[1e-06, 0.1\]"),
    (lambda: ramp_and_hold(amplitude=1e-300), r"'amplitude'.*in \[1e-06, 0.1\]"),
    (lambda: ramp_and_hold(repetitions=10**8), r"ramp-and-hold protocol would make .* samples, more than the limit"),
    (lambda: ramp_and_hold(rate=1e9), "more than the limit"),
])
def test_the_python_api_refuses_what_a_robot_must_not_replay(make, match):
    """`--start-deg nan` wrote blank commands and NaN tokens, `--amplitude 1e300` 1e300 m commands, and
    1e8 repetitions or 1e9 Hz a MemoryError or a hang: refused before any allocation."""
    from protocols import ScheduleError

    with pytest.raises(ScheduleError, match=match):
        make()


def test_stochastic_schedules_have_the_same_budget():
    from protocols import ScheduleError, stochastic

    with pytest.raises(ScheduleError, match="stochastic schedule would make"):
        stochastic(duration=1e9)
