"""Data that carry no response are refused by every method, in one line naming the file."""

import numpy as np
import pytest

from ident import fit_dynamic, fit_ensemble, fit_kalman, fit_static
from protocols import DesignError, Recording, ramp_and_hold, stochastic
from reports import main
from synthetic import LinearSubject, Noise

K = np.array([[300.0, 10.0], [10.0, 200.0]])
FITS = {"static": fit_static, "dynamic": fit_dynamic, "kalman": fit_kalman, "ensemble": fit_ensemble}


def _rec(schedule, force=None, still=False):
    rec = LinearSubject(K=K, B=np.eye(2) * 5, M=np.eye(2), noise=Noise(0.1, 20e-6)).simulate(schedule, seed=1)
    position = rec.position
    if still:
        position = rec.position[0] + np.random.default_rng(2).normal(0, 20e-6, rec.position.shape)
    return Recording(t=rec.t, position=position, force=rec.force if force is None else force(rec), epoch=rec.epoch,
                     phase=rec.phase, metadata=rec.metadata)


SCHED = {"static": ramp_and_hold(repetitions=1, seed=0), "dynamic": stochastic(0.002, 10.0, 10.0, seed=0),
         "kalman": stochastic(0.002, 10.0, 10.0, seed=0), "ensemble": ramp_and_hold(repetitions=2, seed=0)}


@pytest.mark.parametrize("method", FITS)
@pytest.mark.parametrize("what, make, match", [
    ("zero force", lambda r: np.zeros_like(r.force), "force is constant"),
    ("constant force", lambda r: np.full_like(r.force, 3.0), "force is constant"),
    ("noise-only force", lambda r: np.random.default_rng(3).normal(0, 0.1, r.force.shape), "never varies beyond its own noise"),
])
def test_no_force_response_is_an_error(method, what, make, match):
    with pytest.raises(DesignError, match=match):
        FITS[method](_rec(SCHED[method], force=make))


@pytest.mark.parametrize("method", FITS)
def test_a_position_that_never_moves_is_an_error(method):
    with pytest.raises(DesignError, match="position never moves"):
        FITS[method](_rec(SCHED[method], still=True))


def test_command_line_gives_one_line_and_exit_2(tmp_path, capsys):
    from protocols import write_recording

    path = tmp_path / "zero.csv"
    write_recording(_rec(SCHED["dynamic"], force=lambda r: np.zeros_like(r.force)), path)
    for method in ("static", "dynamic", "timevarying"):
        assert main(["fit", str(path), "--method", method]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "zero.csv" in err[0] and "force is constant" in err[0], err


def test_the_noise_floor_of_a_long_record_is_the_whole_records():
    """Over 2 x 12 blocks of 10,000 samples the floor comes from 12 evenly spaced blocks (issue 28): within 1 %
    of the whole record's median on 400,000 samples of a slow signal plus white noise."""
    from ident.checks import _floor

    rng = np.random.default_rng(4)
    t = np.arange(400_000) / 1000.0
    z = np.column_stack([0.003 * np.sin(2 * np.pi * 0.7 * t), 0.002 * np.cos(2 * np.pi * 1.3 * t)])
    z = z + rng.normal(0.0, [2e-5, 5e-5], z.shape)
    whole = 1.4826 * np.median(np.abs(np.diff(z, axis=0)), axis=0) / np.sqrt(2.0)
    np.testing.assert_allclose(_floor(z), whole, rtol=0.01)
    short = z[:200_000]  # under the threshold: the whole record, exactly
    np.testing.assert_array_equal(_floor(short), 1.4826 * np.median(np.abs(np.diff(short, axis=0)), axis=0) / np.sqrt(2.0))


def test_a_force_as_rough_as_its_differences_is_a_response_when_the_motion_explains_it():
    """The inertial force of an acceleration flat to 500 Hz (displacement roll-off 1 / f^2 above 10 Hz, 2 mm RMS)
    is as rough as its own first differences, so its noise floor (from them) is its SD; it used to be refused
    as 'never varies beyond its own noise'. The commanded motion explains 95 % of it (a force of noise alone:
    3e-4), and it is fitted: the dynamic fit's K within 4 SE of the truth; irf and frf do not refuse it."""
    from ident import fit_frf, fit_irf
    from ident.checks import MIN_MOTION_SHARE, _motion_share

    rng = np.random.default_rng(1)
    m = 20_000
    f = np.fft.rfftfreq(m, 1e-3)
    coef = (rng.standard_normal((f.size, 2)) + 1j * rng.standard_normal((f.size, 2))) / np.sqrt(1 + (f / 10) ** 4)[:, None]
    coef[0] = 0.0
    d, v, a = (np.fft.irfft(coef * (2j * np.pi * f[:, None]) ** k, m, axis=0) for k in range(3))
    scale = 0.002 / d.std()
    Bm, Mm = np.eye(2) * 5.0, np.eye(2)
    force = -scale * (d @ K.T + v @ Bm.T + a @ Mm.T) + 0.2 * rng.standard_normal((m, 2))
    rec = Recording(t=np.arange(m) * 1e-3, position=scale * d + 20e-6 * rng.standard_normal((m, 2)), force=force,
                    commanded=scale * d, metadata={"source": "rough.csv"})
    assert _motion_share(rec) >= MIN_MOTION_SHARE
    noise = Recording(t=rec.t, position=rec.position, force=0.1 * rng.standard_normal((m, 2)), commanded=rec.commanded)
    assert _motion_share(noise) < 0.01
    fit = fit_dynamic(rec)
    assert np.all(np.abs(fit.K - K) < 4 * fit.K_se), (fit.K, fit.K_se)
    fit_irf(rec)
    fit_frf(rec)


@pytest.mark.parametrize("n", [1, 2, 7, 10, 48_501])
def test_column_median_is_numpys(n):
    """The noise floors' median (one partition of the transpose) equals np.median down the columns, odd and even n."""
    from ident.checks import column_median

    a = np.random.default_rng(n).standard_normal((n, 4)) ** 3
    a[: n // 3, 1] = 0.5  # ties
    assert np.array_equal(column_median(a), np.median(a, axis=0))
