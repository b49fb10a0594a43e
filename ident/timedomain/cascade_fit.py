"""The cascade's result (`CascadeFit`: the pathways' matrices, their curls, the JSON and the summary) and the
choice of the reflex's terms (`select_terms`), beside the fit itself (`ident.timedomain.cascade`)."""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from protocols.errors import DataWarning
from protocols.recording import AXES

from ..inference import curl_test, fit_json, format_p
from ..stiffness import CURL_CONTRASTS, Stiffness
from ..text import entry_names, units_of, vector_text

__all__ = ["CascadeFit", "curl_source", "select_terms", "block_wald", "SELECTION_ALPHA", "PROFILE_LL_UNITS"]

#: Level of the test that adds the second reflex term under ``reflex_terms='auto'``: its false-addition rate.
SELECTION_ALPHA = 0.01
#: Delays whose profile log-likelihood is within this of the maximum are all plausible: when they are not one
#: run of delays around the maximum, or reach an end of the searched range, the delay is not determined.
PROFILE_LL_UNITS = 2.0


def curl_source(intrinsic_p: float, reflex_p: float, alpha: float = 0.05, total_p: float | None = None) -> str:
    """'reflex', 'intrinsic', 'both' or 'none': which pathways' curls are significant at `alpha`; 'undetermined'
    when the total K's curl is (`total_p` < alpha) but neither pathway's is: the data show a curl and cannot
    say where it comes from."""
    i, r = bool(intrinsic_p < alpha), bool(reflex_p < alpha)
    if not (i or r) and total_p is not None and total_p < alpha:
        return "undetermined"
    return {(False, True): "reflex", (True, False): "intrinsic", (True, True): "both"}.get((i, r), "none")


