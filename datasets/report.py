"""Reports of a pool: the figures and tables that show what was measured, for a README, a paper or a sanity check.

:func:`write_report` writes into one directory:

- ``f_star_vs_mass.png``: F* against mass, one colour per category, with lines of constant Coulomb coefficient:
  an object of mass m held by friction mu needs the grasp force F_grasp = m g / mu (F_weight = mu F_grasp), drawn
  for mu in :data:`MU_LINES`. Points far below the mu = 1 line, or far above the mu = 0.3 one, deserve a look.
- ``f_star_per_category.png``: the distribution of F* in each of the paper's six categories.
- ``trial_force_spread.png``: each object's trial forces, their range, and the F* taken from them, so that an
  object whose trials disagree stands out.
- ``categories.csv`` and ``summary.md``: the table per category (:func:`category_table`), the markdown one with
  the figures linked; ``objects.csv``: one row per measured object (:func:`object_table`).

matplotlib is imported only when figures are drawn (it costs half a second), and always draws with the Agg
backend into files: it never opens a window and never touches pyplot's global state.

This module is data only: it imports nothing of drivers, sim or collector.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from forcepool.datasets.catalog import CATEGORIES
from forcepool.datasets.figure_labels import far_from_fit_first, place_labels, plain_ticks
from forcepool.datasets.pool import Pool
from forcepool.datasets.pool_table import load_pool_table
from forcepool.datasets.records import SessionStatus
from forcepool.protocols.errors import ConfigurationError, PoolError

if TYPE_CHECKING:  # pandas and matplotlib are imported when used
    import pandas as pd
    from matplotlib.figure import Figure

__all__ = [
    "CATEGORY_COLUMNS",
    "GRAVITY_M_S2",
    "MU_LINES",
    "OBJECT_COLUMNS",
    "Report",
    "category_table",
    "markdown_table",
    "object_table",
    "write_report",
]

GRAVITY_M_S2 = 9.81
#: The Coulomb coefficients drawn as lines F_grasp = m g / mu on the F*-against-mass figure.
MU_LINES: tuple[float, ...] = (0.3, 0.5, 1.0)
UNCATEGORISED = "uncategorised"
ALL = "all"
#: Columns of the table per category. objects: objects with any session; measured: with an F*; verified: with an
#: F* that lifts prove (verification lifts, or teleoperation's accepted evidence); failures: objects
#: the automatic protocol failed on at least once (a session that needs teleoperation); pending: objects still
#: without an F*; teleop_pct: the share of measured objects whose F* was found by teleoperation.
CATEGORY_COLUMNS = ["category", "objects", "measured", "verified", "f_star_min_n", "f_star_median_n",
                    "f_star_max_n", "failures", "pending", "teleop_pct"]
#: Columns of the table per measured object. trial_spread_n is the largest trial force minus the smallest;
#: apparent_mu is m g / F*, the Coulomb coefficient at which F* would just hold the object's weight.
OBJECT_COLUMNS = ["id", "name", "category", "mass_g", "f_star_n", "f_star_verified",
                  "n_trials", "trial_min_n", "trial_max_n",
                  "trial_spread_n", "apparent_mu", "source", "n_sessions"]
FIGURE_NAMES = ("f_star_vs_mass", "f_star_per_category", "trial_force_spread")
_DPI = 120
#: The trial-spread figure has a row per object; past this many it shows the objects with the widest spread (a
#: figure a row per object grows without bound: 26,000 px tall at 1,000 objects), and objects.csv has them all.
SPREAD_FIGURE_MAX_OBJECTS = 60


def _category_of(value: Any) -> str:
    return value if isinstance(value, str) and value else UNCATEGORISED


def _ordered(categories: set[str]) -> list[str]:
    return [c for c in CATEGORIES if c in categories] + sorted(categories - set(CATEGORIES))


def object_table(pool_table: pd.DataFrame) -> pd.DataFrame:
    """One row per measured object of a pool table (from load_pool_table), sorted by category then F*.

    Columns OBJECT_COLUMNS: forces in N, mass in g; trial statistics are NaN for an object without trial forces
    (an imported one).
    """
    import pandas as pd

    rows = []
    for row in pool_table.itertuples(index=False):
        forces = [float(f) for f in (row.trial_forces_n if row.trial_forces_n is not None else [])]
        mass_g = float(row.mass_g) if row.mass_g is not None else math.nan
        f_star = float(row.f_star_n)
        rows.append({
            "id": row.id, "name": row.name, "category": _category_of(row.category), "mass_g": mass_g,
            "f_star_n": f_star, "f_star_verified": bool(row.f_star_verified), "n_trials": len(forces),
            "trial_min_n": min(forces) if forces else math.nan, "trial_max_n": max(forces) if forces else math.nan,
            "trial_spread_n": max(forces) - min(forces) if forces else math.nan,
            "apparent_mu": mass_g / 1000.0 * GRAVITY_M_S2 / f_star if f_star > 0 else math.nan,
            "source": row.source, "n_sessions": int(row.n_sessions),
        })
    table = pd.DataFrame(rows, columns=OBJECT_COLUMNS)
    order = {c: i for i, c in enumerate(_ordered(set(table["category"])))}
    table["_order"] = table["category"].map(order)
    return table.sort_values(["_order", "f_star_n", "id"]).drop(columns="_order").reset_index(drop=True)


def category_table(pool_root: Path) -> pd.DataFrame:
    """The table per category of the pool at pool_root (columns CATEGORY_COLUMNS), the paper's six categories in
    their order (those with objects), then any others, then the row "all".

    F* statistics are over the measured objects (NaN where none is); the category of an object that was never
    measured comes from its latest session's catalog snapshot. Raises PoolError for a pool with no session.
    """
    import pandas as pd

    pool = Pool(Path(pool_root))
    measured = load_pool_table(pool.root)
    sessions = pool.sessions()
    if not sessions:
        raise PoolError(f"{pool.root}: the pool is empty (no sessions); nothing to report")
    category: dict[str, str] = {}
    failed: set[str] = set()
    for session in sessions:  # oldest first: the latest snapshot wins
        category[session.object_id] = _category_of(session.object.get("category"))
        if session.status == SessionStatus.NEEDS_TELEOP:
            failed.add(session.object_id)
    f_star = dict(zip(measured["id"], measured["f_star_n"].astype(float), strict=True))
    source = dict(zip(measured["id"], measured["source"], strict=True))
    verified = dict(zip(measured["id"], measured["f_star_verified"], strict=True))

    def row(name: str, ids: list[str]) -> dict[str, Any]:
        forces = [f_star[i] for i in ids if i in f_star]
        teleop = sum(1 for i in ids if source.get(i) == "teleop")
        return {"category": name, "objects": len(ids), "measured": len(forces),
                "f_star_min_n": min(forces) if forces else math.nan,
                "f_star_median_n": float(np.median(forces)) if forces else math.nan,
                "f_star_max_n": max(forces) if forces else math.nan,
                "verified": sum(1 for i in ids if verified.get(i)),
                "failures": sum(1 for i in ids if i in failed), "pending": sum(1 for i in ids if i not in f_star),
                "teleop_pct": 100.0 * teleop / len(forces) if forces else math.nan}

    rows = [row(name, sorted(i for i, c in category.items() if c == name))
            for name in _ordered(set(category.values()))]
    rows.append(row(ALL, sorted(category)))
    return pd.DataFrame(rows, columns=CATEGORY_COLUMNS)


def _cell(value: Any, digits: int) -> str:
    if isinstance(value, float):
        return "-" if math.isnan(value) else f"{value:.{digits}f}"
    return str(value)


_HEADINGS = {"category": "category", "objects": "objects", "measured": "measured", "verified": "verified",
             "f_star_min_n": "F* min (N)",
             "f_star_median_n": "F* median (N)", "f_star_max_n": "F* max (N)", "failures": "failures",
             "pending": "pending", "teleop_pct": "teleop (%)"}


def markdown_table(table: pd.DataFrame, headings: dict[str, str] | None = None, digits: int = 2) -> str:
    """A DataFrame as a GitHub markdown table (floats to digits decimals, NaN as "-"), headings renamed by
    headings where given; numeric columns right-aligned."""
    headings = headings or {}
    columns = list(table.columns)
    lines = ["| " + " | ".join(headings.get(c, c) for c in columns) + " |",
             "|" + "|".join("---:" if table[c].dtype.kind in "iuf" else "---" for c in columns) + "|"]
    for values in table.itertuples(index=False):
        lines.append("| " + " | ".join(_cell(v, digits) for v in values) + " |")
    return "\n".join(lines) + "\n"


# -- figures ------------------------------------------------------------------------------------------------------
def _new_figure(width_in: float, height_in: float) -> Figure:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width_in, height_in), dpi=_DPI, layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def _colours(categories: list[str]) -> dict[str, Any]:
    from matplotlib import colormaps

    palette = colormaps["tab10"]
    fixed = {c: palette(i) for i, c in enumerate(CATEGORIES)}
    extra = [c for c in categories if c not in fixed]
    fixed.update({c: palette(len(CATEGORIES) + i) for i, c in enumerate(extra)})
    return fixed


def _save(figure: Figure, path: Path) -> Path:
    try:
        figure.savefig(path, dpi=_DPI)
    except OSError as exc:
        raise ConfigurationError(f"{path}: cannot write the figure: {exc}") from None
    return path


def _no_data(axes: Any, text: str) -> None:
    axes.text(0.5, 0.5, text, ha="center", va="center", transform=axes.transAxes, color="0.4")


def _plot_f_star_vs_mass(objects: pd.DataFrame, colours: dict[str, Any], path: Path) -> Path:
    figure = _new_figure(7.5, 5.0)
    axes = figure.add_subplot()
    weighed = objects[np.isfinite(objects["mass_g"].to_numpy(dtype=float))]
    if weighed.empty:
        _no_data(axes, "no measured object with a mass")
    else:
        mass_g = weighed["mass_g"].to_numpy(dtype=float)
        f_star = weighed["f_star_n"].to_numpy(dtype=float)
        logarithmic = bool((mass_g > 0).all() and (f_star > 0).all())
        low = mass_g.min() / 1.5 if logarithmic else 0.0
        high = mass_g.max() * 1.5 if logarithmic else max(mass_g.max() * 1.1, 1.0)
        grid_g = np.geomspace(max(low, 1e-3), high, 100) if logarithmic else np.linspace(low, high, 100)
        for mu, style in zip(MU_LINES, ("--", "-.", ":", (0, (5, 1, 1, 1)), (0, (1, 3))), strict=False):
            axes.plot(grid_g, grid_g / 1000.0 * GRAVITY_M_S2 / mu, linestyle=style, color="0.35", linewidth=1,
                      label=f"m g / mu, mu = {mu:g}")
        for name, part in weighed.groupby("category", sort=False):
            axes.scatter(part["mass_g"], part["f_star_n"], s=28, color=colours[str(name)], label=str(name),
                         edgecolor="black", linewidth=0.4, zorder=3)
        if logarithmic:
            axes.set_xscale("log")
            axes.set_yscale("log")
            axes.set_ylim(f_star.min() / 2, f_star.max() * 2)
        axes.set_xlim(grid_g[0], grid_g[-1])
        axes.legend(fontsize=7, loc="upper left")
    axes.set_xlabel("mass (g)")
    axes.set_ylabel("F* (N)")
    axes.set_title("Minimum grasp force against mass (lines: F_grasp = m g / mu)")
    axes.grid(True, which="both", alpha=0.25)
    if not weighed.empty:
        _label_and_tick(axes, weighed)
    return _save(figure, path)


def _label_and_tick(axes: Any, weighed: pd.DataFrame) -> None:
    """The F*-against-mass figure's ticks as plain numbers, and its points labelled with their ids without overlap,
    the objects farthest from the fit first (a label with no room is left out; see forcepool.datasets.figure_labels).
    Called last: the labels are placed against the final layout."""
    mass_g = weighed["mass_g"].to_numpy(dtype=float)
    f_star = weighed["f_star_n"].to_numpy(dtype=float)
    logarithmic = axes.get_xscale() == "log"
    plain_ticks(axes, logarithmic)
    place_labels(axes, mass_g, f_star, [str(i) for i in weighed["id"]], far_from_fit_first(mass_g, f_star, logarithmic))


def _plot_f_star_per_category(objects: pd.DataFrame, colours: dict[str, Any], path: Path) -> Path:
    figure = _new_figure(7.5, 4.5)
    axes = figure.add_subplot()
    categories = _ordered(set(objects["category"]))
    if not categories:
        _no_data(axes, "no measured object")
    rng = np.random.default_rng(0)  # jitter only: the same figure every time
    for position, name in enumerate(categories, start=1):
        forces = objects.loc[objects["category"] == name, "f_star_n"].to_numpy(dtype=float)
        axes.boxplot([forces], positions=[position], widths=0.5, showfliers=False,
                     medianprops={"color": "black"}, boxprops={"color": "0.4"}, whiskerprops={"color": "0.4"},
                     capprops={"color": "0.4"})
        axes.scatter(position + rng.uniform(-0.15, 0.15, forces.size), forces, s=22, color=colours[name],
                     edgecolor="black", linewidth=0.4, zorder=3)
    axes.set_xticks(range(1, len(categories) + 1))
    axes.set_xticklabels([f"{c}\n(n={int((objects['category'] == c).sum())})" for c in categories], fontsize=8)
    axes.set_ylabel("F* (N)")
    axes.set_title("Minimum grasp force per category")
    axes.grid(True, axis="y", alpha=0.25)
    return _save(figure, path)


def spread_figure_objects(objects: pd.DataFrame) -> pd.DataFrame:
    """The rows of the object table the trial-spread figure shows: all of them, or past
    SPREAD_FIGURE_MAX_OBJECTS those with the widest trial spread, still in the table's (category) order."""
    if len(objects) <= SPREAD_FIGURE_MAX_OBJECTS:
        return objects
    widest = objects["trial_spread_n"].fillna(-1.0).sort_values(ascending=False, kind="stable")
    return objects.loc[sorted(widest.index[:SPREAD_FIGURE_MAX_OBJECTS])]


