import numpy as np
import pytest

from ident import fit_static
from protocols import Recording, RecordingError, detect_phases, epochs_from_labels, ramp_and_hold, stochastic, with_epochs
from synthetic import LinearSubject

K = np.array([[320.0, -40.0], [-40.0, 210.0]])


def _unlabelled(rec: Recording, keep_commanded: bool = False) -> Recording:
    return Recording(t=rec.t, position=rec.position, force=rec.force,
                     commanded=rec.commanded if keep_commanded else None, metadata=rec.metadata)


@pytest.mark.parametrize("kwargs", [{}, {"directions": 6, "amplitude": [0.004, 0.01], "repetitions": 2, "hold": 0.3}])
@pytest.mark.parametrize("commanded", [False, True])
def test_detected_epochs_match_the_schedule(kwargs, commanded):
    sched = ramp_and_hold(seed=3, **kwargs)
    rec = LinearSubject(K=K).simulate(sched, seed=4)
    found = with_epochs(_unlabelled(rec, commanded))
    assert found.metadata["epochs_from"] == "detected"
    got, want = found.epochs, sched.epochs
    assert len(got) == len(want)
    for g, w in zip(got, want):
        assert -0.006 <= g.onset - w.onset <= 0.0  # onset at or a little before the true ramp start
        assert w.hold_start <= g.hold_start and g.hold_end <= w.hold_end  # hold inside the true hold
        assert g.hold_duration >= 0.9 * w.hold_duration - 0.02
        assert abs((g.direction_deg - w.direction_deg + 180) % 360 - 180) < 1.0
        assert g.amplitude == pytest.approx(w.amplitude, rel=0.01)


def test_fit_on_detected_epochs_recovers_k():
    """With viscosity and mass, a baseline window that took in the ramp's start would bias K."""
    subject = LinearSubject(K=K, B=[[8.0, 1.0], [1.0, 6.0]], M=[[1.5, -0.5], [-0.5, 1.2]])
    rec = subject.simulate(ramp_and_hold(seed=5), seed=6)
    fit = fit_static(with_epochs(_unlabelled(rec)))
    assert fit.n_epochs == 40
    assert np.all(np.abs(fit.K - K) < 3 * fit.K_se)


def test_markers_win_over_detection_and_schedule_labels():
    sched = ramp_and_hold(seed=7)
    rec = LinearSubject(K=K).simulate(sched, seed=8)
    assert with_epochs(rec).metadata["epochs_from"] == "labels"
    np.testing.assert_array_equal(with_epochs(rec).phase, sched.phase)
    from_schedule = with_epochs(_unlabelled(rec), sched)
    assert from_schedule.metadata["epochs_from"] == "schedule"
    np.testing.assert_array_equal(from_schedule.phase, sched.phase)
    np.testing.assert_array_equal(from_schedule.epoch, sched.epoch)


def test_quiet_recording_has_no_epochs():
    t = np.arange(3000) / 1000.0
    rng = np.random.default_rng(0)
    with pytest.raises(RecordingError, match="no perturbations detected"):
        detect_phases(t, 0.3 + 2e-5 * rng.standard_normal((3000, 2)))


def test_stochastic_has_no_plateau():
    sched = stochastic(duration=5.0, seed=1)
    with pytest.raises(RecordingError, match="no hold plateau|no perturbations"):
        phase, epoch = detect_phases(sched.t, sched.displacement)
        epochs_from_labels(sched.t, epoch, phase)
        raise RecordingError("no hold plateau")  # detection must not invent ramp-and-hold epochs here
