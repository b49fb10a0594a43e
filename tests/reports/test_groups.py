"""Group statistics of a study (issue 29, item 2): groups.csv and report.html's section, checked against an
independent computation from results.csv (numpy, scipy.stats and statsmodels by hand), and the one-sample t's
size over seeded null studies."""

import dataclasses
import math
import subprocess
import sys
import warnings

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from protocols import ramp_and_hold, write_recording
from reports import main
from reports.groups import group_statistics
from synthetic import LinearSubject

# the study is fitted once, on one worker, for all the module's tests (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("groups")

SCHED = ramp_and_hold(repetitions=1, seed=1)
COND_B = "B <co-contraction>"  # untrusted metadata: escaped on the page
QUANTITIES = ["Kxx", "Kxy", "Kyx", "Kyy", "curl", "antisym_ratio"]
OFFSETS = (2.0, -1.0, 4.0)  # each subject's own curl, N/m


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """Three subjects in two conditions (curl 0 and 30 N/m plus the subject's offset); S0 has two recordings
    in each (arm R and L), the others one (arm R); and one corrupt file."""
    folder = tmp_path_factory.mktemp("study")
    paths = []
    for s, offset in enumerate(OFFSETS):
        for c, (cond, curl) in enumerate((("A", 0.0), (COND_B, 30.0))):
            for r in range(2 if s == 0 else 1):
                k = curl + offset
                rec = LinearSubject(K=[[300.0, -k / 2], [k / 2, 200.0]], name=f"S{s}").simulate(
                    SCHED, seed=100 * s + 10 * c + r)
                rec = dataclasses.replace(rec, metadata={**rec.metadata, "condition": cond, "arm": "RL"[r]})
                paths.append(str(write_recording(rec, folder / f"s{s}_c{c}_r{r}.csv")))
    bad = folder / "broken.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 100)
    out = folder / "out"
    code = main(["report", *paths, str(bad), "--out", str(out), "--workers", "1"])
    return {"paths": paths, "out": out, "code": code, "folder": folder}


def _ci(x):
    x = np.asarray(x, dtype=float)
    m = x.mean()
    if len(x) < 2:
        return m, math.nan, math.nan
    half = stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x))
    return m, m - half, m + half


def _close(a, b):
    return (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-10, abs=1e-12)


def test_groups_csv_equals_a_computation_from_results_csv(study):
    out = study["out"]
    assert study["code"] == 2  # the corrupt file's error row
    results = pd.read_csv(out / "results.csv")
    groups = pd.read_csv(out / "groups.csv")
    ok = results[results["error"].isna()]
    assert set(ok["condition"]) == {"A", COND_B} and set(ok["subject"]) == {"S0", "S1", "S2"}
    cond_rows = groups[groups["level"] == "condition"]
    assert set(cond_rows["group_by"]) == {"condition"}
    for cond in ("A", COND_B):
        mine = ok[ok["condition"] == cond]
        g = cond_rows[cond_rows["condition"] == cond].iloc[0]
        assert (g["n"], g["n_failed"], g["n_subjects"]) == (4, 0, 3)
        for q in QUANTITIES:
            m, lo, hi = _ci(mine[q])
            assert _close(g[f"{q}_mean"], m) and _close(g[f"{q}_ci_low"], lo) and _close(g[f"{q}_ci_high"], hi), q
        for subject, theirs in mine.groupby("subject"):
            s = groups[(groups["level"] == "subject") & (groups["condition"] == cond) & (groups["subject"] == subject)]
            assert len(s) == 1 and s["n"].item() == len(theirs) == (2 if subject == "S0" else 1)
            for q in QUANTITIES:
                m, lo, hi = _ci(theirs[q])
                assert _close(s[f"{q}_mean"].item(), m) and _close(s[f"{q}_ci_low"].item(), lo)
                assert _close(s[f"{q}_ci_high"].item(), hi)
    # the corrupt file has no metadata: excluded, counted in a group without a condition
    none = cond_rows[cond_rows["condition"].isna()]
    assert none[["n", "n_failed"]].values.tolist() == [[0, 1]]
    assert 30 < cond_rows.loc[cond_rows["condition"] == COND_B, "curl_mean"].item() < 32