def _plot_trial_spread(objects: pd.DataFrame, pool_table: pd.DataFrame, colours: dict[str, Any],
                       path: Path) -> Path:
    trial_forces = dict(zip(pool_table["id"], pool_table["trial_forces_n"], strict=True))
    total = len(objects)
    objects = spread_figure_objects(objects)
    count = len(objects)
    figure = _new_figure(7.5, max(2.5, 0.6 + 0.22 * count))
    axes = figure.add_subplot()
    if count == 0:
        _no_data(axes, "no measured object")
    for y, row in enumerate(objects.itertuples(index=False)):
        forces = np.asarray(trial_forces.get(row.id) or [], dtype=float)
        colour = colours[row.category]
        if forces.size:
            axes.hlines(y, forces.min(), forces.max(), color=colour, linewidth=2, alpha=0.6)
            axes.scatter(forces, np.full(forces.size, y), s=14, color=colour, edgecolor="black", linewidth=0.3,
                         zorder=3)
        axes.scatter([row.f_star_n], [y], marker="|", s=120, color="black", zorder=4)
    if count:
        from matplotlib.lines import Line2D

        shown = _ordered(set(objects["category"]))
        axes.legend([Line2D([], [], marker="o", linestyle="", color=colours[c]) for c in shown], shown, fontsize=7,
                    loc="upper left", bbox_to_anchor=(1.01, 1.0))  # outside: no object's row is hidden
    axes.set_yticks(range(count))
    axes.set_yticklabels([str(i) for i in objects["id"]], fontsize=7)
    axes.set_ylim(-0.7, max(count, 1) - 0.3)
    axes.invert_yaxis()
    axes.set_xlabel("grasp force (N): trials (dots), their range (bar), F* (black tick)")
    axes.set_title("Spread of the trial forces per object" if count == total else
                   f"Spread of the trial forces: the {count} objects of {total} with the widest spread")
    axes.grid(True, axis="x", alpha=0.25)
    return _save(figure, path)


