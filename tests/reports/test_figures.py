"""Every figure function: the expected artists, the given axes honoured, no warnings (warnings are errors here)."""

import numpy as np
import pytest
from matplotlib.collections import PolyCollection, QuadMesh
from matplotlib.figure import Figure
from matplotlib.quiver import Quiver

from ident import Stiffness, fit_kalman, fit_static
from protocols import ramp_and_hold, stochastic
from reports.plots import plot_pincushion, plot_potential
from reports.plots_limb import plot_mobility, plot_postures, plot_residuals, plot_stiffness_timecourse
from synthetic import ArmSubject, LinearSubject, PlanarChain
from tests.reference.paper import FIG2A_FORCE_MATRIX, FIG2B_FORCE_MATRIX

# the module's fixtures are computed once, on one worker, for all its tests (pytest-xdist --dist loadgroup)
pytestmark = pytest.mark.xdist_group("figures")


@pytest.mark.parametrize("part", ["K", "Ks", "Ka"])
def test_pincushion_draws_forces_from_the_tips(part):
    k = Stiffness(-FIG2B_FORCE_MATRIX - FIG2A_FORCE_MATRIX)
    fig = plot_pincushion(k, part=part, n=12)
    quivers = [c for c in fig.axes[0].collections if isinstance(c, Quiver)]
    assert len(quivers) == 2
    disp, force = quivers
    np.testing.assert_allclose(force.X, disp.U, atol=1e-12)  # tails at the tips of the displacements
    mat = {"K": k.K, "Ks": k.Ks, "Ka": k.Ka}[part]
    u = np.column_stack([disp.U, disp.V])
    f = np.column_stack([force.U, force.V])
    expected = -u @ mat.T
    np.testing.assert_allclose(f / np.abs(f).max(), expected / np.abs(expected).max(), atol=1e-9)
    if part == "Ka":
        np.testing.assert_allclose(np.einsum("ij,ij->i", f, u), 0.0, atol=1e-9)  # at right angles (Fig. 2A)


@pytest.mark.parametrize("surface", [False, True])
def test_potential_surface_and_contours(surface):
    fig = plot_potential(-FIG2B_FORCE_MATRIX, surface=surface)
    ax = fig.axes[0]
    if surface:
        assert any(isinstance(c, PolyCollection) for c in ax.collections) or ax.name == "3d"
        assert ax.name == "3d"
    else:
        assert len(ax.collections) >= 1 and ax.get_aspect() == 1.0


def test_postures_on_the_arm():
    arm = ArmSubject()
    qs = [np.radians(q) for q in ([30, 100], [45, 90], [60, 70])]
    fig = plot_postures(arm.chain, qs, [ArmSubject(q0=q).endpoint_stiffness() for q in qs])
    lines = fig.axes[0].lines
    assert len(lines) == 2 * len(qs) + 1  # arm and ellipse per posture, and the shoulder
    for q, arm_line in zip(qs, lines[0:6:2]):
        np.testing.assert_allclose(arm_line.get_xydata()[-1], arm.chain.endpoint(q))
    with pytest.raises(ValueError, match="one stiffness per posture"):
        plot_postures(arm.chain, qs, [np.eye(2)])


def test_mobility_ellipse_axes_follow_the_apparent_mass():
    chain = PlanarChain.uniform_rods([3.0, 2.0, 1.0])
    q = np.radians([60.0, 40.0, -10.0])
    fig = plot_mobility(chain, [q])
    ellipse = fig.axes[0].lines[1].get_xydata() - chain.endpoint(q)
    w = chain.endpoint_mobility(q)
    vals, vecs = np.linalg.eigh(w)
    radii = np.hypot(*ellipse.T)
    # longest axis along the direction of largest apparent mass (smallest mobility)
    longest = ellipse[np.argmax(radii)] / radii.max()
    assert abs(longest @ vecs[:, 0]) == pytest.approx(1.0, abs=1e-3)
    # exactly the image of a circle under W^-1/2 (momenta of equal kinetic energy 1/2 p^T W p)
    inv_sqrt_w = vecs @ np.diag(1.0 / np.sqrt(vals)) @ vecs.T
    r = np.hypot(*np.linalg.solve(inv_sqrt_w, ellipse.T))
    np.testing.assert_allclose(r, r[0], rtol=1e-9)


def test_timecourse_and_residuals():
    rec = LinearSubject(K=np.eye(2) * 200, K_final=np.eye(2) * 400).simulate(
        stochastic(duration=4.0, seed=1), seed=1)
    fit = fit_kalman(rec, process_noise=0.1)
    fig = plot_stiffness_timecourse(fit, truth=rec.metadata["truth"]["K_t"])
    ax = fig.axes[0]
    assert len(ax.lines) == 8 and len([c for c in ax.collections if isinstance(c, PolyCollection)]) == 4
    sfit = fit_static(LinearSubject(K=np.eye(2) * 300).simulate(ramp_and_hold(repetitions=1), seed=2))
    fig2 = plot_residuals(sfit)
    assert len(fig2.axes) == 2 and all(len(a.lines) == 3 for a in fig2.axes)
    np.testing.assert_allclose(fig2.axes[0].lines[0].get_ydata(), sfit.residuals[:, 0])


