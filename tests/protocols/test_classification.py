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