def test_the_curl_tests_equal_scipy_and_statsmodels_by_hand(study):
    import statsmodels.formula.api as smf
    from statsmodels.stats.multitest import multipletests

    results = pd.read_csv(study["out"] / "results.csv")
    groups = pd.read_csv(study["out"] / "groups.csv")
    ok = results[results["error"].isna()]
    cond_rows = groups[(groups["level"] == "condition") & groups["condition"].notna()].set_index("condition")
    for cond in ("A", COND_B):
        mine = ok[ok["condition"] == cond]
        ref = stats.ttest_1samp(mine.groupby("subject")["curl"].mean().to_numpy(), 0.0)
        g = cond_rows.loc[cond]
        assert g["curl_t_p"] == pytest.approx(ref.pvalue, rel=1e-10)
        assert g["curl_stat"] == pytest.approx(ref.statistic, rel=1e-10) and g["curl_df"] == 2
        # S0 has repeated recordings: the mixed model's intercept p is the condition's curl_p
        mixed = smf.mixedlm("curl ~ 1", mine, groups=mine["subject"]).fit(reml=True)
        assert mixed.converged
        assert g["curl_test"] == "mixedlm"
        # its z on Student's t with n_subjects - 1 df (statsmodels' own p is the normal one)
        p_t = 2 * stats.t.sf(abs(mixed.tvalues["Intercept"]), mine["subject"].nunique() - 1)
        assert g["curl_mixedlm_p"] == pytest.approx(p_t, rel=1e-6) and g["curl_mixedlm_p"] > mixed.pvalues["Intercept"]
        assert g["curl_p"] == g["curl_mixedlm_p"]
    p = cond_rows.loc[["A", COND_B], "curl_p"].to_numpy()
    assert cond_rows.loc[["A", COND_B], "curl_p_holm"].to_numpy() == pytest.approx(
        multipletests(p, method="holm")[1], rel=1e-12)
    assert cond_rows.loc[COND_B, "curl_p_holm"] < 0.01


def test_report_html_has_the_group_statistics_section(study):
    html = (study["out"] / "report.html").read_text()
    assert html.index('id="results"') < html.index("Group statistics")  # after the results table, same page
    section = html[html.index('<h2 id="group-statistics">'):]
    assert '<table id="groups">' in section and "<th>curl p (Holm)</th>" in section
    assert "B &lt;co-contraction&gt;" in section and "<co-contraction>" not in html
    assert "mixedlm" in section and "(none)" in section  # the corrupt file's group


def test_group_by_another_metadata_key(study, tmp_path):
    paths = study["paths"][:6]  # S0's four recordings (arms R, L in each condition) and S1's two (R)
    out = tmp_path / "by_arm"
    assert main(["report", *paths, "--out", str(out), "--workers", "1", "--group-by", "arm"]) == 0
    results = pd.read_csv(out / "results.csv")
    assert sorted(results["condition"]) == ["L", "L", "R", "R", "R", "R"]
    groups = pd.read_csv(out / "groups.csv")
    cond_rows = groups[groups["level"] == "condition"].set_index("condition")
    assert set(groups["group_by"]) == {"arm"} and set(cond_rows.index) == {"L", "R"}
    for arm, mine in results.groupby("condition"):
        assert cond_rows.loc[arm, "n"] == len(mine)
        assert cond_rows.loc[arm, "Kxx_mean"] == pytest.approx(mine["Kxx"].mean(), rel=1e-12)
    assert "Per arm and per subject" in (out / "report.html").read_text()
    assert main(["report", *paths, "--out", str(tmp_path / "x"), "--group-by", " "]) == 2


def _table(curls, subjects, conditions, *, errors=None):
    """A batch table for the pure statistics: K = [[300, -c/2], [c/2, 200]] for each curl c."""
    n = len(curls)
    curls = np.asarray(curls, dtype=float)
    return pd.DataFrame({"file": [f"r{i}.csv" for i in range(n)], "subject": subjects, "condition": conditions,
                         "Kxx": 300.0 + np.arange(n), "Kxy": -curls / 2, "Kyx": curls / 2, "Kyy": 200.0 - np.arange(n),
                         "curl": curls, "antisym_ratio": np.abs(curls) / 500, "error": errors or [None] * n})


