"""Issue 25, item 6: ramp-and-hold or continuous? A broadband stochastic CSV without phase labels was cut
into 4-8 false epochs. `perturbation_kind` classifies before anything is cut: 200 seeded records of every
stochastic and multisine kind the project generates (5-30 Hz, 1-5 mm, with and without encoder noise) and of
ramp-and-hold (2-16 mm, 20-200 um encoder noise), with no misclassification."""

import numpy as np
import pytest

from protocols import (Recording, RecordingError, multisine, perturbation_kind, ramp_and_hold, stochastic,
                       with_epochs)

N = 200
KINDS = ["gaussian", "prbs", "multisine", "ramp-hold"]
HAND = np.array([0.0, 0.45])


def _measured(schedule, noise, seed):
    rng = np.random.default_rng(seed)
    return HAND + schedule.displacement + rng.normal(0.0, noise, schedule.displacement.shape)


def _draw(kind, k):
    """The k-th of N seeded perturbations of `kind`, its settings spread over the issue's ranges."""
    rng = np.random.default_rng(1000 * KINDS.index(kind) + k)
    if kind == "ramp-hold":
        amp = rng.uniform(0.002, 0.016)
        sched = ramp_and_hold(int(rng.integers(4, 13)), amp, repetitions=1, seed=k)
        return sched, rng.uniform(20e-6, 200e-6)
    rms, bw = rng.uniform(0.001, 0.005), rng.uniform(5.0, 30.0)
    noise = 0.0 if k % 2 else 20e-6
    if kind == "multisine":
        return multisine(rms, 0.5, bw, period=4.0, periods=2, seed=k), noise
    return stochastic(rms, bw, 8.0, kind=kind, seed=k), noise


@pytest.mark.parametrize("kind", KINDS)
def test_no_misclassification_over_200_seeded_records(kind):
    want = "ramp-hold" if kind == "ramp-hold" else "continuous"
    wrong = []
    for k in range(N):
        sched, noise = _draw(kind, k)
        got = perturbation_kind(sched.t, _measured(sched, noise, k))
        if got != want:
            wrong.append((k, got))
    assert not wrong, wrong


def test_a_one_dimensional_prbs_is_continuous_though_it_sits_on_plateaus():
    """|x| of a +-a PRBS is flat; its direction flips, which a hold's never does."""
    sched = stochastic(0.002, 10.0, 8.0, kind="prbs", seed=2)
    x = sched.displacement[:, :1]
    assert perturbation_kind(sched.t, x) == "continuous"


def test_a_continuous_recording_has_no_epochs_and_the_static_fit_says_what_to_use(capsys, tmp_path):
    from ident import fit_dynamic, fit_static
    from synthetic import LinearSubject

    sched = stochastic(0.002, 10.0, 10.0, seed=4)
    rec = LinearSubject(K=[[300.0, 0.0], [0.0, 200.0]]).simulate(sched, seed=4)
    bare = with_epochs(Recording(t=rec.t, position=rec.position, force=rec.force, commanded=rec.commanded,
                                 metadata=rec.metadata))
    assert bare.phase is None and bare.metadata["perturbation"] == "continuous"
    with pytest.raises(RecordingError, match="a continuous perturbation .* fit it with --method dynamic, frf, irf, "
                                             "cascade or timevarying"):
        fit_static(bare)
    assert fit_dynamic(bare).K.shape == (2, 2)


def _offset_prbs(seed, rate=1000.0, duration=60.0, interval=0.15, amplitude=0.03):
    """A PRBS like REKLAB's ankle records': a level held for whole switching intervals (each interval a coin
    flip between 0 and +amplitude, so runs of 0.15 s and longer), through a 40 Hz second-order actuator."""
    from scipy import signal

    rng = np.random.default_rng(seed)
    n = int(duration * rate)
    levels = amplitude * rng.integers(0, 2, int(np.ceil(n / (interval * rate))))
    x = np.repeat(levels, int(interval * rate))[:n]
    x[: int(0.5 * rate)] = 0.0
    b, a = signal.butter(2, 40.0, fs=rate)
    t = np.arange(n) / rate
    return t, signal.lfilter(b, a, x)[:, None] + rng.normal(0.0, 5e-6, (n, 1))


def test_a_slow_offset_prbs_is_continuous_though_its_runs_look_like_holds():
    """REKLAB's real ankle records (z_df of experimental_data.mat) were cut into 59 false epochs: the runs of a
    slow PRBS at one level are plateaus with quiet between them. Their durations vary as a PRBS's do."""
    for seed in range(20):
        t, x = _offset_prbs(seed)
        assert perturbation_kind(t, x) == "continuous", seed


@pytest.mark.parametrize("build", ["ramp-hold", "pulses"])
def test_one_dimensional_ramp_and_hold_and_pulses_are_ramp_and_hold(build):
    from protocols.schedule import pulses

    for seed in range(10):
        sched = ramp_and_hold(dof=1, amplitude=0.03, seed=seed) if build == "ramp-hold" else pulses(seed=seed)
        x = sched.displacement + np.random.default_rng(seed).normal(0.0, 5e-6, sched.displacement.shape)
        assert perturbation_kind(sched.t, x) == "ramp-hold", seed
