"""Point labels that never overlap, and plain tick labels, for the report's scatter figures.

:func:`place_labels` labels the points of a scatter in order of priority (the objects far from the fit first, see
:func:`far_from_fit_first`): each label goes beside its point if there is room, else a little further out with a
leader line, else it is left out. "Room" is checked in display space against the labels already placed, every
point's marker, the legend and the axes' frame, so that a dense cluster ("mustard" over "power_drill") shows the
labels that fit and no pile of text. :func:`plain_ticks` writes ticks as plain numbers (40, 0.5, 1384), never
``4x10^1``, on linear and logarithmic axes alike.

matplotlib is imported only when a figure is drawn, like the rest of forcepool.datasets.report.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.text import Annotation

__all__ = ["MAX_LABELS", "far_from_fit_first", "place_labels", "plain_number", "plain_ticks"]

#: At most this many labels are tried on one figure (the farthest from the fit first): a 10,000-object pool
#: labels its outliers, not every point.
MAX_LABELS = 60
#: Where a label may go, in points from its point: beside it first, then further out with a leader line.
_NEAR_PT = ((4, 3), (4, -3), (-4, 3), (-4, -3))
_FAR_PT = tuple((sign_x * dx, sign_y * dy) for dx, dy in ((12, 12), (22, 6), (6, 22), (28, 22), (36, 8))
                for sign_x in (1, -1) for sign_y in (1, -1))
_PAD_PX = 1.0


def far_from_fit_first(x: Sequence[float], y: Sequence[float], logarithmic: bool) -> np.ndarray:
    """The indices of the points, farthest from a straight-line fit of y on x first (in log-log when
    logarithmic), so that the objects that deserve a look are the ones labelled when not all labels fit."""
    xs = np.asarray(x, dtype=float)
    ys = np.asarray(y, dtype=float)
    if logarithmic:
        xs, ys = np.log(xs), np.log(ys)
    if len(xs) < 2 or np.ptp(xs) == 0:
        residual = np.abs(ys - np.mean(ys)) if len(ys) else ys
    else:
        slope, intercept = np.polyfit(xs, ys, 1)
        residual = np.abs(ys - (slope * xs + intercept))
    return np.argsort(-residual, kind="stable")


def _overlaps(box: Any, taken: np.ndarray) -> bool:
    """Whether a display-space box overlaps any row (x0, y0, x1, y1) of taken."""
    if not len(taken):
        return False
    return bool(np.any((box.x0 < taken[:, 2]) & (box.x1 > taken[:, 0])
                       & (box.y0 < taken[:, 3]) & (box.y1 > taken[:, 1])))


def place_labels(axes: Axes, x: Sequence[float], y: Sequence[float], texts: Sequence[str], order: Iterable[int],
                 *, marker_size_pt2: float = 28.0, fontsize: float = 6.0) -> list[Annotation]:
    """Label points (x, y, in data units) with texts, in the given order, none overlapping another label, a
    marker, the legend or the frame; return the labels placed (a label with no room is left out).

    Call it once the axes' scales, limits and legend are set: it settles the figure's layout first and then fixes
    it, so the positions it checks are the ones saved.
    """
    from matplotlib.text import Text

    figure = axes.get_figure(root=True)
    assert figure is not None
    engine = figure.get_layout_engine()
    if engine is not None:  # the layout settles here (without drawing every point) ...
        engine.execute(figure)
    figure.set_layout_engine("none")  # ... and stays: labels must not move the axes after they are checked
    renderer = figure.canvas.get_renderer()  # type: ignore[attr-defined]
    frame = axes.get_window_extent(renderer)
    points_px = axes.transData.transform(np.column_stack([np.asarray(x, float), np.asarray(y, float)]))
    radius_px = np.sqrt(marker_size_pt2) / 2 * figure.dpi / 72 + _PAD_PX
    boxes = [np.column_stack([points_px - radius_px, points_px + radius_px])]
    legend = axes.get_legend()
    if legend is not None:
        extent = legend.get_window_extent(renderer)
        boxes.append(np.array([[extent.x0, extent.y0, extent.x1, extent.y1]]))
    taken = np.concatenate(boxes)
    placed: list[Annotation] = []
    for index in list(order)[:MAX_LABELS]:
        label = _place_one(axes, (float(x[index]), float(y[index])), texts[index], frame, taken, fontsize, renderer)
        if label is not None:
            label.update_positions(renderer)
            box = Text.get_window_extent(label, renderer)
            taken = np.vstack([taken, [box.x0, box.y0, box.x1, box.y1]])
            placed.append(label)
    return placed


def _place_one(axes: Axes, point: tuple[float, float], text: str, frame: Any, taken: np.ndarray, fontsize: float,
               renderer: Any) -> Annotation | None:
    """The label of one point at the first place with room, or None.

    The text is measured once; each candidate place is then a shifted box (display pixels), so a point in a dense
    pool costs one measurement, not one drawn label per place tried.
    """
    from matplotlib.text import Text

    probe = axes.annotate(text, point, xytext=(0, 0), textcoords="offset points", ha="left", va="bottom",
                          fontsize=fontsize)
    probe.update_positions(renderer)  # where the text goes is settled at draw time otherwise
    measured = Text.get_window_extent(probe, renderer)  # the text alone, anchored at its point
    probe.remove()
    px_per_pt = renderer.points_to_pixels(1.0)
    for offset_pt in (*_NEAR_PT, *_FAR_PT):
        left, below = offset_pt[0] < 0, offset_pt[1] < 0
        shift_x = offset_pt[0] * px_per_pt - (measured.width if left else 0.0)
        shift_y = offset_pt[1] * px_per_pt - (measured.height if below else 0.0)
        box = measured.translated(shift_x, shift_y).padded(_PAD_PX)
        inside = frame.x0 <= box.x0 and box.x1 <= frame.x1 and frame.y0 <= box.y0 and box.y1 <= frame.y1
        if inside and not _overlaps(box, taken):
            leader = offset_pt not in _NEAR_PT
            return axes.annotate(
                text, point, xytext=offset_pt, textcoords="offset points", fontsize=fontsize, color="0.25",
                ha="right" if left else "left", va="top" if below else "bottom",
                arrowprops={"arrowstyle": "-", "color": "0.55", "linewidth": 0.5, "shrinkA": 0, "shrinkB": 3}
                if leader else None,
            )
    return None


def plain_number(value: float, _position: Any = None) -> str:
    """A tick value as a plain number: 40, 1384, 0.25 (never 4x10^1 or 1e+03)."""
    if value == 0:
        return "0"
    if abs(value) >= 1:
        return f"{value:.0f}" if float(value).is_integer() else f"{value:.4g}"
    return np.format_float_positional(value, precision=4, trim="-")


def plain_ticks(axes: Axes, logarithmic: bool) -> None:
    """Both axes' ticks written as plain numbers. On log axes the minor ticks are labelled only where matplotlib
    would label them (a range too narrow for two decades), in the same plain style."""
    from matplotlib.ticker import FuncFormatter, LogFormatter, ScalarFormatter

    class _PlainLogFormatter(LogFormatter):
        """matplotlib's choice of which log ticks to label, with plain numbers as their text."""

        def __call__(self, x: float, pos: Any = None) -> str:
            return plain_number(x) if super().__call__(x, pos) else ""

    for axis in (axes.xaxis, axes.yaxis):
        if logarithmic:
            axis.set_major_formatter(FuncFormatter(plain_number))
            axis.set_minor_formatter(_PlainLogFormatter(labelOnlyBase=False, minor_thresholds=(2, 0.5)))
        else:
            formatter = ScalarFormatter(useOffset=False)
            formatter.set_scientific(False)
            axis.set_major_formatter(formatter)
