"""Issue 30, item 5: what the docs (docs/methods.md, the estimators' bullets that were the README's) and the
docstrings say about each method's covariance is what the code
reports in its `cov_type` (or the summary's covariance line). A review found the dynamic fit documented as a
VAR-prewhitened Andrews HAC with df 1.5 T/b while the code used the HAC conditional on the regressors."""

import re
from pathlib import Path

import numpy as np
import pytest

from ident import fit_dynamic, fit_irf
from protocols import Recording, stochastic
from synthetic import LinearSubject, Noise

README = (Path(__file__).resolve().parents[2] / "docs" / "methods.md").read_text()  # the methods page


def _bullet(name: str) -> str:
    """The methods page's Estimators bullet of one method ('- **dynamic** ...' up to the next bullet)."""
    m = re.search(rf"^- \*\*{name}\*\*.*?(?=^- \*\*)", README, flags=re.S | re.M)
    assert m, name
    return " ".join(m.group(0).split())


@pytest.fixture(scope="module")
def recording():
    return LinearSubject(K=[[300.0, 20.0], [50.0, 200.0]], noise=Noise(0.2, 20e-6)).simulate(
        stochastic(rms=0.002, bandwidth=10.0, duration=20.0, seed=1), seed=2)


def test_the_dynamic_fits_documented_covariance_is_the_one_it_uses(recording):
    doc = _bullet("dynamic")
    for command in (True, False):
        rec = recording if command else Recording(t=recording.t, position=recording.position,
                                                  force=recording.force, metadata=recording.metadata)
        fit = fit_dynamic(rec)
        assert "flat-truncated kernel" in fit.cov_type and ("instrument" in fit.cov_type) == command
    assert "flat-truncated kernel" in doc and "conditional" in doc
    assert "prewhitened" not in doc and "1.5 T / b" not in doc


def test_the_irfs_documented_covariance_is_the_one_it_uses(recording):
    import ident.frequency.irf as irf_module

    doc, docstring = _bullet("irf"), " ".join(irf_module.__doc__.split())
    with_cmd = fit_irf(recording)
    without = fit_irf(Recording(t=recording.t, position=recording.position, force=recording.force,
                                metadata=recording.metadata))
    assert "conditional on them" in with_cmd._cov_text() and "conditional on the design" in without._cov_text()
    assert "conditional on the instruments" in doc and "conditional on the design" in doc
    assert "VAR-prewhitened" not in doc and "conditional on the design (`ident.hac.conditional_hac`)" in docstring
    # what each summary says K, B, M are, as the docs say it
    assert "response to the command" in with_cmd.summary() and "response to the command" in doc
    assert "clean band" in without.summary() and "clean band" in doc
    assert np.isfinite(with_cmd.K_se).all() and np.isfinite(without.K_se).all()
