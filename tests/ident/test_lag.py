"""Issue 30, item 1: a force that lags the position (an F/T sensor's filter) is found, tested and said.

Subjects of known K, B, M (synthetic.LinearSubject) under the package's stochastic perturbation; the lag is
made here by pairing each force sample with the position L samples later. With 5 ms the dynamic fit put B
about 3 times too high and said nothing.
"""

import dataclasses
import json

import numpy as np
import pytest

from ident import fit_dynamic, fit_frf, fit_irf
from ident.lag import LAG_ALPHA, force_lag, shift_force
from protocols import DataWarning, stochastic, write_recording
from synthetic import LinearSubject, Noise

pytestmark = pytest.mark.xdist_group("lag")

K = np.array([[320.0, -40.0], [-20.0, 210.0]])
B = np.array([[8.0, 1.0], [1.0, 6.0]])
M = np.array([[1.5, -0.3], [-0.3, 1.1]])


def lagged(rec, samples: int):
    """The force paired with the position `samples` later: the force lags by that many samples."""
    if samples == 0:
        return rec
    cut = lambda z: None if z is None else z[samples:]  # noqa: E731
    return dataclasses.replace(rec, t=rec.t[samples:], position=rec.position[samples:], force=rec.force[:-samples],
                               commanded=cut(rec.commanded), joint_angles=cut(rec.joint_angles),
                               phase=cut(rec.phase), epoch=cut(rec.epoch))


def record(seed, *, duration=10.0, force_rms=0.4, bandwidth=None, command=True):
    rec = LinearSubject(K=K, B=B, M=M, noise=Noise(force_rms, 20e-6, force_bandwidth=bandwidth)).simulate(
        stochastic(0.003, 15.0, duration, seed=seed), seed=seed)
    return rec if command else dataclasses.replace(rec, commanded=None)


def test_a_5_ms_lag_is_found_and_the_dynamic_fit_says_so():
    rec = lagged(record(0, duration=20.0), 5)
    found = force_lag(rec)
    assert abs(found.lag_s - 0.005) < 3e-4 and found.p < 1e-10
    with pytest.warns(DataWarning, match=r"the force lags the position by 5\.0 ms .*--delay 0\.0050"):
        biased = fit_dynamic(rec)
    assert np.abs(biased.B - B).max() > 5.0  # what the warning is about
    with pytest.warns(DataWarning, match="lags the position"):
        fit_frf(rec)
    with pytest.warns(DataWarning, match="lags the position"):
        fit_irf(rec)


def test_given_the_lag_the_fits_are_right_and_silent():
    rec = lagged(record(1, duration=20.0), 5)
    fit = fit_dynamic(rec, delay=0.005)  # filterwarnings=error: no warning
    for name, truth in (("K", K), ("B", B), ("M", M)):
        assert np.abs((getattr(fit, name) - truth) / getattr(fit, f"{name}_se")).max() < 3.5, name
    fit_frf(shift_force(rec, 0.005))
    fit_irf(shift_force(rec, 0.005))
    # a force that leads: a negative delay
    early = dataclasses.replace(rec, t=rec.t[:-10], position=rec.position[:-10], force=rec.force[10:],
                                commanded=rec.commanded[:-10], phase=rec.phase[:-10], epoch=rec.epoch[:-10])
    assert abs(force_lag(early).lag_s + 0.005) < 3e-4
    fit_dynamic(early, delay=-0.005)


@pytest.mark.parametrize("bandwidth, command", [(None, True), (5.0, True), (5.0, False)])
def test_the_test_of_no_lag_has_its_size(bandwidth, command):
    """200 records without a lag (0.4 N force noise, white or coloured at 5 Hz; the command's regressors or the
    measured ones): the two-sided 5 % test rejects 0.01-0.09 of them and its z has RMS 0.75-1.2 (measured
    0.015-0.045 and 0.86-0.95). An iid covariance instead of the HAC (the residual's lag-0 term alone) rejects
    0.17-0.21 (z RMS 1.39-1.63, white noise included: filtered and thinned, it is not white); the warning
    (p < 0.001 and at least 1 ms) never fires."""
    ps, zs = [], []
    for seed in range(200):
        found = force_lag(record(seed, bandwidth=bandwidth, command=command))
        ps.append(found.p)
        zs.append(found.step_s / found.se_s)
        assert not (found.p < LAG_ALPHA and abs(found.lag_s) >= 0.001)
    ps, zs = np.array(ps), np.array(zs)
    assert 0.01 <= np.mean(ps < 0.05) <= 0.09, np.mean(ps < 0.05)
    assert 0.75 < np.sqrt(np.mean(zs**2)) < 1.2 and abs(zs.mean()) < 0.25


def test_the_command_line_takes_the_lag_out_for_every_method(tmp_path, capsys):
    from reports import main

    path = tmp_path / "rec.csv"
    write_recording(lagged(record(2, duration=20.0), 5), path)
    out = tmp_path / "fit.json"
    for method in ("dynamic", "frf", "irf"):
        assert main(["fit", str(path), "--method", method, "--delay", "0.005", "--json", str(out), "--force"]) == 0
        assert json.loads(out.read_text())["options"]["delay"] == 0.005
    assert main(["fit", str(path), "--method", "dynamic", "--json", str(out), "--force"]) == 0
    assert "--delay 0.0050" in capsys.readouterr().err
    assert main(["fit", str(path), "--method", "static", "--delay", "0.005"]) == 2
    assert "--delay applies to the dynamic, frf, irf and cascade methods" in capsys.readouterr().err
