"""The report's F*-against-mass labels and ticks: no two labels overlap however dense the cluster, the objects far
from the fit are the ones labelled first, and the ticks are plain numbers (never 4x10^1)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.text import Text

from forcepool.datasets.figure_labels import far_from_fit_first, place_labels, plain_number, plain_ticks


def _axes(mass_g: np.ndarray, f_star_n: np.ndarray) -> tuple[Figure, object]:
    figure = Figure(figsize=(7.5, 5.0), dpi=120, layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    axes.scatter(mass_g, f_star_n, s=28, label="objects")
    axes.set_xscale("log")
    axes.set_yscale("log")
    axes.legend(loc="upper left")
    return figure, axes


def _dense_cluster() -> tuple[np.ndarray, np.ndarray, list[str]]:
    """40 objects, 30 of them packed around 600 g and 8.75 N (the "mustaro power_drill" pile), and 10 spread out."""
    rng = np.random.default_rng(3)
    mass_g = np.concatenate([rng.uniform(560, 640, 30), np.geomspace(5, 2000, 10)])
    f_star_n = np.concatenate([rng.uniform(8.0, 9.5, 30), np.geomspace(0.25, 20, 10)])
    f_star_n[35] = 0.5  # far below the trend: an outlier that must get its label
    return mass_g, f_star_n, [f"object_{i:02d}_label" for i in range(len(mass_g))]


def test_labels_of_a_dense_cluster_never_overlap_and_stay_in_the_frame() -> None:
    mass_g, f_star_n, ids = _dense_cluster()
    figure, axes = _axes(mass_g, f_star_n)
    order = far_from_fit_first(mass_g, f_star_n, logarithmic=True)
    placed = place_labels(axes, mass_g, f_star_n, ids, order)
    figure.canvas.draw()  # draw as the report saves it, then measure what was drawn
    renderer = figure.canvas.get_renderer()
    boxes = [Text.get_window_extent(label, renderer) for label in placed]
    assert 10 <= len(placed) < len(ids)  # the spread-out ones fit, the pile cannot all
    for i, first in enumerate(boxes):
        for second in boxes[i + 1:]:
            assert not first.overlaps(second), (first, second)
    frame = axes.get_window_extent(renderer)
    legend = axes.get_legend().get_window_extent(renderer)
    for box in boxes:
        assert frame.x0 <= box.x0 and box.x1 <= frame.x1 and frame.y0 <= box.y0 and box.y1 <= frame.y1
        assert not box.overlaps(legend)
    assert "object_35_label" in {label.get_text() for label in placed}  # the outlier is labelled


def test_far_from_fit_first_puts_the_outlier_first() -> None:
    mass_g = np.array([10.0, 100.0, 1000.0, 50.0])
    f_star_n = np.array([0.1, 1.0, 10.0, 5.0])  # the last is ten times its trend
    assert far_from_fit_first(mass_g, f_star_n, logarithmic=True)[0] == 3
    assert list(far_from_fit_first(np.array([1.0]), np.array([2.0]), logarithmic=False)) == [0]


@pytest.mark.parametrize(("value", "text"), [(40.0, "40"), (1384.0, "1384"), (0.25, "0.25"), (0.5, "0.5"),
                                             (3.0, "3"), (0.0, "0"), (2.5, "2.5"), (100000.0, "100000")])
def test_plain_number(value: float, text: str) -> None:
    assert plain_number(value) == text


def test_a_small_pool_has_plain_ticks() -> None:
    """Five objects between 8 and 97 g: matplotlib's own log ticks would read 2x10^1, 4x10^1."""
    mass_g = np.array([8.0, 29.0, 58.0, 68.0, 97.0])
    f_star_n = np.array([0.25, 0.5, 0.75, 1.25, 1.75])
    figure, axes = _axes(mass_g, f_star_n)
    plain_ticks(axes, logarithmic=True)
    figure.canvas.draw()
    texts = [t.get_text() for axis in (axes.xaxis, axes.yaxis) for t in axis.get_ticklabels(which="both")]
    shown = [t for t in texts if t]
    assert len(shown) >= 4
    assert all(re.fullmatch(r"\d+(\.\d+)?", t) for t in shown), shown
    assert "20" in shown or "40" in shown


def test_linear_axes_have_no_offset_or_exponent() -> None:
    figure = Figure()
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    axes.plot([100000.0, 100001.0], [0.0, 1e-5])
    plain_ticks(axes, logarithmic=False)
    figure.canvas.draw()
    assert axes.xaxis.get_offset_text().get_text() == "" and axes.yaxis.get_offset_text().get_text() == ""
    assert all("e" not in t.get_text() for t in axes.yaxis.get_ticklabels())