@dataclass(frozen=True, eq=False)
class CascadeFit:
    """Result of `fit_cascade`.

    ``params`` (p, d) are the coefficients of the columns named in ``columns`` for each force component
    (Fx, Fy, ...); ``cov`` (dp, dp) their HAC covariance (Fx's p, then Fy's...). K_i, B_i, M, K_r, B_r are
    the pathways' d x d matrices (row i: force i), each with a standard error.
    """

    params: NDArray[np.float64]
    cov: NDArray[np.float64]
    columns: tuple[str, ...]
    delay: float
    delay_ci: tuple[float, float]
    delay_given: bool
    profile: tuple[NDArray[np.float64], NDArray[np.float64]]  # (delays s, log-likelihood)
    nonlinearity: str
    vaf: dict[str, float]
    df: float
    cutoff: float
    n_samples: int
    instrument: str
    source: str
    cov_type: str
    reflex_to_endpoint: NDArray[np.float64] | None = None  # rectify: J^-1, the map of endpoint to joint velocity
    rate: float = 1000.0  # the recording's sampling rate, Hz
    metadata: dict[str, Any] = field(default_factory=dict)
    reflex_dynamics: str = "static"  # or 'lowpass': the reflex through a profiled second-order low-pass
    reflex_lowpass: dict[str, float] | None = None  # lowpass: corner_hz, damping and their SEs
    split_correlation: float = float("nan")  # the largest |correlation| of an intrinsic and a reflex coefficient
    split_se_ratio: float = float("nan")  # K_i's SE over the intrinsic-only design's (the largest over entries)
    split_relative_se: float = float("nan")  # K_i's largest SE over ||K||_F / d (SPLIT_RELATIVE_SE_MAX)
    delay_determined: bool = True  # False: the profile is flat, has several maxima or peaks at a range's end
    terms: tuple[str, ...] = ("position", "velocity")  # the reflex terms fitted
    selection: tuple[dict[str, Any], ...] = ()  # reflex_terms='auto': each decision, its statistic and p
    profile_loglik: float = float("nan")  # the profile log-likelihood at the fitted delay (and low-pass shape)

    method = "cascade"

    @property
    def dof(self) -> int:
        return int(self.params.shape[1])

    def _block(self, names: tuple[str, ...]) -> tuple[NDArray, NDArray, list[int]]:
        j = [self.columns.index(n) for n in names]
        est = -self.params[j].T
        p = len(self.columns)
        se = np.sqrt(np.clip(np.diag(self.cov), 0, None)).reshape(self.dof, p)[:, j]
        return est, se, j

    def _mat(self, kind: str) -> tuple[NDArray, NDArray, NDArray]:
        """Estimate, SE and the (d^2, dp) selector of vec (row-major) of one matrix."""
        p, d = len(self.columns), self.dof
        names = _pathway_columns(d)[kind]
        if not set(names) <= set(self.columns):  # the low-pass reflex has no delayed-displacement term: K_r = 0
            return np.zeros((d, d)), np.zeros((d, d)), np.zeros((d * d, d * p))
        est, se, j = self._block(names)
        sel = np.zeros((d * d, d * p))
        for r in range(d):
            for c in range(d):
                sel[d * r + c, r * p + j[c]] = -1.0
        if kind == "B_r" and self.reflex_to_endpoint is not None:  # C (force per joint velocity) -> -C J^-1
            conv = self.reflex_to_endpoint
            est = est @ conv
            sel = np.kron(np.eye(d), conv.T) @ sel
            se = np.sqrt(np.clip(np.diag(sel @ self.cov @ sel.T), 0, None)).reshape(d, d)
        return est, se, sel

    def matrix(self, kind: str) -> NDArray[np.float64]:
        return self._mat(kind)[0]

    def matrix_se(self, kind: str) -> NDArray[np.float64]:
        return self._mat(kind)[1]

    @property
    def K(self) -> NDArray[np.float64]:
        """The low-frequency stiffness, intrinsic plus reflex."""
        return self.matrix("K_i") + self.matrix("K_r")

    @property
    def K_se(self) -> NDArray[np.float64]:
        sel = self._mat("K_i")[2] + self._mat("K_r")[2]
        return np.sqrt(np.clip(np.diag(sel @ self.cov @ sel.T), 0, None)).reshape(self.dof, self.dof)

    def curl_of(self, which: str, alpha: float = 0.05) -> dict[str, Any]:
        """Curl, SE, p and CI of 'intrinsic', 'reflex' or 'total' K: numbers in the plane; in space the curl
        vector, its SEs, the joint test's p and one CI per component; for one coordinate all None."""
        if self.dof == 1:
            return {"curl": None, "curl_se": None, "curl_p": None, "curl_ci": None}
        sel = {"intrinsic": self._mat("K_i")[2], "reflex": self._mat("K_r")[2],
               "total": self._mat("K_i")[2] + self._mat("K_r")[2]}[which]
        c = CURL_CONTRASTS[self.dof] @ sel  # (q, dp) on vec params, column by column
        curl = c @ self.params.T.reshape(-1)
        cov = c @ self.cov @ c.T
        p, ci = curl_test(float(curl[0]) if self.dof == 2 else curl, cov, self.df, alpha)
        se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        if self.dof == 2:
            return {"curl": float(curl[0]), "curl_se": float(se[0]), "curl_p": p, "curl_ci": list(ci)}
        return {"curl": curl.tolist(), "curl_se": se.tolist(), "curl_p": p, "curl_ci": np.asarray(ci).tolist()}

    @property
    def stiffness(self) -> Stiffness:
        return Stiffness(self.K)

    @property
    def curl_se(self):
        se = self.curl_of("total")["curl_se"]
        return se if se is None or self.dof == 2 else np.asarray(se)

    def curl_test(self, alpha: float = 0.05):
        c = self.curl_of("total", alpha)
        if self.dof == 1:
            return None, None
        return c["curl_p"], (tuple(c["curl_ci"]) if self.dof == 2 else np.asarray(c["curl_ci"]))

    def _pathway(self, kind: str, alpha: float) -> dict[str, Any]:
        k_name, b_name = ("K_i", "B_i") if kind == "intrinsic" else ("K_r", "B_r")
        K, K_se, _ = self._mat(k_name)
        B, B_se, _ = self._mat(b_name)
        out = {"K": K.tolist(), "K_se": K_se.tolist(), "B": B.tolist(), "B_se": B_se.tolist()}
        if kind == "intrinsic":
            M, M_se, _ = self._mat("M")
            out.update(M=M.tolist(), M_se=M_se.tolist())
        else:
            out.update(delay_s=self.delay, delay_ci_s=list(self.delay_ci), delay_given=self.delay_given,
                       delay_determined=self.delay_determined,
                       delay_profile={"delay_s": self.profile[0].tolist(), "loglik": self.profile[1].tolist()})
        if self.dof > 1:
            out.update(self.curl_of(kind, alpha))
        out["antisym_ratio"] = Stiffness(K).antisym_ratio
        if kind == "reflex":
            out["nonlinearity"] = self.nonlinearity
            out["dynamics"] = self.reflex_dynamics
            out["terms"] = list(self.terms)
            out["selection"] = [dict(s_) for s_ in self.selection]
            if self.reflex_lowpass is not None:
                out["lowpass"] = dict(self.reflex_lowpass)
        return out

    def to_dict(self, *, alpha: float = 0.05, min_ratio: float = 0.05) -> dict[str, Any]:
        total = self.curl_of("total", alpha)
        out = fit_json(method=self.method, n_epochs=0, stiffness=self.stiffness, K_se=self.K_se,
                       curl_se=total["curl_se"], curl_p=total["curl_p"], curl_ci=total["curl_ci"], alpha=alpha,
                       min_ratio=min_ratio, source=self.source,
                       B=self.matrix("B_i") + self.matrix("B_r"), M=self.matrix("M"),
                       coordinates=self.metadata.get("coordinates", "endpoint"))
        intrinsic, reflex = self._pathway("intrinsic", alpha), self._pathway("reflex", alpha)
        extra = {}
        if self.dof > 1:
            extra["curl_df"] = self.df
            extra["curl_source"] = (curl_source(intrinsic["curl_p"], reflex["curl_p"], alpha, total["curl_p"])
                                    if out["heteronymous_feedback"] else "none")
        else:
            extra["df"] = self.df
        return {**out, "M_se": self._mat("M")[1].tolist(), **extra, "intrinsic": intrinsic,
                "reflex": reflex, "vaf": dict(self.vaf), "cov_type": self.cov_type,
                "instrument": self.instrument, "cutoff_hz": self.cutoff, "n_samples": self.n_samples,
                "delay_profile": {"delay_s": self.profile[0].tolist(), "loglik": self.profile[1].tolist()},
                "split_correlation": self.split_correlation, "split_se_ratio": self.split_se_ratio,
                "split_relative_se": self.split_relative_se,
                "variant": self.nonlinearity}

    def summary(self, *, alpha: float = 0.05, min_ratio: float = 0.05) -> str:
        d = self.to_dict(alpha=alpha, min_ratio=min_ratio)
        i, r = d["intrinsic"], d["reflex"]
        u = units_of(self.metadata)
        ms = 1e3 * self.delay
        lo, hi = (1e3 * x for x in self.delay_ci)
        lines = [f"springlike cascade fit ({self.nonlinearity} reflex): {self.source}",
                 f"{self.n_samples} samples at a {self.cutoff:g} Hz cutoff; reflex delay {ms:.0f} ms "
                 f"({'given' if self.delay_given else f'profile likelihood, 95 % CI {lo:.0f}-{hi:.0f} ms'}); "
                 f"{self.cov_type}", _terms_text(r["terms"], r["selection"]), ""]
        names = entry_names(self.dof)
        for name, K, se in (("intrinsic", np.array(i["K"]), np.array(i["K_se"])),
                            ("reflex", np.array(r["K"]), np.array(r["K_se"])), ("total", self.K, self.K_se)):
            lines.append(f"{name:9s} K ({u['K']}): " + "   ".join(
                f"{lab} {K[m, n]:8.2f} +/- {se[m, n]:.2f}" for lab, m, n in names))
        if self.dof == 1:
            for name, path_ in (("intrinsic", i), ("reflex", r)):
                lines.append(f"{name:9s} B ({u['B']}): {path_['B'][0][0]:8.3f} +/- {path_['B_se'][0][0]:.3f}")
            lines.append(f"intrinsic M ({u['M']}): {i['M'][0][0]:8.4f} +/- {i['M_se'][0][0]:.4f}")
        if self.reflex_lowpass is not None:
            lp = self.reflex_lowpass
            lines.append(f"reflex    low-pass: corner {lp['corner_hz']:.2f} +/- {lp['corner_se_hz']:.2f} Hz, "
                         f"damping {lp['damping']:.2f} +/- {lp['damping_se']:.2f} (B is the pathway's gain)")
        lines += ["", f"VAF: total {self.vaf['total']:.1f} %, intrinsic pathway {self.vaf['intrinsic']:.1f} %, "
                      f"reflex pathway {self.vaf['reflex']:.1f} %; the intrinsic-only model "
                      f"{self.vaf.get('intrinsic_only', float('nan')):.1f} %"]
        if self.dof == 1:
            return "\n".join(lines)
        where = {"reflex": "all in the reflex pathway", "intrinsic": "in the intrinsic pathway, not the reflex",
                 "both": "in both pathways",
                 "none": "not attributed to a pathway (the total curl is not flagged as heteronymous feedback)",
                 "undetermined": "significant in the total K but in neither pathway: the data cannot say which"}[d["curl_source"]]
        shown = (lambda c, s_: f"{c:.1f} +/- {s_:.1f}") if self.dof == 2 else (
            lambda c, s_: f"{vector_text(c, '.1f')} +/- {vector_text(s_, '.1f')}")
        lines.append("")
        lines.append(f"curl {shown(d['curl'], d['curl_se'])} {u['K']} ({format_p(d['curl_p'])}), {where} "
                     f"(delay {ms:.0f} ms); intrinsic curl {shown(i['curl'], i['curl_se'])} {u['K']} "
                     f"({format_p(i['curl_p'])}), reflex curl {shown(r['curl'], r['curl_se'])} {u['K']} "
                     f"({format_p(r['curl_p'])})")
        lines.append("heteronymous feedback: " + ("YES" if d["heteronymous_feedback"] else "no")
                     + f" (alpha {alpha:g}, ||Ka||/||Ks|| >= {min_ratio:g})")
        return "\n".join(lines)


