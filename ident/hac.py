"""Heteroskedasticity- and autocorrelation-consistent covariance (Newey & West 1987).

For the multivariate regression Y = X Theta + E (Y and E n x k, X n x p), the
scores are g_t = e_t (x) x_t and

    Cov(vec Theta) = (I_k (x) A) S (I_k (x) A),  A = (X^T X)^-1,
    S = sum_{l=-L..L} w_l Gamma_l,  Gamma_l = sum_t g_t g_{t-l}^T,  w_l = 1 - |l| / (L + 1)

(Bartlett weights, so S is positive semi-definite). vec Theta stacks the
columns of Theta (equation by equation). The default lag is Newey and West's
(1994) rule L = floor(4 (n / 100)^(2/9)).

`hac_auto` is what the dynamic fit uses: the scores are prewhitened by a
VAR (Andrews & Monahan 1992; order 1 by default, or up to `max_order` by BIC, else a
VAR(1) with its singular values capped at 0.97), the bandwidth of the Bartlett kernel on the whitened scores is
Andrews' (1991) AR(1) plug-in, b = 1.1447 (alpha(1) T)^(1/3) with
alpha(1) = sum 4 rho_a^2 s_a^4 / ((1 - rho_a)^6 (1 + rho_a)^2) / sum s_a^4 / (1 - rho_a)^4
over the score components a, and the long-run covariance is recoloured,
S = (I - sum A_k)^-1 S* (I - sum A_k)^-T. Its tests take t quantiles with the equivalent
degrees of freedom of a Bartlett spectral estimate at frequency zero,
nu = 1.5 T / b (Priestley 1981; the fixed-b approximation of Kiefer & Vogelsang).

`conditional_hac` is what the dynamic fit uses when the noise is independent of the instruments
(the force noise of a perturbation experiment is: the robot, not the subject, chooses the displacement).
Then, conditional on the instruments z_t,

    S = Cov(sum_t e_t (x) z_t) = sum_l Gamma_e(l) (x) C_z(l),  C_z(l) = sum_t z_t z_{t-l}^T,

(Hannan 1963; Robinson 1998), so only the residuals' 2 x 2 autocovariances Gamma_e(l) are estimated,
not the scores' long-run covariance: the products C_z(l) are known exactly. The sum runs over
|l| <= L, L twice the first lag at which every residual autocorrelation is inside +/- 2 / sqrt(n)
(at least 10, at most n / 4), doubled while the estimate is not positive semi-definite, with flat
weights (a taper would shrink the true autocovariances of coloured noise within L; a longer L costs
little, because C_z(l) dies out with the instruments' memory). Its tests take t quantiles with the residuals' equivalent number of
independent samples less the regressors, nu = n / (1 + 2 sum_(l=1..L) rho(l)^2) - p (Bartlett 1946's
variance of an autocovariance), the smaller of the rows'. When that df is below n / 4, the residuals' spectral
lines (sinusoids: a periodic drift) are fitted and taken out first (`without_lines`): a line's
autocorrelation stays near +/- 1 at every lag and took the df to 1, although the variance it adds is
known almost exactly; each line costs 2 df.
Prewhitened HAC of the scores covered K and M 0.97-0.99 under 5 and 1 Hz coloured force noise
(SE 1.1-1.4 times the SD; the scores oscillate in the perturbation band, and a VAR(1) misreads them).

`newey_west` computes S in one pass from moving sums of the scores,
S = sum_t G_t G_t^T / (L + 1) with G_t = g_t + ... + g_{t+L}: the Bartlett
kernel exactly, except that the L windows running off the end of the series
are left out (a relative difference of order L / n). `newey_west_direct`
sums the lagged products; the two are tested against each other.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["newey_west", "newey_west_direct", "default_lags", "hac_auto", "conditional_hac", "HacResult", "MAX_VAR_EIGENVALUE",
           "without_lines", "spectral_lines", "line_basis", "partialled", "drift_text"]

#: Largest modulus allowed for an eigenvalue of the prewhitening VAR(1) matrix (Andrews & Monahan 1992).
MAX_VAR_EIGENVALUE = 0.97


def default_lags(n: int) -> int:
    """Newey-West (1994) rule of thumb, floor(4 (n/100)^(2/9))."""
    return int(np.floor(4.0 * (n / 100.0) ** (2.0 / 9.0)))


def _scores(x, e):
    n, p = x.shape
    return (e[:, :, None] * x[:, None, :]).reshape(n, e.shape[1] * p)


def newey_west(x: NDArray[np.float64], e: NDArray[np.float64], lags: int | None = None
               ) -> tuple[NDArray[np.float64], int]:
    """HAC covariance of vec Theta (equation-major) and the lag used, from moving sums of the scores."""
    n, p = x.shape
    k = e.shape[1]
    lags = default_lags(n) if lags is None else int(lags)
    gt = (e.T[:, None, :] * x.T[None, :, :]).reshape(k * p, n)  # scores as rows: cumsum runs along memory
    s = _bartlett_moving(gt, lags + 1)  # G_t = g_t + ... + g_{t+L}
    a = np.linalg.inv(x.T @ x)
    bread = np.kron(np.eye(k), a)
    return bread @ s @ bread, lags


def newey_west_direct(x: NDArray[np.float64], e: NDArray[np.float64], lags: int | None = None
                      ) -> tuple[NDArray[np.float64], int]:
    """The textbook sum over lags (slower; the reference for `newey_west`)."""
    n, p = x.shape
    k = e.shape[1]
    lags = default_lags(n) if lags is None else int(lags)
    g = _scores(x, e)  # score of equation j, regressor i at j * p + i
    s = g.T @ g
    for lag in range(1, min(lags, n - 1) + 1):
        gamma = g[lag:].T @ g[:-lag]
        s += (1.0 - lag / (lags + 1.0)) * (gamma + gamma.T)
    a = np.linalg.inv(x.T @ x)
    bread = np.kron(np.eye(k), a)
    return bread @ s @ bread, lags


class HacResult(NamedTuple):
    """The long-run covariance S of the scores, the Bartlett bandwidth b (samples), the equivalent df, and the
    number of spectral lines taken out of the residuals for that df and their frequencies (`conditional_hac`)."""

    meat: NDArray[np.float64]
    bandwidth: float
    df: float
    lines: int = 0
    line_bins: tuple[float, ...] = ()  # their frequencies, in bins of the n samples (cycles per n samples)


#: The df of `conditional_hac` looks for spectral lines in the residuals when it is below this fraction of n
LINE_CHECK_DF = 0.25
#: A spectral line: a local maximum of the residuals' Hann-tapered periodogram at least `LINE_RATIO` times the
#: median of the bins 4 to `LINE_WINDOW` away on either side (the main lobe of a sinusoid is within 2 bins). A
#: continuous Gaussian spectrum's bin exceeds 100 times such a median with probability about exp(-69); a steep
#: one, 80 dB a decade, changes by less than 7 times across the window at bin 100
LINE_RATIO = 100.0
LINE_GAP, LINE_WINDOW = 4, 12
MAX_LINES = 8


def without_lines(e: NDArray[np.float64]) -> tuple[NDArray[np.float64], int]:
    """e (n, k) less the sinusoids at its spectral lines (up to `MAX_LINES`), and how many were taken out."""
    clean, bins = spectral_lines(e)
    return clean, len(bins)


def line_basis(bins, n: int, positions: NDArray | None = None) -> NDArray[np.float64]:
    """The cosines and sines (n, 2 len(bins)) at these frequencies, in cycles per n samples; with `positions`
    (each sample's place on a regular grid of n, for samples kept from some phases only), at those places."""
    w = 2.0 * np.pi * np.asarray(bins, dtype=float) / n
    at = np.arange(n) if positions is None else np.asarray(positions, dtype=float)
    phase = at[:, None] * w[None, :]
    return np.hstack([np.cos(phase), np.sin(phase)])


def partialled(basis: NDArray[np.float64], *columns):
    """Each array of `columns` (None passes through) less its least-squares fit on `basis` (n, q): a nuisance
    regressor partialled out (Frisch-Waugh-Lovell: the longer regression's estimate and residuals)."""
    q, _ = np.linalg.qr(basis)
    return tuple(None if c is None else c - q @ (q.T @ c) for c in columns)


def spectral_lines(e: NDArray[np.float64], positions: NDArray | None = None) -> tuple[NDArray[np.float64], tuple[float, ...]]:
    """e (n, k) less the sinusoids at its spectral lines (up to `MAX_LINES`), and their frequencies (in bins).

    Each line's frequency is the one within a bin of the periodogram's peak whose cosine and sine, fitted to
    every column by least squares, explain the most of the residuals (the peak's bin alone left a tenth of a
    1.5 N line's amplitude); the fit is subtracted and the periodogram taken again. With `positions` (the
    samples' places, rising, in sample intervals: samples kept from some phases only) the periodogram is that
    of the regular grid with zeros where no sample was kept, and the frequencies are in bins of that grid; the
    sidelobes the gaps give a line leave with it, as its sinusoid is fitted at the samples' own places, and the
    median it is held against is taken once the candidate is out (the sidelobes of a line 0.25 Hz from it in
    hold phases of 2.5 s in every 4 s hid 96 of 100 lines of 1.5 N).
    """
    from scipy import optimize  # loaded when a df is checked for lines

    out = np.array(e, dtype=float)
    slots = None if positions is None else np.round(np.asarray(positions, dtype=float)).astype(int)
    n = out.shape[0] if slots is None else int(slots[-1]) + 1
    taper = np.hanning(n)[:, None] if slots is None else np.hanning(n)[slots, None]
    found: list[float] = []

    def unexplained(bins: float) -> float:
        return float(np.sum(partialled(line_basis((bins,), n, positions), out)[0] ** 2))

    def gridded(x: NDArray) -> NDArray:
        if slots is None:
            return x
        grid = np.zeros((n, x.shape[1]))
        grid[slots] = x  # each sample at its nearest place (the fit below takes the exact ones)
        return grid

    for _ in range(MAX_LINES):
        power = np.abs(np.fft.rfft(gridded(out * taper), axis=0)) ** 2  # (f, k)
        if power.shape[0] < 2 * LINE_WINDOW + 1:
            break
        windows = np.lib.stride_tricks.sliding_window_view(power, 2 * LINE_WINDOW + 1, axis=0)  # (f', k, w)
        side = np.concatenate([windows[..., : LINE_WINDOW - LINE_GAP + 1], windows[..., LINE_WINDOW + LINE_GAP :]], axis=-1)
        centre = windows[..., LINE_WINDOW]
        peak = (centre >= windows[..., LINE_WINDOW - 1]) & (centre >= windows[..., LINE_WINDOW + 1])
        ratio = np.where(peak, centre / np.maximum(np.median(side, axis=-1), np.finfo(float).tiny), 0.0)
        # the candidate: the peak of highest ratio (in gaps, whose sidelobes dilute a line's ratio: of most power)
        pick = ratio if slots is None else np.where(peak, centre, 0.0)
        row, col = np.unravel_index(int(np.argmax(pick)), ratio.shape)
        if slots is None and not ratio[row, col] >= LINE_RATIO:
            break
        b = row + LINE_WINDOW
        best = optimize.minimize_scalar(unexplained, bounds=(b - 1.0, b + 1.0), method="bounded",
                                        options={"xatol": 1e-4}).x
        (clean,) = partialled(line_basis((best,), n, positions), out)
        if slots is not None:  # the gaps spread a line into sidelobes, in the bins its median is taken over:
            # that median is taken once the candidate line is out
            after = np.abs(np.fft.rfft(gridded(clean * taper), axis=0)) ** 2
            near = np.r_[row : row + LINE_WINDOW - LINE_GAP + 1, row + LINE_WINDOW + LINE_GAP : row + 2 * LINE_WINDOW + 1]
            if not power[b, col] >= LINE_RATIO * max(float(np.median(after[near, col])), np.finfo(float).tiny):
                break
        found.append(float(best))
        out = clean
    return out, tuple(found)


def drift_text(hz: tuple[float, ...]) -> str:
    """The cov_type's words for the lines a fit took as nuisance ('' when none)."""
    if not hz:
        return ""
    return (f"; {len(hz)} spectral line{'s' * (len(hz) > 1)} of drift in the force, at "
            f"{', '.join(f'{h:.3g}' for h in hz)} Hz, fitted as nuisance")


def _bartlett_moving(g: NDArray[np.float64], width: int) -> NDArray[np.float64]:
    """sum_l (1 - |l| / w) Gamma_l of the rows of g (q, n) from moving sums of width w."""
    q, n = g.shape
    c = np.zeros((q, n + 1))
    np.cumsum(g, axis=1, out=c[:, 1:])
    w = max(1, min(width, n - 1))
    moving = c[:, w:] - c[:, :-w]
    return moving @ moving.T / w


def _var_fit(scores: NDArray[np.float64], order: int):
    """Least-squares VAR(order) of the scores: (coefficient matrices, innovations, companion spectral radius)."""
    n, q = scores.shape
    lagged = np.hstack([scores[order - k - 1 : n - k - 1] for k in range(order)])  # [g_{t-1}, ..., g_{t-p}]
    coef = np.linalg.lstsq(lagged, scores[order:], rcond=None)[0].T  # (q, q p)
    mats = [coef[:, k * q : (k + 1) * q] for k in range(order)]
    comp = np.zeros((q * order, q * order))
    comp[:q] = coef
    comp[q:, :-q] = np.eye(q * (order - 1)) if order > 1 else comp[q:, :-q]
    radius = float(np.max(np.abs(np.linalg.eigvals(comp))))
    return mats, scores[order:] - lagged @ coef.T, radius


def hac_auto(scores: NDArray[np.float64], max_order: int = 1) -> HacResult:
    """Long-run covariance of the (n, q) scores: VAR prewhitening, Andrews' bandwidth, Bartlett kernel.

    The VAR order (1 to `max_order`, default 1: higher orders chosen by BIC covered no better in our
    Monte Carlo) minimises BIC among the stable fits (companion spectral radius
    <= `MAX_VAR_EIGENVALUE`); when none is, a VAR(1) with its singular values capped there is used.
    """
    n, q = scores.shape
    best = None
    for order in range(1, max_order + 1):
        mats, v, radius = _var_fit(scores, order)
        if radius > MAX_VAR_EIGENVALUE:
            continue
        _, logdet = np.linalg.slogdet(v.T @ v / v.shape[0])
        bic = logdet + np.log(v.shape[0]) * order * q * q / v.shape[0]
        if best is None or bic < best[0]:
            best = (bic, mats, v)
    if best is None:
        mats, _, _ = _var_fit(scores, 1)
        u, sv, vt = np.linalg.svd(mats[0])
        mats = [u @ np.diag(np.minimum(sv, MAX_VAR_EIGENVALUE)) @ vt]
        v = scores[1:] - scores[:-1] @ mats[0].T
    else:
        _, mats, v = best
    # Andrews (1991) AR(1) plug-in for the Bartlett kernel, equal weights
    v0, v1 = v[:-1], v[1:]
    rho = np.clip(np.sum(v0 * v1, axis=0) / np.maximum(np.sum(v0 * v0, axis=0), 1e-300), -0.97, 0.97)
    s2 = np.mean((v1 - rho * v0) ** 2, axis=0)
    num = np.sum(4 * rho**2 * s2**2 / ((1 - rho) ** 6 * (1 + rho) ** 2))
    den = np.sum(s2**2 / (1 - rho) ** 4)
    alpha1 = num / den if den > 0 else 0.0
    b = float(max(1.0, 1.1447 * (alpha1 * v.shape[0]) ** (1.0 / 3.0)))
    s_star = _bartlett_moving(np.ascontiguousarray(v.T), int(np.ceil(b)))
    recolour = np.linalg.inv(np.eye(q) - sum(mats))
    meat = recolour @ s_star @ recolour.T * (n / v.shape[0])
    return HacResult(meat=meat, bandwidth=b, df=float(max(1.5 * n / np.ceil(b), 1.0)))


#: Above this many lags the plain form's long-run sum is taken by FFT convolution (the general form's way)
FFT_LAGS = 64


def conditional_hac(z: NDArray[np.float64], e: NDArray[np.float64], max_lag: int | None = None) -> HacResult:
    """Long-run covariance of the scores for noise e (n, k) independent of the instruments (module docstring);
    `bandwidth` is L.

    z (n, p): the scores are e_t (x) z_t (equation-major), S = sum_l Gamma_e(l) (x) C_z(l).
    z (n, k, q): the scores are sum_r e_t,r z_t,r (q of them; each equation its own instruments),
    S = sum_l sum_(r, r') Gamma_e(l)[r, r'] sum_t z_t,r z_(t-l),r'^T.
    """
    n, k = e.shape
    by_fft = z.ndim == 3  # the general form always; the plain one once its lags pass FFT_LAGS
    p = z.shape[-1] // k if z.ndim == 3 else z.shape[1]  # parameters per equation
    gamma0 = e.T @ e / n
    sd = np.sqrt(np.maximum(np.diag(gamma0), np.finfo(float).tiny))
    top = max(1, n // 4)
    if max_lag is None:
        rho = _autocovariances(e, top) / sd**2  # autocorrelations
        inside = np.all(np.abs(rho) < 2.0 / np.sqrt(n), axis=1)  # lags 1..top
        first = int(np.argmax(inside)) + 1 if inside.any() else top
        lags = int(min(max(2 * first, 10), top))
    else:
        lags = int(min(max_lag, n - 1))

    gammas = [gamma0]  # Gamma_e(l), l = 0, 1, ...
    fft: dict = {}

    def to_fft() -> None:
        """S = sum_t sum_r z_t,r w_t,r^T with w_t,r = sum_(|l| <= L) sum_r' G(l)[r, r'] z_(t-l),r' (G(l) =
        Gamma_e(l), G(-l) = its transpose): one FFT convolution per L tried, where the sum of products over lags
        cost L k n q^2 (the cascade's delay and the force-lag test spent most of their time there). The plain
        form e_t (x) z_t comes here too once its lags pass FFT_LAGS (a drift's autocorrelation that does not die
        out: about 8 s for a drifting 10-minute record): then w_t,r = sum_l G(l)[r, r'] z_(t-l) for each pair
        (r, r') and S's block (r, r') = sum_t z_t w_t,r,r'^T, the general form's products without its k-fold
        copies of the instruments (3 times fewer multiplications in space, the irf's HAC 113 -> 60 ms)."""
        nonlocal by_fft
        by_fft = True
        size = 1 << int(np.ceil(np.log2(n + max(top, lags) + 1)))
        if z.ndim == 2:
            fft.update(size=size, zf=np.fft.rfft(z, size, axis=0))  # (f, p)
            return
        # only the columns that are not zero throughout are transformed (each equation's own instruments: the
        # force-lag test's scores are 2/3 zeros in space); a zero column's transform and products are zeros
        nonzero = np.any(z != 0, axis=0)  # (k, q)
        zf = np.zeros((size // 2 + 1, k, z.shape[2]), dtype=complex)
        zf[:, nonzero] = np.fft.rfft(z[:, nonzero], size, axis=0)
        fft.update(size=size, zf=zf, nonzero=nonzero, flat=z.reshape(n * k, -1))  # zf (f, k, q)

    if by_fft or lags > FFT_LAGS:
        to_fft()
    else:
        meat = np.kron(gamma0, z.T @ z)

    def long_run(lags: int) -> NDArray:
        """S to lag L; the plain form adds the lags not yet in `meat`."""
        nonlocal meat
        if not by_fft and lags > FFT_LAGS:
            to_fft()
        if by_fft and lags - len(gammas) >= FFT_LAGS:  # the lagged products of e at once, by FFT
            spec = np.fft.rfft(e, fft["size"], axis=0)
            cross = np.fft.irfft(spec[:, :, None] * spec[:, None, :].conj(), fft["size"], axis=0)  # [l, r, s]
            gammas.extend(cross[len(gammas) : lags + 1] / n)
        for lag in range(len(gammas), lags + 1):
            g = e[lag:].T @ e[:-lag] / n  # Gamma_e(l)[r, s] = E[e_t,r e_t-l,s]
            gammas.append(g)
            if not by_fft:
                block = np.kron(g, z[lag:].T @ z[: n - lag])
                meat = meat + block + block.T
        if not by_fft:
            return meat
        size, zf = fft["size"], fft["zf"]
        kernel = np.zeros((size, k, k))
        kernel[: lags + 1] = gammas[: lags + 1]
        if lags:
            kernel[size - lags :] = np.transpose(gammas[lags:0:-1], (0, 2, 1))
        kf = np.fft.rfft(kernel, axis=0)  # (f, k, k)
        if z.ndim == 2:  # w (n, k, k, p): S[(r, a), (r', b)] = sum_t z_t,a w_t,r,r',b
            w = np.fft.irfft(kf[:, :, :, None] * zf[:, None, None, :], size, axis=0)[:n]
            s_ = (z.T @ w.reshape(n, -1)).reshape(p, k, k, p).transpose(1, 0, 2, 3).reshape(k * p, k * p)
            return (s_ + s_.T) / 2
        nonzero = fft["nonzero"]
        wf = np.zeros_like(zf)
        for r in range(k):
            for r2 in range(k):
                if nonzero[r2].all():
                    wf[:, r] += kf[:, r, r2, None] * zf[:, r2]
                elif nonzero[r2].any():
                    wf[:, r, nonzero[r2]] += kf[:, r, r2, None] * zf[:, r2, nonzero[r2]]
        w = np.fft.irfft(wf, size, axis=0)[:n]
        s_ = fft["flat"].T @ w.reshape(n * k, -1)
        return (s_ + s_.T) / 2

    while True:
        lam, vec = np.linalg.eigh(long_run(lags))
        # flat weights need not give a PSD estimate: cut inside an oscillating autocorrelation (the encoder
        # noise's, differentiated) they can lose whole directions; then L is doubled until they do not
        if max_lag is not None or lags >= top or lam.min() >= -1e-8 * max(lam.max(), np.finfo(float).tiny):
            break
        lags = min(2 * lags, top)
    rho2 = np.sum((np.diagonal(np.asarray(gammas[1 : lags + 1]), axis1=1, axis2=2) / sd**2) ** 2, axis=0) if lags \
        else np.zeros(k)
    meat = (vec * np.clip(lam, 0.0, None)) @ vec.T * (n / max(n - p, 1))  # clip the (small) negative part
    df = float(max(np.min(n / (1.0 + 2.0 * rho2)) - p, 1.0))
    lines = 0
    if df < LINE_CHECK_DF * n:
        # A sinusoid in the residuals (a periodic drift) keeps their autocorrelation near +/- 1 at every lag, and
        # Bartlett's df, a Gaussian continuous spectrum's, falls to 1; but a line of fixed amplitude adds to the
        # variance a term known almost exactly (the meat keeps it). The df is then that of the residuals less
        # their lines, whose frequencies are returned: the dynamic fit refits with them as nuisance regressors
        # (a line's share of the error is bounded, and left in, the intervals over-covered). A narrowband
        # random drift is found as lines only in part: docs/validation.md, "The dynamic fit under 1 Hz drift".
        clean, bins = spectral_lines(e)
        lines = len(bins)
        if lines:  # Bartlett's sum over the same L lags, on the residuals less their lines
            var = np.maximum(np.mean(clean * clean, axis=0), np.finfo(float).tiny)
            rho2 = np.sum((_autocovariances(clean, lags) / var) ** 2, axis=0)
            df = float(max(np.min(n / (1.0 + 2.0 * rho2)) - p - 2 * lines, 1.0))
    return HacResult(meat=meat, bandwidth=float(lags), df=df, lines=lines, line_bins=bins if lines else ())


def _autocovariances(e: NDArray[np.float64], lags: int) -> NDArray[np.float64]:
    """Autocovariances (lags 1..lags, k) of the columns of e, by FFT."""
    n = e.shape[0]
    size = 1 << int(np.ceil(np.log2(2 * n)))
    spec = np.fft.rfft(e, size, axis=0)
    acov = np.fft.irfft(np.abs(spec) ** 2, size, axis=0)[1 : lags + 1] / n
    return acov
