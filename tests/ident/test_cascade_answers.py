"""Issue 27, items 2, 3 and 5: the cascade says when its data cannot separate the pathways or fix the delay,
and its summary states what its JSON says.

Records of the cascade's own model (cascade_cases.py: K_i, K_r with a curl, B_r, a 30 ms delay). Long, broad
records (20-60 s at 15 Hz) recover K_i within 4 % with K_i's largest SE 2-4 % of the stiffness's size; short,
narrow ones (6-10 s at 4-6 Hz) are 50-98 % off with SEs of 8-57 %: the warning must fire on the second kind
only.
"""

import warnings

import numpy as np
import pytest

from ident import fit_cascade
from ident.timedomain.cascade import PROFILE_LL_UNITS, SPLIT_RELATIVE_SE_MAX, curl_source
from protocols import DataWarning
from tests.ident.cascade_cases import cascade_recording


def _fit(rec, **options):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fit = fit_cascade(rec, **options)
    return fit, [str(w.message) for w in caught if issubclass(w.category, DataWarning)]


def test_a_long_broad_record_separates_the_pathways_without_a_warning():
    fit, said = _fit(cascade_recording(0, duration=30.0, bandwidth=15.0))
    assert not any("poorly separated" in m or "not determined" in m for m in said), said
    assert fit.split_relative_se < SPLIT_RELATIVE_SE_MAX and fit.delay_determined
    out = fit.to_dict()
    assert 0.9 < out["split_correlation"] <= 1.0 and out["split_se_ratio"] > 1.0
    kse = fit.matrix_se("K_i").max() / (np.linalg.norm(fit.K) / 2)
    assert out["split_relative_se"] == pytest.approx(kse, rel=1e-9)


@pytest.mark.parametrize("seed", [0, 1])
def test_a_short_narrow_record_warns_that_the_split_is_uncertain(seed):
    fit, said = _fit(cascade_recording(seed, duration=10.0, bandwidth=6.0))
    assert any("poorly separated" in m and "--reflex-delay" in m for m in said), said
    assert fit.split_relative_se > SPLIT_RELATIVE_SE_MAX


def test_an_undetermined_delay_warns_and_its_interval_covers_the_plausible_delays():
    """6 s at 4 Hz (seed 1): the profile peaks at the end of the 10-100 ms range."""
    fit, said = _fit(cascade_recording(1, duration=6.0, bandwidth=4.0))
    assert not fit.delay_determined
    assert any("reflex delay is not determined" in m for m in said), said
    delays, ll = fit.profile
    plausible = delays[ll >= np.max(ll) - PROFILE_LL_UNITS]
    assert fit.delay_ci[0] <= plausible.min() + 1e-9 and fit.delay_ci[1] >= plausible.max() - 1e-9
    reflex = fit.to_dict()["reflex"]
    assert reflex["delay_determined"] is False
    assert len(reflex["delay_profile"]["delay_s"]) == len(reflex["delay_profile"]["loglik"]) == delays.size


def test_curl_source_says_undetermined_when_only_the_total_curl_is_significant():
    assert curl_source(0.3, 0.2, 0.05, total_p=0.001) == "undetermined"
    assert curl_source(0.3, 0.2, 0.05, total_p=0.5) == "none"
    assert curl_source(0.001, 0.2, 0.05, total_p=0.001) == "intrinsic"
    assert curl_source(0.3, 0.001, 0.05) == "reflex" and curl_source(0.01, 0.001, 0.05) == "both"


@pytest.mark.parametrize("seed, duration, bandwidth", [(0, 20.0, 15.0), (1, 10.0, 6.0), (2, 20.0, 15.0)])
def test_the_summary_states_what_the_json_says(seed, duration, bandwidth):
    kr = None if seed != 2 else np.zeros((2, 2))  # seed 2: no reflex stiffness, so no curl anywhere
    rec = cascade_recording(seed, duration=duration, bandwidth=bandwidth,
                            **({} if kr is None else {"Kr": kr, "Br": np.zeros((2, 2))}))
    fit, _ = _fit(rec)
    d, text = fit.to_dict(), fit.summary()
    assert ("heteronymous feedback: YES" in text) == d["heteronymous_feedback"]
    phrase = {"reflex": "all in the reflex pathway", "intrinsic": "in the intrinsic pathway, not the reflex",
              "both": "in both pathways", "none": "not attributed to a pathway",
              "undetermined": "in neither pathway: the data cannot say which"}
    assert phrase[d["curl_source"]] in text
    assert sum(p in text for p in phrase.values()) == 1
    if d["curl_source"] == "none":
        assert not d["heteronymous_feedback"]


def test_the_report_draws_the_delay_profile():
    """Item 3: the profile is drawn (relative to its maximum), with the fitted delay and its interval."""
    from reports.pages import fit_figures
    from reports.plots_limb import plot_delay_profile

    fit, _ = _fit(cascade_recording(1, duration=6.0, bandwidth=4.0))
    ax = plot_delay_profile(fit).axes[0]
    delays, ll = fit.profile
    x, y = ax.lines[0].get_xydata().T
    np.testing.assert_allclose(x, 1e3 * delays[np.isfinite(ll)])
    np.testing.assert_allclose(y, (ll - ll[np.isfinite(ll)].max())[np.isfinite(ll)])
    assert "NOT determined" in ax.get_title()
    captions = [c for c, _ in fit_figures(fit)]
    assert any("delay's profile likelihood" in c for c in captions)
    given, _ = _fit(cascade_recording(1, duration=10.0), delay=0.030)
    assert not any("delay's profile likelihood" in c for c, _ in fit_figures(given))


def test_a_delay_at_the_edge_of_the_separable_delays_is_not_determined():
    """At 6 Hz a 30 ms delay is not separable (the intrinsic columns explain 99.8 % of the displacement 30 ms
    earlier): the profile stops at the shortest separable delay, 46-48 ms, where a position-only fit put K_i
    60 % off with |z| up to 16 and said nothing. The delay is not determined there, its interval reaches down
    to the range's end, and the automatic choice of terms, which rests on that delay, keeps both and says so."""
    rec = cascade_recording(3, duration=10.0, bandwidth=6.0)
    fit, said = _fit(rec, reflex_terms="position")
    assert not fit.delay_determined and fit.delay > 0.040
    assert any("shortest delay the perturbation can separate" in m for m in said), said
    assert fit.delay_ci[0] == pytest.approx(0.010, abs=1e-3)
    auto, said = _fit(rec)
    assert auto.terms == ("position", "velocity") and "not determined" in auto.selection[2]["why"]
    assert any("not determined" in m for m in said), said