def test_figures_render_without_warnings(tmp_path):
    figs = [plot_pincushion(np.eye(2)), plot_potential(np.eye(2))]
    for i, f in enumerate(figs):
        assert isinstance(f, Figure)
        f.savefig(tmp_path / f"f{i}.png")
    assert not any(isinstance(c, QuadMesh) for c in figs[1].axes[0].collections)


@pytest.fixture(scope="module")
def multisine_fit():
    from ident import fit_frf
    from protocols import multisine

    rec = LinearSubject(K=[[300, -40], [-20, 210]], B=[[8, 1], [1, 6]], M=[[1.5, -0.3], [-0.3, 1.1]]).simulate(
        multisine(0.002, 0.2, 12.0, period=10.0, periods=4, seed=1), seed=2)
    return fit_frf(rec, band=(0.5, 10.0))


def test_frf_figure_draws_the_estimate_its_bands_the_model_and_the_coherence(multisine_fit):
    """Issue 12, item 6: |Z| and phase of each element, bands, the K, B, M model, the coherence below."""
    from reports.plots_impedance import plot_frf

    fit = multisine_fit
    fig = plot_frf(fit)
    assert len(fig.axes) == 9  # 4 magnitude, 4 phase, 1 coherence
    f = fit.frequencies_hz
    keep = (f > 0) & (f <= 2 * fit.band_hz[1])
    w = 2 * np.pi * f[keep]
    for i in range(2):
        for j in range(2):
            mag, phase = fig.axes[4 * i + 2 * j], fig.axes[4 * i + 2 * j + 1]
            estimate, model = mag.lines[0], mag.lines[1]
            np.testing.assert_allclose(estimate.get_xdata(), f[keep])
            np.testing.assert_allclose(estimate.get_ydata(), np.abs(fit.impedance[keep, i, j]))
            z = fit.K[i, j] + 1j * w * fit.B[i, j] - w**2 * fit.M[i, j]  # the model, written out here
            np.testing.assert_allclose(model.get_ydata(), np.abs(z), rtol=1e-12)
            drawn = phase.lines[1].get_ydata()  # the model's phase, by whole turns next to the estimate's
            np.testing.assert_allclose((drawn - np.degrees(np.angle(z)) + 180) % 360 - 180, 0, atol=1e-9)
            assert abs(drawn[0] - phase.lines[0].get_ydata()[0]) <= 180.0
            band = [c for c in mag.collections if isinstance(c, PolyCollection)]
            assert band, "no confidence band"
            top = band[0].get_paths()[0].vertices[:, 1].max()
            assert top == pytest.approx(fit.bands()[1][keep, i, j].max())
    coherence = fig.axes[8]
    np.testing.assert_allclose(coherence.lines[0].get_ydata(), fit.coherence[keep, 0])
    np.testing.assert_allclose(coherence.lines[1].get_ydata(), fit.coherence[keep, 1])


def test_irf_figure_draws_each_element_with_its_bounds():
    from ident import fit_irf
    from reports.plots_impedance import plot_irf

    rec = LinearSubject(K=[[300, -40], [-20, 210]]).simulate(stochastic(duration=20.0, seed=3), seed=4)
    fit = fit_irf(rec)
    fig = plot_irf(fit)
    assert len(fig.axes) == 4
    lo, hi = fit.bounds()
    for i in range(2):
        for j in range(2):
            ax = fig.axes[2 * i + j]
            np.testing.assert_allclose(ax.lines[0].get_xdata(), 1e3 * fit.lags_s)
            np.testing.assert_allclose(ax.lines[0].get_ydata(), fit.h[:, i, j])
            v = [c for c in ax.collections if isinstance(c, PolyCollection)][0].get_paths()[0].vertices[:, 1]
            assert v.max() == pytest.approx(hi[:, i, j].max()) and v.min() == pytest.approx(lo[:, i, j].min())


@pytest.mark.parametrize("method", ["frf", "irf"])
def test_fit_report_and_batch_report_carry_the_nonparametric_figures(tmp_path, method):
    from protocols import write_recording
    from reports import main

    rec = LinearSubject(K=[[300, -40], [-20, 210]]).simulate(stochastic(duration=20.0, seed=3), seed=4)
    path = write_recording(rec, tmp_path / "r.csv")
    assert main(["fit", str(path), "--method", method, "--report", str(tmp_path / "one")]) == 0
    html = (tmp_path / "one" / "report.html").read_text()
    caption = {"frf": "Impedance Z(jw)", "irf": "Two-sided impulse response"}[method]
    assert caption in html and html.count("data:image/png;base64") >= 2
    assert main(["report", str(path), "--method", method, "--out", str(tmp_path / "batch"), "--workers", "1"]) == 0
    assert "data:image/png;base64" in (tmp_path / "batch" / "report.html").read_text()
