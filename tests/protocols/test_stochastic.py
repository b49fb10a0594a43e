import numpy as np
import pytest
from scipy import signal

from protocols import ScheduleError, multisine, read_schedule, stochastic, write_schedule


@pytest.mark.parametrize("kind", ["gaussian", "prbs"])
def test_stochastic_rms_bandwidth_and_independence(kind):
    s = stochastic(rms=0.003, bandwidth=8.0, duration=60.0, kind=kind, seed=2)
    full = s.phase == "hold"
    d = s.displacement[full]
    np.testing.assert_allclose(d.std(axis=0), 0.003, rtol=1e-9)
    assert abs(np.corrcoef(d.T)[0, 1]) < 0.15  # independent axes; ~1000 effective samples
    f, p = signal.welch(d[:, 0], fs=s.rate, nperseg=4096)
    assert p[f > 3 * 8.0].sum() / p.sum() < 0.01  # band-limited
    assert np.all(s.displacement[s.phase == "baseline"] == 0.0) and np.all(s.displacement[s.phase == "rest"] == 0.0)
    assert s.n_epochs == 1 and s.options["seed"] == 2 and s.options["kind"] == kind


def test_stochastic_seeded():
    a, b, c = stochastic(seed=1, duration=5.0), stochastic(seed=1, duration=5.0), stochastic(seed=2, duration=5.0)
    np.testing.assert_array_equal(a.displacement, b.displacement)
    assert not np.array_equal(a.displacement, c.displacement)


def test_multisine_derivatives_are_exact_and_axes_uncorrelated():
    s = multisine(rms=0.002, f_min=0.5, f_max=8.0, period=4.0, periods=2, seed=4)
    full = s.phase == "hold"
    np.testing.assert_allclose(s.displacement[full].std(axis=0), 0.002, rtol=1e-6)
    assert abs(np.corrcoef(s.displacement[full].T)[0, 1]) < 1e-9  # odd vs even harmonics over whole periods
    # the exact derivative matches a fine central difference of the displacement
    v_num = np.gradient(s.displacement, s.t, axis=0)
    np.testing.assert_allclose(s.velocity[5:-5], v_num[5:-5], atol=2e-3 * np.abs(s.velocity).max())
    a_num = np.gradient(s.velocity, s.t, axis=0)
    np.testing.assert_allclose(s.acceleration[5:-5], a_num[5:-5], atol=2e-3 * np.abs(s.acceleration).max())
    assert np.all(np.diff(np.array(s.options["frequencies_hz"]["x"]) * 4.0) == 2)


def test_round_trip_and_bad_options(tmp_path):
    s = stochastic(duration=3.0, seed=5)
    back = read_schedule(write_schedule(s, tmp_path / "st.csv"))
    np.testing.assert_allclose(back.displacement, s.displacement, rtol=1e-9, atol=1e-15)
    assert back.options["protocol"] == "stochastic"
    with pytest.raises(ScheduleError, match="Nyquist"):
        stochastic(bandwidth=600.0)
    with pytest.raises(ScheduleError, match="kind"):
        stochastic(kind="pink")
    with pytest.raises(ScheduleError, match="f_min < f_max"):
        multisine(f_min=5.0, f_max=2.0)
