"""Issue 29, item 5: the main figures are fit to print at their default size. Each is drawn with Agg and
checked: no two tick labels of one axis overlap, no text runs past the figure's edge, and every axis that
shows data is labelled with a unit."""

import re

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.text import Text

from tests.reports.figure_cases import FIGURES, frf_fit

pytestmark = pytest.mark.xdist_group("figures_print")

UNIT = re.compile(r"\([^)]*\)|\b(mm|N|N/m|Hz|deg|ms|N s/m|kg|rad|s|J|mJ)\b")


def _axes_of(ax):
    return [ax.xaxis, ax.yaxis] + ([ax.zaxis] if hasattr(ax, "zaxis") else [])


def _tick_labels(axis):
    """The tick labels the axis drew (those inside its view interval), visible and non-empty. Read from the
    ticks as drawn: asking the axis to update its ticks again would move a 3-D axis's labels."""
    lo, hi = sorted(axis.get_view_interval())
    tol = 1e-9 * max(abs(lo), abs(hi), 1.0)
    out = []
    for ticks, locs in ((axis.majorTicks, axis.get_majorticklocs()), (axis.minorTicks, axis.get_minorticklocs())):
        for tick in ticks[:len(locs)]:
            if not lo - tol <= tick.get_loc() <= hi + tol:
                continue
            out.extend(t for t in (tick.label1, tick.label2) if t.get_visible() and t.get_text().strip())
    return out


def _texts(fig: Figure):
    """Every drawn, non-empty text of the figure: titles, axis labels, tick labels, annotations, legends."""
    ticks, drawn = set(), set()
    for ax in fig.axes:
        for axis in _axes_of(ax):
            for tick in axis.majorTicks + axis.minorTicks:
                ticks.update({id(tick.label1), id(tick.label2)})
            drawn.update(id(t) for t in _tick_labels(axis))
    seen = []
    for t in fig.findobj(Text):
        if id(t) in ticks and id(t) not in drawn:
            continue
        if t.get_visible() and t.get_text().strip() and getattr(t, "figure", None) is not None:
            seen.append(t)
    return seen


def _draw(fig: Figure):
    FigureCanvasAgg(fig)
    fig.canvas.draw()
    return fig.canvas.get_renderer()


def check_print(fig: Figure, name: str) -> None:
    renderer = _draw(fig)
    box = fig.bbox
    problems = []
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        for axis in _axes_of(ax):
            labels = _tick_labels(axis)
            extents = [t.get_window_extent(renderer) for t in labels]
            for a in range(len(extents)):
                for b in range(a + 1, len(extents)):
                    if extents[a].overlaps(extents[b]):
                        problems.append(f"{name}: tick labels {labels[a].get_text()!r} and "
                                        f"{labels[b].get_text()!r} of {ax.get_title()!r} overlap")
        has_data = bool(ax.lines or ax.collections or ax.patches or ax.images)
        if has_data:
            for axis in _axes_of(ax):
                label = axis.get_label_text()
                if axis.get_visible() and _tick_labels(axis) and not UNIT.search(label):
                    problems.append(f"{name}: axis of {ax.get_title()!r} has no unit in its label {label!r}")
    for t in _texts(fig):
        ext = t.get_window_extent(renderer)
        if ext.width == 0 or ext.height == 0:
            continue
        if ext.x0 < box.x0 - 1 or ext.y0 < box.y0 - 1 or ext.x1 > box.x1 + 1 or ext.y1 > box.y1 + 1:
            problems.append(f"{name}: text {t.get_text()!r} extends beyond the figure")
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("name", list(FIGURES))
def test_figure_is_fit_to_print(name):
    """Issue 29, item 5: every figure of reports/plots*.py (figure_cases.FIGURES: the plane's, a joint's and
    space's stiffness, the impedance and impulse responses, the cascade and its delay profile, the posture
    overlay and the arm, mobility, the time course, residuals, the batch's curl scatter)."""
    check_print(FIGURES[name](), name)


def test_frf_phase_is_unwrapped():
    from reports.plots_impedance import plot_frf

    fig = plot_frf(frf_fit())
    # the phases are unwrapped: no jump of nearly 360 deg between neighbouring frequencies
    for ax in fig.axes[1:-1:2]:
        for line in ax.get_lines():
            y = line.get_ydata()
            assert np.all(np.abs(np.diff(y)) < 180.0), ax.get_title()
        # and the model's phase is drawn next to the estimate's, not a whole turn away (-180 and 180 deg)
        estimate, model = (line.get_ydata() for line in ax.get_lines()[:2])
        assert abs(model[0] - estimate[0]) <= 180.0, ax.get_title()
