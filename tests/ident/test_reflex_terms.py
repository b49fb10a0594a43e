"""Issue 27, item 1: the cascade's reflex terms chosen by the data (`reflex_terms='auto'`, the default).

Records of the cascade's own model (cascade_cases.py), 30 s of Gaussian perturbation to 15 Hz, a 30 ms
reflex, the delay estimated, ten seeds for each truth:

- position only: the issue's subject, K_i [[400, 60], [60, 300]], K_r [[20, 60], [-20, 10]] N/m, no
  reflex viscosity, 2 mm, 0.05 N force noise (fitting B_r as well moved K_i from 403 to 341 N/m);
- velocity only: no K_r, B_r [[3, -1.5], [-1.5, 6]] N s/m;
- both: K_r with a curl of -80 N/m and that B_r.

tests/benchmarks/bench_reflex_terms.py measures the same over 100 records of 60 s per truth (rates and
coverage in docs/validation.md).
"""

import json

import numpy as np
import pytest

from ident import fit_cascade
from ident.timedomain.cascade import SELECTION_ALPHA, block_wald
from protocols import DesignError
from tests.ident.cascade_cases import BR, KI, KR, cascade_recording

pytestmark = pytest.mark.xdist_group("reflex_terms")

KI_ISSUE = np.array([[400.0, 60.0], [60.0, 300.0]])
KR_ISSUE = np.array([[20.0, 60.0], [-20.0, 10.0]])
ZERO = np.zeros((2, 2))
TRUTHS = {"position": (("position",), dict(Ki=KI_ISSUE, Kr=KR_ISSUE, Br=ZERO, rms=0.002, force_rms=0.05)),
          "velocity": (("velocity",), dict(Ki=KI, Kr=ZERO, Br=BR)),
          "both": (("position", "velocity"), dict(Ki=KI, Kr=KR, Br=BR))}


@pytest.fixture(scope="module")
def selected():
    """{truth: [fit, ...]}: ten auto fits per truth."""
    return {name: [fit_cascade(cascade_recording(seed, duration=30.0, **options)) for seed in range(10)]
            for name, (_, options) in TRUTHS.items()}


@pytest.mark.parametrize("truth", list(TRUTHS))
def test_the_data_choose_the_true_terms(selected, truth):
    """At least 9 of 10 records keep exactly the true terms (the benchmark: 0.96-1.00 over 100 at 60 s).
    Choosing by the smaller likelihood, or adding the second term at alpha 0.5, fails this."""
    terms, options = TRUTHS[truth]
    fits = selected[truth]
    assert sum(f.terms == terms for f in fits) >= 9, [f.terms for f in fits]
    for f in fits:
        ll, test, final = f.selection
        assert final["chosen"] == {1: terms[0], 2: "both"}.get(len(f.terms)) or len(f.terms) == 2
        assert test["alpha"] == SELECTION_ALPHA and 0.0 <= test["p"] <= 1.0
        assert (ll["value"] >= 0) == (ll["chosen"] == "position")


@pytest.mark.parametrize("truth", list(TRUTHS))
def test_the_pathways_are_recovered_with_the_terms_chosen(selected, truth):
    """K_i within 5 % and K_r within 10 % of their sizes (||.||_F / 2) in the median record."""
    terms, options = TRUTHS[truth]
    size = lambda m: np.linalg.norm(m) / 2  # noqa: E731
    err_i = [np.abs(f.matrix("K_i") - options["Ki"]).max() / size(options["Ki"]) for f in selected[truth]]
    assert np.median(err_i) < 0.05, err_i
    if "position" in terms:
        err_r = [np.abs(f.matrix("K_r") - options["Kr"]).max() / size(options["Kr"]) for f in selected[truth]]
        assert np.median(err_r) < 0.10, err_r


def test_coverage_holds_with_the_selection_made(selected):
    """z of every K_i and K_r entry over the 30 selected fits (the truth's own terms): RMS within [0.75, 1.3]
    (240 and 160 z's, correlated within a record) and mean within +/- 0.4."""
    zi, zr = [], []
    for truth, fits in selected.items():
        options = TRUTHS[truth][1]
        for f in fits:
            zi.append(((f.matrix("K_i") - options["Ki"]) / f.matrix_se("K_i")).ravel())
            if "position" in f.terms:
                zr.append(((f.matrix("K_r") - options["Kr"]) / f.matrix_se("K_r")).ravel())
    for z in (np.array(zi), np.array(zr)):
        assert 0.75 < np.sqrt(np.mean(z**2)) < 1.3 and abs(z.mean()) < 0.4, (np.sqrt(np.mean(z**2)), z.mean())


def test_given_terms_fit_those_columns_only():
    rec = cascade_recording(0, duration=20.0, Br=ZERO)
    pos, vel, both = (fit_cascade(rec, reflex_terms=t, delay=0.030) for t in ("position", "velocity", "both"))
    assert pos.terms == ("position",) and not any(c.startswith("rv") for c in pos.columns)
    assert vel.terms == ("velocity",) and not any(c.startswith("rd") for c in vel.columns)
    assert np.all(pos.matrix("B_r") == 0) and np.all(vel.matrix("K_r") == 0)
    assert both.terms == ("position", "velocity") and both.selection == ()
    # the Wald test of a block, every force row's coefficients of those columns: K_r is there, B_r is not
    rd, rv = block_wald(both, ("rdx", "rdy")), block_wald(both, ("rv1", "rv2"))
    assert rd["df"][0] == rv["df"][0] == 4 and rd["p"] < 1e-10 and rv["p"] > 0.01
    d = both.to_dict()["reflex"]
    assert d["terms"] == ["position", "velocity"] and d["selection"] == []


def test_the_json_and_summary_name_the_terms_and_the_decisions(tmp_path, capsys):
    from reports import main

    rec = cascade_recording(1, duration=20.0, Br=ZERO)
    path = tmp_path / "rec.csv"
    from protocols import write_recording

    write_recording(rec, path)
    out = tmp_path / "fit.json"
    assert main(["fit", str(path), "--method", "cascade", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    d = json.loads(out.read_text())
    assert d["reflex"]["terms"] == ["position"] and d["options"]["reflex_terms"] is None
    ll, test, final = d["reflex"]["selection"]
    assert final["chosen"] == "position" and test["decision"] == "add velocity" and not test["added"]
    assert "reflex terms: position (K_r), chosen by the data: position alone" in text
    assert f"p = {test['p']:.3g}" in text
    assert main(["fit", str(path), "--method", "cascade", "--reflex-terms", "both", "--json", str(out),
                 "--force"]) == 0
    assert json.loads(out.read_text())["reflex"]["terms"] == ["position", "velocity"]
    assert main(["fit", str(path), "--reflex-terms", "position"]) == 2
    assert "apply to --method cascade only" in capsys.readouterr().err


def test_the_lowpass_reflex_is_a_velocity_pathway():
    rec = cascade_recording(0, duration=20.0)
    with pytest.raises(DesignError, match="velocity pathway"):
        fit_cascade(rec, reflex_dynamics="lowpass", reflex_terms="position")
    with pytest.raises(DesignError, match="reflex_terms"):
        fit_cascade(rec, reflex_terms="stiffness")