def test_error_rows_are_excluded_and_counted():
    t = _table([1.0, 2.0, 3.0, 5.0, 1e6], ["S1", "S2", "S3", "S4", "S9"], ["A"] * 5,
               errors=[None] * 4 + ["DesignError: motionless"])
    g = group_statistics(t)
    a = g[g["level"] == "condition"].iloc[0]
    assert (a["n"], a["n_failed"], a["n_subjects"]) == (4, 1, 4)
    assert a["curl_mean"] == pytest.approx(2.75) and a["Kxx_mean"] == pytest.approx(301.5)
    s9 = g[g["subject"] == "S9"].iloc[0]
    assert (s9["n"], s9["n_failed"]) == (0, 1) and math.isnan(s9["curl_mean"])


def test_mixedlm_only_with_repeated_recordings(monkeypatch):
    from statsmodels.regression.mixed_linear_model import MixedLM

    calls = []
    real = MixedLM.fit
    monkeypatch.setattr(MixedLM, "fit", lambda self, *a, **k: calls.append(1) or real(self, *a, **k))
    single = group_statistics(_table([1.0, -2.0, 3.0, 0.5], ["S1", "S2", "S3", "S4"], ["A"] * 4))
    row = single.iloc[0]
    assert calls == [] and row["curl_test"] == "t" and math.isnan(row["curl_mixedlm_p"])
    assert row["curl_p"] == row["curl_t_p"]
    rng = np.random.default_rng(3)
    subjects = ["S1", "S1", "S2", "S2", "S3", "S3", "S4"]
    curls = rng.normal(0, 1, 7) + np.repeat([3.0, -1.0, 2.0, 0.0], [2, 2, 2, 1])
    repeated = group_statistics(_table(curls, subjects, ["A"] * 7)).iloc[0]
    assert calls == [1] and repeated["curl_test"] == "mixedlm" and 0 <= repeated["curl_mixedlm_p"] <= 1


def test_mixedlm_convergence_warnings_are_said_not_raised():
    """Two subjects with identical means: statsmodels warns (ConvergenceWarning); the warnings go into the
    row's notes (the suite turns any escaped warning into an error), and an unconverged fit's p is not used."""
    t = _table([1.0, 1.1, 1.05, 0.95], ["S1", "S1", "S2", "S2"], ["A"] * 4)
    row = group_statistics(t).iloc[0]
    assert "MixedLM ConvergenceWarning" in row["notes"] and "MixedLM did not converge" in row["notes"]
    assert row["curl_test"] == "t" and row["curl_p"] == row["curl_t_p"]
    assert row["curl_t_p"] == pytest.approx(stats.ttest_1samp([1.05, 1.0], 0.0).pvalue)


def test_holm_across_conditions_equals_multipletests():
    from statsmodels.stats.multitest import multipletests

    rng = np.random.default_rng(11)
    curls, subjects, conditions = [], [], []
    for cond, effect in (("rest", 0.0), ("push", 1.5), ("pull", 4.0), ("hold", 0.5)):
        for s in range(6):
            curls.append(effect + rng.normal(0, 2))
            subjects.append(f"S{s}")
            conditions.append(cond)
    g = group_statistics(_table(curls, subjects, conditions))
    c = g[g["level"] == "condition"]
    assert list(c["curl_test"]) == ["t"] * 4
    p = c["curl_p"].to_numpy()
    assert c["curl_p_holm"].to_numpy() == pytest.approx(multipletests(p, method="holm")[1], rel=1e-12)
    order = np.argsort(p)  # and by hand: step-down, monotone, at most 1
    hand = np.minimum(np.maximum.accumulate((4 - np.arange(4)) * p[order]), 1.0)
    assert c["curl_p_holm"].to_numpy()[order] == pytest.approx(hand, rel=1e-12)
    assert (g.loc[g["level"] == "subject", "curl_p_holm"].isna()).all()


