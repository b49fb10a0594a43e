"""The nonparametric fits' figures in one coordinate (a joint) and in space: a d x d grid, units of the
coordinates, and the plotted data are the fit's own."""

import numpy as np
import pytest
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure

from protocols import stochastic
from synthetic import LinearSubject

# the module's fixtures are computed once, on one worker, for all its tests (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("plots_impedance_nd")

K3 = np.array([[400.0, 30.0, -20.0], [30.0, 300.0, 25.0], [-20.0, 25.0, 250.0]])


@pytest.fixture(scope="module")
def joint():
    """A joint (N m/rad): 12 s of 1-D stochastic perturbation."""
    rec = LinearSubject(K=[[40.0]], B=[[0.5]], M=[[0.02]], coordinates="joint").simulate(
        stochastic(0.03, 10.0, 12.0, seed=1, dof=1), seed=2)
    return rec


@pytest.fixture(scope="module")
def space():
    """Space (N/m): 8 s of 3-D stochastic perturbation."""
    return LinearSubject(K=K3, B=5.0 * np.eye(3), M=1.2 * np.eye(3)).simulate(
        stochastic(0.002, 10.0, 8.0, seed=1, dof=3), seed=2)


@pytest.fixture(scope="module")
def frf_fits(joint, space):
    from ident import fit_frf

    return {1: fit_frf(joint, segment=2.0), 3: fit_frf(space, segment=2.0)}


@pytest.fixture(scope="module")
def irf_fits(joint, space):
    from ident import fit_irf

    return {1: fit_irf(joint, max_lag=0.03), 3: fit_irf(space, max_lag=0.02)}


def _band(ax) -> np.ndarray:
    polys = [c for c in ax.collections if isinstance(c, PolyCollection)]
    assert polys, "no confidence band"
    return polys[0].get_paths()[0].vertices[:, 1]


def _saved(fig: Figure, path) -> None:
    fig.savefig(path, dpi=50)
    data = path.read_bytes()
    assert data[:4] == b"\x89PNG" and len(data) > 5_000, len(data)


@pytest.mark.parametrize("d, unit", [(1, "N m/rad"), (3, "N/m")])
def test_frf_figure_is_a_d_by_d_grid_in_the_coordinates_units(frf_fits, tmp_path, d, unit):
    from reports.plots_impedance import plot_frf

    fit = frf_fits[d]
    assert fit.impedance.shape[1:] == (d, d)
    fig = plot_frf(fit)
    # per element a magnitude and a phase panel, and the coherence: 3 axes for a joint, 19 in space
    assert len(fig.axes) == 2 * d * d + 1
    f = fit.frequencies_hz
    keep = (f > 0) & (f <= 2 * fit.band_hz[1])
    w = 2 * np.pi * f[keep]
    for i in range(d):
        for j in range(d):
            mag, phase = fig.axes[2 * (d * i + j)], fig.axes[2 * (d * i + j) + 1]
            assert mag.get_ylabel() == f"|Z| ({unit})" and phase.get_ylabel() == "phase (deg)"
            estimate, model = mag.lines[0], mag.lines[1]
            np.testing.assert_allclose(estimate.get_xdata(), f[keep])
            np.testing.assert_allclose(estimate.get_ydata(), np.abs(fit.impedance[keep, i, j]))
            z = fit.K[i, j] + 1j * w * fit.B[i, j] - w**2 * fit.M[i, j]
            np.testing.assert_allclose(model.get_ydata(), np.abs(z), rtol=1e-12)
            wrapped = np.angle(fit.impedance[keep, i, j], deg=True)  # the figure unwraps it (issue 29, item 5)
            np.testing.assert_allclose((phase.lines[0].get_ydata() - wrapped + 180) % 360 - 180, 0, atol=1e-9)
            assert _band(mag).max() == pytest.approx(fit.bands()[1][keep, i, j].max())
    if d == 1:
        assert "N m/rad" in fig.axes[0].get_title() and "torque" in fig.axes[0].get_title()
    else:
        assert fig.axes[2 * (3 * 2 + 1)].get_title().startswith("Zzy: Fz against dy")
    coherence = fig.axes[-1]
    assert len(coherence.lines) == d
    for k in range(d):
        np.testing.assert_allclose(coherence.lines[k].get_ydata(), fit.coherence[keep, k])
    _saved(fig, tmp_path / f"frf{d}.png")


@pytest.mark.parametrize("d, unit", [(1, "N m / (rad s)"), (3, "N / (m s)")])
def test_irf_figure_is_a_d_by_d_grid_with_its_bounds(irf_fits, tmp_path, d, unit):
    from reports.plots_impedance import plot_irf

    fit = irf_fits[d]
    assert fit.h.shape[1:] == (d, d)
    fig = plot_irf(fit)
    assert len(fig.axes) == d * d
    lo, hi = fit.bounds()
    for i in range(d):
        for j in range(d):
            ax = fig.axes[d * i + j]
            assert ax.get_ylabel() == unit
            np.testing.assert_allclose(ax.lines[0].get_xdata(), 1e3 * fit.lags_s)
            np.testing.assert_allclose(ax.lines[0].get_ydata(), fit.h[:, i, j])
            v = _band(ax)
            assert v.max() == pytest.approx(hi[:, i, j].max()) and v.min() == pytest.approx(lo[:, i, j].min())
    if d == 1:
        assert "torque per unit angle" in fig.axes[0].get_title()
    else:
        assert fig.axes[3 * 0 + 2].get_title().startswith("hxz: Fx per unit dz")
    _saved(fig, tmp_path / f"irf{d}.png")


@pytest.mark.parametrize("d", [1, 3])
def test_compact_thumbnail_draws_each_diagonal_element(frf_fits, irf_fits, d):
    from reports.plots_impedance import plot_compact

    for fit, per in ((frf_fits[d], 2), (irf_fits[d], 1)):
        ax = Figure().add_subplot()
        plot_compact(fit, ax)
        assert len(ax.lines) == per * d
        last = ax.lines[per * (d - 1)].get_ydata()  # the last diagonal element's estimate
        if fit.method == "frf":
            np.testing.assert_allclose(last, np.abs(fit.impedance[fit.frequencies_hz > 0, d - 1, d - 1]))
        else:
            np.testing.assert_allclose(last, fit.h[:, d - 1, d - 1])
