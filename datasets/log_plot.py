"""A picture of one trial from its MCAP log: what the fingers felt, when the object slipped, what the gripper and the
arm did, against time. For looking into a trial whose force is surprising, or one the protocol failed on.

:func:`plot_trial_log` draws three panels sharing the time axis (seconds after the log's epoch):

1. the grasp force (sum of the fingers) and each finger's normal force, in N, with the slip events (red lines),
   the tightenings (triangles) and the trial's force where the log gives an outcome;
2. the inter-finger gap and the commanded gap, in mm, with the tightenings;
3. the arm's lift height, in mm.

The protocol's states are shaded behind every panel. matplotlib is imported only here, and draws with the Agg
backend into a file (no window, no pyplot state).

This module is data only: it imports nothing of drivers, sim or collector.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from forcepool.datasets.trial_log import TrialLog, read_trial_log
from forcepool.protocols.errors import ConfigurationError, PoolError

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["MCAP_MAGIC", "check_mcap_file", "default_plot_path", "plot_trial_log"]

#: The first 8 bytes of every MCAP file.
MCAP_MAGIC = b"\x89MCAP0\r\n"
_DPI = 120
# States shaded in the panels (the others, short or idle, are left white).
_STATE_COLOURS = {"closing": "#dbe9f6", "lifting": "#e2f0d9", "settling": "#fff2cc", "lowering": "#f2e0ec"}


def check_mcap_file(path: Path) -> Path:
    """Check that path is an existing file that starts like an MCAP file; raise ConfigurationError otherwise."""
    path = Path(path)
    if not path.exists():
        raise ConfigurationError(f"{path}: no such trial log")
    if not path.is_file():
        raise ConfigurationError(f"{path}: not a file (a trial log is one .mcap file per trial)")
    try:
        with open(path, "rb") as stream:
            head = stream.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise ConfigurationError(f"{path}: cannot read the trial log: {exc}") from None
    if head != MCAP_MAGIC:
        raise ConfigurationError(f"{path}: not an MCAP file (it does not start with the MCAP magic bytes)")
    return path


def default_plot_path(log: TrialLog, directory: Path = Path(".")) -> Path:
    """Where `collect log plot` writes when not told: ``<object id>-<session id>-<log name>.png`` in directory
    (parts the log's place in a pool or its metadata do not give are left out), so that plots of different
    objects and sessions do not collide."""
    parts: list[str] = []
    object_id = log.metadata.get("object", {}).get("id")
    if isinstance(object_id, str) and object_id:
        parts.append(object_id)
    session_dir = log.path.absolute().parent.parent  # <session>/logs/trial-<n>.mcap
    if log.path.absolute().parent.name == "logs" and session_dir.parent.name == "sessions":
        parts.append(session_dir.name)
    parts.append(log.path.stem)
    return Path(directory) / ("-".join(parts) + ".png")


def _state_spans(log: TrialLog, end_s: float) -> list[tuple[str, float, float]]:
    transitions = [(float(e["t_s"]), e.get("state_to")) for e in log.events if e.get("kind") == "transition"]
    if not transitions:  # a log cut short before its first transition: nothing to shade
        return []
    spans = []
    for (start_s, state), (stop_s, _next) in zip(transitions, transitions[1:] + [(end_s, None)], strict=True):
        if isinstance(state, str) and stop_s > start_s:
            spans.append((state, start_s, stop_s))
    return spans


def _shade(axes: Axes, spans: list[tuple[str, float, float]]) -> None:
    for state, start_s, stop_s in spans:
        colour = _STATE_COLOURS.get(state)
        if colour is not None:
            axes.axvspan(start_s, stop_s, color=colour, alpha=0.8, linewidth=0, zorder=0)


def _title(log: TrialLog) -> str:
    obj = log.metadata.get("object", {})
    trial = log.metadata.get("trial", {})
    name = obj.get("name") or obj.get("id") or log.path.stem
    title = f"{name}: trial {trial.get('index', '?')}" if "index" in trial else str(name)
    outcomes = [e for e in log.events if e.get("kind") == "outcome"]
    if outcomes:
        title += f" ({outcomes[-1].get('text', '')})"
    if not log.complete:
        title += " [log cut short]"
    return title


def plot_trial_log(log_path: Path, out_path: Path | None = None) -> Path:
    """Draw the trial log at log_path as a PNG at out_path (default :func:`default_plot_path` in the current
    directory; its folder is created) and return the PNG's path.

    Raises ConfigurationError for a missing file or one that is not MCAP, PoolError for an MCAP file that is not a
    readable trial log or holds no tactile readings.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    log = read_trial_log(check_mcap_file(Path(log_path)))
    if log.tactile.empty:
        raise PoolError(f"{log.path}: the trial log holds no tactile readings; nothing to plot")
    out = Path(out_path) if out_path is not None else default_plot_path(log)
    if out.suffix.lower() != ".png":
        raise ConfigurationError(f"{out}: the plot is a PNG; give a file name ending in .png")

    times = [frame["t_s"] for frame in (log.tactile, log.gripper_state, log.arm_state) if not frame.empty]
    start_s = min(float(t.min()) for t in times)
    end_s = max(float(t.max()) for t in times)
    spans = _state_spans(log, end_s)
    figure = Figure(figsize=(9.0, 7.0), dpi=_DPI, layout="constrained")
    FigureCanvasAgg(figure)
    force_axes, gap_axes, height_axes = figure.subplots(3, 1, sharex=True, height_ratios=[2.2, 1.2, 1.0])
    for axes in (force_axes, gap_axes, height_axes):
        _shade(axes, spans)
        axes.grid(True, alpha=0.25)
    _draw_forces(force_axes, log)
    _draw_gap(gap_axes, log)
    _draw_height(height_axes, log, spans)
    height_axes.set_xlim(start_s, end_s)
    try:
        if out.parent != Path(""):
            out.parent.mkdir(parents=True, exist_ok=True)
        figure.savefig(out, dpi=_DPI)
    except OSError as exc:
        raise ConfigurationError(f"{out}: cannot write the plot: {exc}") from None
    return out


def _events(log: TrialLog, kind: str) -> list[dict[str, Any]]:
    return [e for e in log.events if e.get("kind") == kind]


def _draw_forces(axes: Any, log: TrialLog) -> None:
    """The grasp and finger forces, with slips, tightenings and the trial's force marked."""
    from matplotlib.lines import Line2D

    tactile = log.tactile
    slips, tightenings = _events(log, "slip"), _events(log, "tighten")
    outcome_forces = [(float(e["t_s"]), e.get("fields", {}).get("force_n")) for e in _events(log, "outcome")]
    axes.plot(tactile["t_s"], tactile["grasp_force_n"], color="black", linewidth=1.1, label="grasp force")
    axes.plot(tactile["t_s"], tactile["left_force_n"], color="tab:blue", linewidth=0.7, alpha=0.8,
              label="left finger")
    axes.plot(tactile["t_s"], tactile["right_force_n"], color="tab:orange", linewidth=0.7, alpha=0.8,
              label="right finger")
    for event in slips:
        axes.axvline(float(event["t_s"]), color="tab:red", linewidth=0.8, alpha=0.7)
    if tightenings:
        tightening_t_s = [float(e["t_s"]) for e in tightenings]
        forces = [float(tactile["grasp_force_n"].iloc[min(int(tactile["t_s"].searchsorted(t)), len(tactile) - 1)])
                  for t in tightening_t_s]
        axes.scatter(tightening_t_s, forces, marker="v", color="tab:green", s=30, zorder=4)
    for t_s, force_n in outcome_forces:
        if isinstance(force_n, (int, float)):
            axes.scatter([t_s], [force_n], marker="*", color="gold", edgecolor="black", s=120, zorder=5)
    handles: list[Any] = axes.get_legend_handles_labels()[0]
    labels: list[str] = axes.get_legend_handles_labels()[1]
    handles += [Line2D([], [], color="tab:red", linewidth=0.8), Line2D([], [], marker="v", linestyle="",
                                                                     color="tab:green")]
    labels += [f"slip ({len(slips)})", f"tightening ({len(tightenings)})"]
    if any(isinstance(f, (int, float)) for _t, f in outcome_forces):
        handles.append(Line2D([], [], marker="*", linestyle="", color="gold", markeredgecolor="black",
                              markersize=10))
        labels.append("trial force")
    axes.legend(handles, labels, fontsize=7, loc="upper left", ncols=2)
    axes.set_ylabel("force (N)")
    axes.set_title(_title(log), fontsize=10)


def _draw_gap(axes: Any, log: TrialLog) -> None:
    """The measured and commanded gripper gap, with the tightenings marked."""
    if log.gripper_state.empty:
        axes.text(0.5, 0.5, "no gripper state in the log", ha="center", va="center", transform=axes.transAxes,
                  color="0.4")
    else:
        state = log.gripper_state
        axes.plot(state["t_s"], state["gap_mm"], color="tab:purple", linewidth=1.0, label="gap")
        axes.plot(state["t_s"], state["commanded_gap_mm"].astype(float), color="tab:purple", linewidth=0.8,
                  linestyle="--", alpha=0.7, label="commanded gap")
        for event in _events(log, "tighten"):
            gap_mm = event.get("fields", {}).get("gap_mm")
            if isinstance(gap_mm, (int, float)):
                axes.scatter([float(event["t_s"])], [gap_mm], marker="v", color="tab:green", s=30, zorder=4)
        axes.legend(fontsize=7, loc="upper right")
    axes.set_ylabel("gap (mm)")


def _draw_height(axes: Any, log: TrialLog, spans: list[tuple[str, float, float]]) -> None:
    """The lift height, with the legend of the shaded states."""
    if log.arm_state.empty:
        axes.text(0.5, 0.5, "no arm state in the log", ha="center", va="center", transform=axes.transAxes,
                  color="0.4")
    else:
        axes.plot(log.arm_state["t_s"], log.arm_state["height_mm"], color="tab:brown", linewidth=1.0)
    axes.set_ylabel("lift height (mm)")
    axes.set_xlabel("time (s)")
    shaded = [s for s in _STATE_COLOURS if any(state == s for state, _a, _b in spans)]
    if shaded:
        from matplotlib.patches import Patch

        axes.legend([Patch(color=_STATE_COLOURS[s]) for s in shaded], shaded, fontsize=7, loc="upper left",
                    ncols=len(shaded))