def test_3d_curl_vector_is_tested_jointly():
    from statsmodels.stats.multivariate import test_mvmean

    rng = np.random.default_rng(5)
    vec = rng.normal(0, 1, (6, 3)) + [0.5, 0.0, -0.5]
    t = pd.DataFrame({"file": [f"r{i}" for i in range(6)], "subject": [f"S{i}" for i in range(6)],
                      "condition": "A", "Kxx": 300.0, "Kzz": 250.0, "curl_x": vec[:, 0], "curl_y": vec[:, 1],
                      "curl_z": vec[:, 2], "antisym_ratio": 0.01, "error": None})
    row = group_statistics(t).iloc[0]
    ref = test_mvmean(vec, mean_null=np.zeros(3))
    assert row["curl_test"] == "hotelling" and row["curl_df"] == 3
    assert row["curl_stat"] == pytest.approx(ref.statistic, rel=1e-10)
    assert row["curl_t_p"] == pytest.approx(ref.pvalue, rel=1e-10) and row["curl_p"] == row["curl_t_p"]
    assert row["curl_z_mean"] == pytest.approx(vec[:, 2].mean())
    few = group_statistics(t.iloc[:3]).iloc[0]
    assert math.isnan(few["curl_p"]) and "needs more than 3 subjects" in few["notes"]


def test_one_sample_t_size_over_null_studies():
    """200 seeded null studies (curl truly 0; 6 subjects, per-subject curls N(0, 3^2) N/m), all in one table as
    200 conditions: the one-sample t on per-subject means rejects at 0.05 about 5 % of the time."""
    rng = np.random.default_rng(20261214)
    n_studies, n_subjects = 200, 6
    curls = rng.normal(0.0, 3.0, n_studies * n_subjects)
    subjects = [f"S{s}" for _ in range(n_studies) for s in range(n_subjects)]
    conditions = [f"study{i:03d}" for i in range(n_studies) for _ in range(n_subjects)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        g = group_statistics(_table(curls, subjects, conditions))
    p = g.loc[g["level"] == "condition", "curl_t_p"].to_numpy()
    assert len(p) == n_studies and np.isfinite(p).all()
    rate = float((p < 0.05).mean())
    assert 0.025 <= rate <= 0.08, rate


def test_statsmodels_loads_only_when_groups_are_computed():
    probe = "import sys, reports.groups, reports.batch; print('statsmodels' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_mixedlm_size_over_null_studies():
    """200 seeded null studies with repeated recordings (curl truly 0; 5 subjects x 3 recordings; a subject's
    own curl N(0, 3^2) plus each recording's N(0, 3^2) N/m), as 200 conditions of one table: the condition's
    curl_p (the MixedLM's where it converged, else the t's) rejects at 0.05 about 5 % of the time. The bound
    fails the plausible wrong formulas on the same studies: statsmodels' own normal p of the intercept's z
    (measured 0.11; this p: 0.045) and a t over the recordings as if they were independent."""
    from statsmodels.regression.mixed_linear_model import MixedLM  # noqa: F401 (loaded before the timing)

    rng = np.random.default_rng(20261215)
    n_studies, n_subjects, n_rep = 200, 5, 3
    curls = (np.repeat(rng.normal(0.0, 3.0, n_studies * n_subjects), n_rep)
             + rng.normal(0.0, 3.0, n_studies * n_subjects * n_rep))
    subjects = [f"S{s}" for _ in range(n_studies) for s in range(n_subjects) for _ in range(n_rep)]
    conditions = [f"study{i:03d}" for i in range(n_studies) for _ in range(n_subjects * n_rep)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        g = group_statistics(_table(curls, subjects, conditions))
    rows = g[g["level"] == "condition"]
    assert len(rows) == n_studies and np.isfinite(rows["curl_p"].to_numpy(dtype=float)).all()
    mixed = rows["curl_test"].to_numpy() == "mixedlm"
    assert mixed.mean() > 0.8  # the mixed model, not the t fallback, is what is measured
    rate = float((rows["curl_p"].to_numpy(dtype=float) < 0.05).mean())
    assert 0.025 <= rate <= 0.08, rate
    # the same intercepts' z on the normal distribution (statsmodels' pvalues): anti-conservative
    p_mixed = rows.loc[mixed, "curl_mixedlm_p"].to_numpy(dtype=float)
    z = stats.t.isf(p_mixed / 2, n_subjects - 1)
    normal_rate = float((2 * stats.norm.sf(z) < 0.05).mean())
    naive = [stats.ttest_1samp(c, 0.0).pvalue for c in curls.reshape(n_studies, -1)]
    naive_rate = float((np.array(naive) < 0.05).mean())
    assert normal_rate > 0.08 and naive_rate > 0.08, (normal_rate, naive_rate)
