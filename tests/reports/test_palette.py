"""Issue 29, item 5: one colour-blind-safe palette (Okabe-Ito, `reports.plots.PALETTE`) in every figure. Each
figure of reports/plots*.py is drawn and every colour it actually drew is read back from its artists (lines
and markers, patches, collections, texts): each is a palette colour, a grey (frames, zero lines, bands,
black and white) or, for a colour-mapped surface, the one colour map `COLORMAP`."""

import numpy as np
import pytest
from matplotlib.artist import Artist
from matplotlib.collections import Collection
from matplotlib.colors import ListedColormap, to_hex, to_rgba_array
from matplotlib.contour import ContourSet
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.text import Text

from reports.plots import COLORMAP, PALETTE
from tests.reports.figure_cases import FIGURES
from tests.reports.test_figures_print import _draw

pytestmark = pytest.mark.xdist_group("figures_print")

OKABE_ITO = {"#000000", "#e69f00", "#56b4e9", "#009e73", "#f0e442", "#0072b2", "#d55e00", "#cc79a7"}


def _colours(artist: Artist) -> list:
    """The RGBA colours `artist` drew (an unfilled face or a zero-width edge draws nothing)."""
    out = []
    if isinstance(artist, Line2D):
        if artist.get_linestyle() not in ("None", "", " ") and artist.get_linewidth() > 0:
            out.append(artist.get_color())
        if artist.get_marker() not in (None, "None", "", " "):
            out += [artist.get_markerfacecolor(), artist.get_markeredgecolor()]
    elif isinstance(artist, Patch):
        if artist.get_fill():
            out.append(artist.get_facecolor())
        if artist.get_linewidth() > 0:
            out.append(artist.get_edgecolor())
    elif isinstance(artist, Collection):
        out += list(artist.get_facecolors())
        widths = np.atleast_1d(artist.get_linewidths())
        if widths.size and widths.max() > 0:
            out += list(artist.get_edgecolors())
    elif isinstance(artist, Text) and artist.get_text().strip():
        out.append(artist.get_color())
    return out


def off_palette(fig: Figure) -> tuple[set[str], set[str], set[str]]:
    """(colours off the palette, palette colours used, colour maps used) of the drawn figure."""
    _draw(fig)
    off, used, maps = set(), set(), set()
    mapped_labels = set()  # a colour-mapped contour's labels take the map's colours
    for cs in fig.findobj(lambda a: isinstance(a, ContourSet)):
        mapped_labels.update(id(t) for t in getattr(cs, "labelTexts", []))
    for artist in fig.findobj(lambda a: a.get_visible()):
        if id(artist) in mapped_labels:
            continue
        colours = _colours(artist)
        if isinstance(artist, Collection) and artist.get_array() is not None:  # colour-mapped
            cmap = artist.get_cmap()
            if not isinstance(cmap, ListedColormap) or cmap.name in ("viridis", "cividis", "magma", "plasma",
                                                                     "inferno"):
                maps.add(cmap.name)
                continue
            colours = list(cmap.colors)  # contours drawn in given colours (colors="k"): those colours
        for rgba in colours:
            for r, g, b, a in to_rgba_array(rgba):
                if a == 0:
                    continue
                if abs(r - g) < 1e-6 and abs(g - b) < 1e-6:  # grey, black or white
                    continue
                (used if to_hex((r, g, b)) in OKABE_ITO else off).add(to_hex((r, g, b)))
    return off, used, maps


def test_the_palette_is_okabe_ito():
    assert {c.lower() for c in PALETTE} == OKABE_ITO and len(PALETTE) == 8
    assert COLORMAP in ("viridis", "cividis")


def test_a_default_colour_is_caught():
    """The check reads what was drawn: matplotlib's default cycle (tab10) is not the palette."""
    fig = Figure()
    ax = fig.add_subplot()
    ax.plot([0, 1], [0, 1])
    ax.fill_between([0, 1], [0, 0], [1, 1], color=PALETTE[0], alpha=0.3)
    off, used, _ = off_palette(fig)
    assert off == {"#1f77b4"} and used == {PALETTE[0].lower()}


@pytest.mark.parametrize("name", list(FIGURES))
def test_every_colour_drawn_is_from_the_palette(name):
    off, used, maps = off_palette(FIGURES[name]())
    assert not off, f"{name}: colours off the palette {sorted(off)}"
    assert used or maps, f"{name}: no colour drawn at all"
    assert maps <= {COLORMAP}, maps
