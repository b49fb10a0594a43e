"""Exact small-sample reference of the CR2 t statistic under the working model (Imhof 1961).

The static fit's contrast c^T vec K (an entry of K, or the curl) has the error
l^T eps, and its CR2 variance (`ident.robust`) is the quadratic form eps^T Q eps,
both in the stacked epoch errors eps (2n) of the (weighted) regression:

    l_i = -u_i,         u_i,r = d_i^T C c_r,
    Q = B^T B,          B[i, 2j:2j+2] = R_ij a_i^T,  a_i = A_i^T u_i,

R = I - P (the residuals are e = R eps on each force row, and R is idempotent,
so e^T Q e = eps^T Q eps). With eps = L z, L L^T = Omega (block-diagonal, the
working model's epoch covariances) and z standard normal, the statistic is

    T = (delta + a^T z) / sqrt(z^T G z),   a = L^T l,  G = L^T Q L,

when the true contrast is delta away from the tested value.

Under H0 (delta = 0), P(|T| > q) = P(z^T (a a^T - q^2 G) z > 0) exactly, a
quadratic form in Gaussian variables whose distribution follows from its
characteristic function by Gil-Pelaez inversion (Imhof 1961): the test's
p-value at |T| = q, and, as a root in q, the CI's critical value. With
G = V diag(g) V^T (once per contrast) and y = V^T z the form is
(a~^T y)^2 - q^2 sum g_k y_k^2, diagonal plus rank one, so its characteristic
function needs no eigendecomposition per q: with m_k = 1 + 2 i s q^2 g_k and
h(s) = sum a~_k^2 / m_k (the matrix determinant lemma),

    log phi(s) = -1/2 sum log m_k - 1/2 log(1 - 2 i s h),

and P(form > 0) = 1/2 + (1/pi) int_0^inf Im phi(s) / s ds. The rank-one
factor's phase stays in (-pi, 0] (the eigenvalues of a positive rank-one
update interlace), so the principal logarithm is continuous. After s = exp(tau)
the integrand is smooth and decays exponentially at both ends, and the
trapezoidal rule on a uniform tau grid (step `_STEP`) converges geometrically:
within 1e-7 of t's tail in the tests.

Under the alternative the characteristic function gains the factor
exp(i s delta^2), which oscillates faster than that grid resolves once the
denominator has many degrees of freedom. The power (`ExactReference.power`,
the design tool's) instead conditions on everything but the numerator's
direction: given y_perp, the event is a quadratic inequality in one standard
normal, solved exactly, and its mean over seeded draws of y_perp is smooth in
delta (Rao-Blackwellised Monte Carlo; within 0.002 of noncentral t).

Bell-McCaffrey's t reference at the Satterthwaite df of eps^T Q eps is right for
the variance, but not for the ratio: when a few epochs' gain variability
dominates both the contrast and its variance, T is a self-normalised sum with
lighter tails than that t (Efron 1969), and the test was conservative (size
0.018-0.040 at 8-40 epochs and stiffness CV 0.03-0.1). The exact reference is
the distribution of T itself under the fitted working model.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import special

from .inference import t_sf
from .robust import _adjustments, _per_epoch, _sym_power, _weighted

__all__ = ["ExactReference", "ratio_tail", "ratio_tails", "P_FLOOR"]

_STEP = 0.2
POWER_DRAWS = 20_000
P_FLOOR = 1e-6
POWER_SEED = 20261217
_DECAY = float(np.log(1e11))  # the bound on |phi| where the integral stops


def ratio_tail(g: NDArray, a: NDArray, q: float) -> float:
    """P((a^T y)^2 > q^2 sum_k g_k y_k^2) for independent standard normal y_k and g_k >= 0 (`ratio_tails` of
    one form)."""
    return float(ratio_tails(np.asarray(g, dtype=float)[None], np.asarray(a, dtype=float)[None], [q])[0])


def ratio_tails(g: NDArray, a: NDArray, q: NDArray) -> NDArray:
    """`ratio_tail` of many forms at once: row r of g, a (r, k) (zero-padded: a zero g_k with a zero a_k adds
    nothing) at q[r], each on its own grid (module docstring), the rows in one array (a call per form cost
    0.26 ms, nearly all of it numpy's per-call overhead)."""
    g = np.clip(np.atleast_2d(np.asarray(g, dtype=float)), 0.0, None)
    a2 = np.atleast_2d(np.asarray(a, dtype=float)) ** 2
    q = np.asarray(q, dtype=float).reshape(-1)
    d = (q * q)[:, None] * g
    scale = np.maximum(np.max(d, axis=1, initial=0.0), a2.sum(axis=1))
    empty = scale == 0.0
    scale = np.where(empty, 1.0, scale)
    d, a2 = d / scale[:, None], a2 / scale[:, None]
    # below s0, Im phi(s) = s E[form] + O(s^3): that part of the integral is s0 E[form]. Above, |phi(s)| <=
    # prod over all d_k but the largest of (1 + 4 s^2 d_k^2)^-1/4 (interlacing), which sets where it can stop
    mean = a2.sum(axis=1) - d.sum(axis=1)
    s0 = 1e-4 / (1.0 + np.abs(mean) + np.sqrt(np.sum(d * d, axis=1) + a2.sum(axis=1) ** 2))
    rest = np.sort(d, axis=1)[:, :-1]
    powers = 10.0 ** np.arange(0, 16.01, 0.25)
    bound = -0.25 * np.sum(np.log1p(4.0 * (rest[:, None, :] * powers[None, :, None]) ** 2), axis=2)
    below = bound < -_DECAY
    top = np.where(below.any(axis=1), powers[np.argmax(below, axis=1)], powers[-1])
    lo, hi = np.log(s0), np.log(top)
    # in tau = log s the phase turns at about sum_k x_k / (2 (1 + x_k^2)), x_k = 2 s d_k (at most k / 4): the
    # step keeps it under 1.2 rad, which the trapezoidal rule resolves to about 1e-7 (the tests)
    coarse = 2.0 * np.exp(np.linspace(lo, hi, 64, axis=1))[:, :, None] * d[:, None, :]
    rate = np.max(np.sum(0.5 * coarse / (1.0 + coarse * coarse), axis=2), axis=1) + 1.0
    step = np.minimum(_STEP, 1.2 / rate)
    count = np.ceil((hi + _STEP - lo) / step).astype(int)  # len(np.arange(lo, hi + _STEP, step))
    i = np.arange(int(count.max()))
    valid = i[None, :] < count[:, None]
    tau = lo[:, None] + i[None, :] * step[:, None]
    s = np.exp(np.where(valid, tau, lo[:, None]))
    x = 2.0 * s[:, :, None] * d[:, None, :]  # m_k = 1 + i x_k
    real = -0.25 * np.sum(np.log1p(x * x), axis=2)
    phase = -0.5 * np.sum(np.arctan(x), axis=2)
    r = 1.0 - 2j * s * np.sum(a2[:, None, :] * (1.0 - 1j * x) / (1.0 + x * x), axis=2)
    integrand = np.where(valid, np.exp(real + 1j * phase - 0.5 * np.log(r)).imag, 0.0)
    ends = (i[None, :] == 0) | (i[None, :] == count[:, None] - 1)
    integral = step * np.sum(np.where(ends, 0.5, 1.0) * integrand, axis=1)
    val = np.clip(0.5 + (integral + s0 * mean) / np.pi, 0.0, 1.0)
    return np.where(empty, 0.0, val)


def _newton_second(p0: NDArray, q0: NDArray, start: NDArray, nu: NDArray) -> NDArray:
    """The secant's second point in log q: a Newton step from p0 = log(start), where log sf - log alpha is q0, on
    the starting t's own tail slope d log sf / d log q = -q pdf / sf (the exact tail is near that t's, so the
    secant starts close: a tail evaluation fewer than from p0 - 0.05, which it falls back to)."""
    with np.errstate(all="ignore"):
        slope = -start * _t_pdf(start, nu) / t_sf(start, nu)
        p1 = np.where(np.isfinite(slope) & (slope < 0) & np.isfinite(q0), p0 - q0 / slope, p0 - 0.05)
    return np.where(np.abs(p1 - p0) > 1e-12, p1, p0 - 0.05)


def _t_pdf(q: NDArray, nu: NDArray) -> NDArray:
    """Student's t density at q for df nu (inf: the normal's)."""
    finite = np.isfinite(nu)
    v = np.where(finite, nu, 1.0)
    log_t = (special.gammaln((v + 1) / 2) - special.gammaln(v / 2) - 0.5 * np.log(v * np.pi)
             - (v + 1) / 2 * np.log1p(q * q / v))
    return np.where(finite, np.exp(log_t), np.exp(-0.5 * q * q) / np.sqrt(2 * np.pi))


def _outside_probability(lead: float, half: NDArray, const: NDArray) -> NDArray:
    """P(lead w^2 + 2 half w + const > 0) for w standard normal, elementwise over `half` and `const`."""
    disc = half * half - lead * const
    root = np.sqrt(np.clip(disc, 0.0, None))
    if lead == 0.0:  # linear in w
        with np.errstate(divide="ignore", invalid="ignore"):
            p = special.ndtr(np.where(half != 0, const / (2.0 * np.abs(half)), np.where(const > 0, np.inf, -np.inf)))
        return p
    # the roots, from the stable formula: r1 r2 = const / lead
    big = -(half + np.copysign(root, half))
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = np.where(big != 0, big / lead, 0.0)
        r2 = np.where(big != 0, const / big, 0.0)
    lo, hi = np.minimum(r1, r2), np.maximum(r1, r2)
    between = special.ndtr(hi) - special.ndtr(lo)
    if lead > 0:
        return np.where(disc > 0, 1.0 - between, 1.0)
    return np.where(disc > 0, between, 0.0)


class ExactReference:
    """Null and alternative distributions of the CR2 t statistics of `contrasts` (rows of vec K) under the
    working covariances `omega` ((n, d, d), or (d, d) common to all epochs), with the fixed epoch weights `w`.

    ``sf(j, t)`` is the two-sided p-value P(|T_j| > |t|), ``critical(j, alpha)``
    the q with P(|T_j| > q) = alpha, and ``power(j, delta, alpha)`` the
    probability that |T_j| exceeds that q when the contrast is off by `delta`
    (in the units of the contrast).
    """

    def __init__(self, d: NDArray, contrasts: NDArray, omega: NDArray, w: NDArray | None = None, *,
                 start_df: NDArray | None = None):
        _, dw, c = _weighted(np.asarray(d, dtype=float), w)
        n, dof = dw.shape
        omega = np.asarray(omega, dtype=float)
        resid_maker, adj = _adjustments(dw, c, omega, dof)
        root = _sym_power(_per_epoch(omega, n), 0.5)  # symmetric roots: any L with L L^T = Omega serves
        cs = np.atleast_2d(np.asarray(contrasts, dtype=float)).reshape(-1, dof, dof)
        # every contrast at once: their SVDs in one stacked call (a call per contrast was most of the cost)
        u = np.einsum("ij,crj->cir", dw @ c, cs)  # (contrasts, n, d): u_i,r = d~_i^T C c_r
        ell = -np.einsum("irs,cis->cir", root, u).reshape(cs.shape[0], n * dof)  # a = L^T l
        a_i = np.einsum("isr,cis->cir", adj, u)
        h = (resid_maker[None, :, :, None] * np.einsum("cir,jrs->cijs", a_i, root)).reshape(cs.shape[0], n, dof * n)
        # G = H^T H = V diag(sv^2) V^T (H = B L); a's part outside V's span is a direction of G-eigenvalue 0
        _, svs, vts = np.linalg.svd(h, full_matrices=False)
        forms = []
        for sv, vt, el in zip(svs, vts, ell):
            keep = sv > 1e-12 * max(sv[0], np.finfo(float).tiny)
            coef = vt[keep] @ el
            rest = float(np.sqrt(max(el @ el - coef @ coef, 0.0)))
            forms.append((np.append(sv[keep] ** 2, 0.0), np.append(coef, rest)))
        self._setup(forms, start_df)

    def _setup(self, forms, start_df) -> None:
        self._forms = [(np.asarray(g, dtype=float), np.asarray(a, dtype=float)) for g, a in forms]
        # where the critical values' search starts: t at these df (Bell-McCaffrey's), else near z
        self._start_df = None if start_df is None else np.atleast_1d(np.asarray(start_df, dtype=float))
        self._critical_cache: dict = {}
        self._draw_cache: dict = {}

    def sf(self, j: int, t: float) -> float:
        """Two-sided p-value of |T_j| = |t| under H0; below `P_FLOOR` it is `P_FLOOR`, an upper bound (the
        inversion's absolute accuracy is about 5e-8, so smaller tails are not resolved)."""
        g, a = self._forms[j]
        return max(ratio_tail(g, a, abs(t)), P_FLOOR)

    def _critical_uncached(self, j: int, alpha: float) -> float:
        # secant in (log q, log sf), nearly linear for t-like tails, from the normal quantile; brentq if it strays
        target = np.log(alpha)
        f = lambda x: np.log(max(self.sf(j, np.exp(x)), 1e-300)) - target  # noqa: E731
        start, nu = self._starts([j], alpha)
        x0 = float(np.log(start[0]))
        x1 = float(_newton_second(np.array([x0]), np.array([f(x0)]), start, nu)[0])
        try:
            from scipy import optimize  # loaded when an interval is inverted

            sol = optimize.root_scalar(f, x0=x0, x1=x1, method="secant", xtol=1e-6, maxiter=30)
            if sol.converged and np.isfinite(sol.root):
                return float(np.exp(sol.root))
        except (ValueError, OverflowError, FloatingPointError):
            pass
        lo, hi = 0.0, float(-special.ndtri(alpha / 2.0))
        while self.sf(j, hi) > alpha:
            lo, hi = hi, 2.0 * hi
            if hi > 1e6:
                return float("inf")
        from scipy import optimize

        return float(optimize.brentq(lambda q: self.sf(j, q) - alpha, lo, hi, xtol=1e-10, rtol=1e-12))

    @classmethod
    def from_forms(cls, forms, start_df=None) -> "ExactReference":
        """A reference from the forms (g, a~) of each contrast directly: T = a~^T y / sqrt(sum g_k y_k^2)."""
        ref = cls.__new__(cls)
        ref._setup(forms, start_df)
        return ref

    def critical(self, j: int, alpha: float = 0.05) -> float:
        """q with P(|T_j| > q) = alpha under H0: the (1 - alpha) CI is estimate -/+ q SE."""
        return float(self.critical_many([j], alpha)[0])

    def critical_many(self, js, alpha: float = 0.05) -> NDArray:
        """`critical` of several contrasts, found together: the secant steps of all of them in one batched
        evaluation of the tails (`ratio_tails`), in (log q, log sf) from Bell-McCaffrey's t (or near z), to
        1e-6 in log q; a contrast the secant does not settle is inverted alone (`_critical_uncached`)."""
        alpha = float(alpha)
        js = [int(j) for j in js]
        todo = [j for j in dict.fromkeys(js) if (j, alpha) not in self._critical_cache]
        if todo:
            for j, q in zip(todo, self._critical_batch(todo, alpha)):
                self._critical_cache[(j, alpha)] = q if np.isfinite(q) else self._critical_uncached(j, alpha)
        return np.array([self._critical_cache[(j, alpha)] for j in js])

    def _starts(self, js: list[int], alpha: float) -> tuple[NDArray, NDArray]:
        """Where the secants start, and the t df of that start: t at Bell-McCaffrey's df where it is given,
        else 1.2 times the normal's point (df inf)."""
        start = np.full(len(js), 1.2 * float(-special.ndtri(alpha / 2.0)))
        nu = np.full(len(js), np.inf)
        if self._start_df is not None:
            df = self._start_df[js]
            ok = np.isfinite(df) & (df > 0)
            start[ok] = -special.stdtrit(df[ok], alpha / 2.0)
            nu[ok] = df[ok]
        return start, nu

    def _critical_batch(self, js: list[int], alpha: float, xtol: float = 1e-6, maxiter: int = 30) -> NDArray:
        """The secant of `_critical_uncached` (scipy's, in lockstep over `js`); nan where it does not converge."""
        width = max(self._forms[j][0].size for j in js)
        g = np.zeros((len(js), width))
        a = np.zeros((len(js), width))
        for row, j in enumerate(js):
            g[row, : self._forms[j][0].size], a[row, : self._forms[j][1].size] = self._forms[j]
        target = np.log(alpha)

        def f(rows, x):
            sf = np.maximum(ratio_tails(g[rows], a[rows], np.exp(x)), P_FLOOR)
            return np.log(np.maximum(sf, 1e-300)) - target

        start, nu = self._starts(js, alpha)
        p0 = np.log(start)
        every = np.arange(len(js))
        with np.errstate(all="ignore"):
            q0 = f(every, p0)
            p1 = _newton_second(p0, q0, start, nu)
            q1 = f(every, p1)
            swap = np.abs(q1) < np.abs(q0)
            p0, p1 = np.where(swap, p1, p0), np.where(swap, p0, p1)
            q0, q1 = np.where(swap, q1, q0), np.where(swap, q0, q1)
            root = np.full(len(js), np.nan)
            active = np.isfinite(q0) & np.isfinite(q1)
            for _ in range(maxiter):
                if not active.any():
                    break
                big = np.abs(q1) > np.abs(q0)
                p = np.where(big, (-q0 / q1 * p1 + p0) / (1 - q0 / q1), (-q1 / q0 * p0 + p1) / (1 - q1 / q0))
                stuck = active & ((q1 == q0) | ~np.isfinite(p))
                active &= ~stuck
                done = active & (np.abs(p - p1) <= xtol)
                root[done] = p[done]
                active &= ~done
                if not active.any():
                    break
                rows = np.flatnonzero(active)
                p0[rows], q0[rows] = p1[rows], q1[rows]
                p1[rows] = p[rows]
                q1[rows] = f(rows, p1[rows])
                active &= np.isfinite(q1)
        return np.exp(root)

    def power(self, j: int, delta: float, alpha: float = 0.05) -> float:
        """P(|T_j| > critical(j, alpha)) when the contrast is `delta` away from the tested value.

        With w = e^T y the numerator's direction (e = a / |a|) and y_perp the rest,
        independent of w, the event is a quadratic inequality in w given y_perp,
        whose probability is exact (normal CDFs at its roots); its mean over
        `POWER_DRAWS` seeded draws of y_perp (a Rao-Blackwellised Monte Carlo, so
        smooth in delta) is the power. At delta = 0 it is alpha within about 0.002.
        """
        q = self.critical(j, alpha)
        if not np.isfinite(q):
            return 0.0
        norm_a, g_ee, cross, quad = self._draws(int(j))
        lead = norm_a**2 - q * q * g_ee
        p = _outside_probability(lead, delta * norm_a - q * q * cross, delta * delta - q * q * quad)
        return float(np.mean(p))

    def _draws(self, j: int):
        if j not in self._draw_cache:
            g, a = self._forms[j]
            norm_a = float(np.linalg.norm(a))
            e = a / norm_a if norm_a > 0 else np.eye(a.size)[0]
            xi = np.random.default_rng(POWER_SEED).standard_normal((POWER_DRAWS, a.size))
            perp = xi - np.outer(xi @ e, e)
            self._draw_cache[j] = (norm_a, float(e @ (g * e)), perp @ (g * e), np.einsum("nk,k,nk->n", perp, g, perp))
        return self._draw_cache[j]