def _terms_text(terms: list[str], selection: list[dict[str, Any]]) -> str:
    """The summary's line on the reflex terms, from the JSON's reflex.terms and reflex.selection."""
    named = {"position": "position (K_r)", "velocity": "velocity (B_r)"}
    kept = " and ".join(named[t_] for t_ in terms)
    if not selection:
        return f"reflex terms: {kept} (given)"
    ll, test, final = selection
    return (f"reflex terms: {kept}, chosen by the data: {final['why']} (log-likelihood position - velocity "
            f"{ll['value']:+.1f}; {test['decision']}: {test['statistic']} = {test['value']:.2f}, "
            f"{format_p(test['p'])}, alpha {test['alpha']:g})")


def _pathway_columns(d: int) -> dict[str, tuple[str, ...]]:
    """The design's column names of each pathway's matrix, for d coordinates."""
    axes = AXES[:d]
    return {"K_i": tuple(f"d{a}" for a in axes), "B_i": tuple(f"v{a}" for a in axes),
            "M": tuple(f"a{a}" for a in axes), "K_r": tuple(f"rd{a}" for a in axes),
            "B_r": tuple(f"rv{k + 1}" for k in range(d))}


def block_wald(fit: CascadeFit, names: tuple[str, ...]) -> dict[str, Any]:
    """The HAC Wald test that the coefficients of the columns `names` are zero in every force row of `fit`:
    F = W / q against F(q, df), W = c^T V^-1 c with the fit's covariance (the delay's uncertainty included)."""
    p = len(fit.columns)
    rows = [r * p + fit.columns.index(n_) for r in range(fit.dof) for n_ in names]
    c = fit.params.T.reshape(-1)[rows]
    w = float(c @ np.linalg.pinv(fit.cov[np.ix_(rows, rows)]) @ c)
    q = len(rows)
    return {"F": w / q, "df": [q, float(fit.df)], "p": float(stats.f.sf(w / q, q, fit.df))}


