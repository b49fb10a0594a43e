"""Fixtures of the lab-format tests: one recording, and its K from a CSV without phase labels."""

import pytest

from ident import fit_static
from protocols import ramp_and_hold, read_recording, with_epochs, write_csv
from synthetic import LinearSubject


@pytest.fixture(scope="module")
def recording():
    return LinearSubject(K=[[310, 12], [-22, 205]], name="S03").simulate(
        ramp_and_hold(directions=4, repetitions=2, seed=8), seed=21)


@pytest.fixture(scope="module")
def csv_K(recording, tmp_path_factory):
    """K from the recording as a CSV without phase labels: epochs detected, as they are in C3D and .mat files."""
    from protocols import Recording

    bare = Recording(t=recording.t, position=recording.position, force=recording.force, metadata=recording.metadata)
    return fit_static(with_epochs(read_recording(write_csv(bare, tmp_path_factory.mktemp("csv") / "r.csv")))).K


@pytest.fixture(scope="module")
def csv_K_cmd(recording, tmp_path_factory):
    """As `csv_K`, with the commanded position kept (the detector then works on the command)."""
    from protocols import Recording

    bare = Recording(t=recording.t, position=recording.position, force=recording.force,
                     commanded=recording.commanded, metadata=recording.metadata)
    return fit_static(with_epochs(read_recording(write_csv(bare, tmp_path_factory.mktemp("csv") / "c.csv")))).K