# -- the whole report ---------------------------------------------------------------------------------------------
@dataclass
class Report:
    """What write_report wrote: the tables and the paths of every file (figures by name, and the tables)."""

    out_dir: Path
    categories: pd.DataFrame
    objects: pd.DataFrame
    figures: dict[str, Path] = field(default_factory=dict)
    files: dict[str, Path] = field(default_factory=dict)


def _summary_markdown(pool_root: Path, categories: pd.DataFrame, figures: dict[str, Path]) -> str:
    total = categories[categories["category"] == ALL].iloc[0]
    lines = [f"# Pool report: {pool_root}", "",
             f"{int(total['objects'])} objects, {int(total['measured'])} with an F*, "
             f"{int(total['failures'])} that the automatic protocol failed on, {int(total['pending'])} still "
             "without an F*.", "", "## Per category", "", markdown_table(categories, _HEADINGS),
             "failures: objects with a session that needs teleoperation; pending: objects without an F*; "
             "teleop: share of the measured objects whose F* was found by teleoperation.", "", "## Figures", ""]
    lines += [f"![{name}]({path.name})" for name, path in figures.items()]
    return "\n".join(lines) + "\n"


def write_report(pool_root: Path, out_dir: Path) -> Report:
    """Write the report of the pool at pool_root into out_dir (created if needed; files of the same names are
    replaced). Returns what was written. Raises PoolError for a missing or empty pool."""
    pool_root = Path(pool_root)
    out_dir = Path(out_dir)
    categories = category_table(pool_root)
    pool_table = load_pool_table(pool_root)
    objects = object_table(pool_table)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigurationError(f"{out_dir}: cannot create the report directory: {exc}") from None
    colours = _colours(_ordered(set(categories["category"]) - {ALL}))
    report = Report(out_dir=out_dir, categories=categories, objects=objects)
    report.figures["f_star_vs_mass"] = _plot_f_star_vs_mass(objects, colours, out_dir / "f_star_vs_mass.png")
    report.figures["f_star_per_category"] = _plot_f_star_per_category(
        objects, colours, out_dir / "f_star_per_category.png")
    report.figures["trial_force_spread"] = _plot_trial_spread(
        objects, pool_table, colours, out_dir / "trial_force_spread.png")
    try:
        report.files["categories_csv"] = out_dir / "categories.csv"
        categories.round(4).to_csv(report.files["categories_csv"], index=False)
        report.files["objects_csv"] = out_dir / "objects.csv"
        objects.round(4).to_csv(report.files["objects_csv"], index=False)
        report.files["summary_md"] = out_dir / "summary.md"
        report.files["summary_md"].write_text(_summary_markdown(pool_root, categories, report.figures),
                                              encoding="utf-8")
    except OSError as exc:
        raise ConfigurationError(f"{out_dir}: cannot write the report: {exc}") from None
    return report