def select_terms(fit_with, alpha: float = SELECTION_ALPHA) -> CascadeFit:
    """Choose the static reflex's terms: `fit_with(terms[, delay])` fits 'position', 'velocity' or 'both'
    (at the given delay, s, else at the fit's own).

    1. Position or velocity: the single-term fit of the larger profile log-likelihood (each at its own
       profiled delay; they have as many coefficients).
    2. The other term is added when its HAC Wald test rejects at `alpha` in the two-term fit at the chosen
       single term's delay (a test given the delay: under the single-term truth that delay is consistent;
       with the delay free as well, the two terms and the delay trade against one another and the test
       rejected 30 % of 40 short records of a position-only reflex at 0.01, against 2 of 40 at the delay).
       When it does not reject and the single terms' likelihoods are within `PROFILE_LL_UNITS`, the data
       cannot tell the two apart and both are kept (their SEs then carry the ambiguity).

    Each fit's warnings are held back and those of the fit returned are issued. The decisions, their
    statistics and p-values are in the result's ``selection`` (the JSON's ``reflex.selection``).
    """
    said = {}

    def quiet(key, *args):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            fit = fit_with(*args)
        said[key] = caught
        return fit

    fits = {k: quiet(k, k) for k in ("position", "velocity")}
    ll = {k: fits[k].profile_loglik for k in ("position", "velocity")}
    single = "position" if ll["position"] >= ll["velocity"] else "velocity"
    other = "velocity" if single == "position" else "position"
    at = fits[single].delay
    tested = quiet("test", "both", at)
    names = _pathway_columns(tested.dof)["K_r"] if other == "position" else tuple(
        c for c in tested.columns if c.startswith("rv"))
    test = block_wald(tested, names)
    gap = abs(ll["position"] - ll["velocity"])
    added = test["p"] < alpha
    lost = not fits[single].delay_determined  # the single term's fit could not fix its delay: nor the terms
    chosen = "both" if added or lost or gap < PROFILE_LL_UNITS else single
    if chosen == "both" and fits[single].delay_given:  # the tested fit is the two-term fit at that delay
        fits["both"], said["both"] = tested, said["test"]
    elif chosen == "both":  # with the delay profiled again
        fits["both"] = quiet("both", "both")
    why = (f"{other} added (p < {alpha:g})" if added else
           f"both kept: the {single} fit's delay is not determined, so neither are the terms" if lost else
           f"both kept: the single terms' likelihoods are within {PROFILE_LL_UNITS:g} units" if chosen == "both"
           else f"{single} alone")
    selection = ({"decision": "position or velocity", "statistic": "profile log-likelihood, position - velocity",
                  "value": ll["position"] - ll["velocity"], "chosen": single},
                 {"decision": f"add {other}", "statistic": f"HAC Wald F({test['df'][0]}, {test['df'][1]:.0f}) "
                  f"at the {single} fit's delay {1e3 * at:.1f} ms", "value": test["F"], "p": test["p"],
                  "alpha": alpha, "added": bool(added)},
                 {"decision": "terms", "chosen": chosen, "why": why})
    for w in said[chosen]:
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    if lost and not any("not determined" in str(w.message) for w in said[chosen]):
        warnings.warn(f"{fits[single].source}: the reflex's terms are not determined: the {single}-only fit's "
                      f"delay is not ({1e3 * at:.0f} ms), so both terms are kept; give --reflex-terms and "
                      "--reflex-delay if they are known, or use a wider perturbation bandwidth",
                      DataWarning, stacklevel=3)
    return dataclasses.replace(fits[chosen], selection=selection)
