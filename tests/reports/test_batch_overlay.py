"""Issue 29, item 2: the batch page draws every recording's stiffness ellipse on common axes, a panel per
posture, coloured by condition."""

import numpy as np

from reports.plots import plot_ellipses_by_posture
from tests.reports.test_figures_print import check_print


def _row(K, posture, condition, **extra):
    return {"dof": 2, "Kxx": K[0][0], "Kxy": K[0][1], "Kyx": K[1][0], "Kyy": K[1][1], "posture": posture,
            "condition": condition, **extra}


def test_one_panel_per_posture_and_each_curve_is_the_image_of_the_unit_circle():
    rows = [_row([[300, 40], [0, 200]], "q = (45, 90) deg", "pre"), _row([[320, 10], [30, 210]], "q = (45, 90) deg", "post"),
            _row([[500, 0], [0, 150]], "q = (30, 60) deg", "pre"),
            _row([[1, 0], [0, 1]], "q = (30, 60) deg", "pre", error="damaged"),  # error rows are left out
            {"dof": 3, "Kxx": 1.0}]  # and 3-D ones
    fig = plot_ellipses_by_posture(rows)
    axes = [ax for ax in fig.axes if ax.lines]
    curves = [[ln for ln in ax.lines if len(ln.get_xydata()) > 2] for ax in axes]  # not the zero lines
    assert [len(c) for c in curves] == [2, 1]
    assert "2 recording(s)" in axes[0].get_title() and "q = (30, 60) deg" in axes[1].get_title()
    ks = np.array([[300, 20], [20, 200]], dtype=float)  # Ks of the first row
    curve = curves[0][0].get_xydata()
    np.testing.assert_allclose(np.hypot(*np.linalg.solve(ks, curve.T)), 1.0, atol=1e-9)
    assert axes[0].get_xlim() == axes[1].get_xlim()  # common axes
    assert curves[0][0].get_color() != curves[0][1].get_color()  # two conditions, two colours
    check_print(fig, "ellipses by posture")
    assert plot_ellipses_by_posture([{"dof": 3}]) is None
