import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

from ident import Stiffness
from reports import plot_stiffness_ellipse


def test_ellipse_is_the_image_of_the_unit_circle_with_a_ka_circle():
    k = Stiffness([[300.0, -40.0], [20.0, 200.0]])
    fig = plot_stiffness_ellipse(k, curl_ci=(50.0, 70.0))
    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    curve = ax.lines[0].get_xydata()
    # every point of the curve is Ks u for a unit u
    u = np.linalg.solve(k.Ks, curve.T).T
    np.testing.assert_allclose(np.hypot(*u.T), 1.0, atol=1e-9)
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    assert len(circles) == 1 and circles[0].get_radius() == abs(k.ka)
    assert any("CI [50, 70]" in t.get_text() for t in ax.texts)
    assert sum(isinstance(a, Line2D) for a in ax.lines) >= 3  # ellipse and two principal axes


def test_symmetric_stiffness_has_no_circle_and_uses_given_axes():
    fig0 = Figure()
    ax = fig0.add_subplot()
    fig = plot_stiffness_ellipse(Stiffness(np.diag([400.0, 100.0])), ax=ax)
    assert fig is fig0
    assert not [p for p in ax.patches if isinstance(p, Circle)]


def test_an_indefinite_ks_is_said_so_not_given_a_negative_size():
    """Issue 27, item 5: a reflex pathway's K may be indefinite; its caption names the eigenvalues."""
    fig = plot_stiffness_ellipse(Stiffness([[120.0, 30.0], [30.0, -40.0]]))
    text = " ".join(t.get_text() for t in fig.axes[0].texts)
    assert "indefinite (eigenvalues 125, -45.4 N/m)" in text and "size" not in text
    definite = " ".join(t.get_text() for t in plot_stiffness_ellipse(Stiffness(np.diag([4.0, 1.0]))).axes[0].texts)
    assert "size 12.6" in definite and "indefinite" not in definite
