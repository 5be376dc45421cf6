"""The Foxglove layout shipped as docs/foxglove-layout.json: one view of a trial, for the live stream
(`collect run --live`) and for any trial log alike, since both have the same topics.

Panels: the force of each finger and the grasp force with the slip flag; the gap (measured and commanded) and the
lift height; the protocol's state over time; the pre-grasp image; the protocol's log. Regenerate the file with
``python -m forcepool.collector.live_layout > docs/foxglove-layout.json`` (a test checks that it is current).
Needs the foxglove-sdk package (the ``live`` extra).
"""

from __future__ import annotations

__all__ = ["foxglove_layout_json"]


def foxglove_layout_json() -> str:
    """The layout as Foxglove imports it (Layouts, Import from file), one line of JSON."""
    import foxglove.layouts as fl

    def plot(title: str, *series: tuple[str, str]) -> fl.PlotPanel:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=path, label=label, enabled=True) for path, label in series]))

    forces = plot("grasp force (N) and slip",
                  ("/tactile.finger_forces_n[0]", "left finger (N)"),
                  ("/tactile.finger_forces_n[1]", "right finger (N)"),
                  ("/tactile.grasp_force_n", "grasp force (N)"),
                  ("/tactile.slip", "slip (1 = slipping)"))
    gap = plot("gap (mm)", ("/gripper/state.gap_mm", "measured"), ("/gripper/state.commanded_gap_mm", "commanded"))
    height = plot("lift height (mm)", ("/arm/state.height_mm", "measured"))
    states = fl.StateTransitionsPanel(title="protocol state", config=fl.StateTransitionsConfig(
        paths=[fl.StateTransitionsSeries(value="/protocol/events.state_to", label="state", enabled=True)]))
    image = fl.ImagePanel(title="pre-grasp image",
                          config=fl.ImageConfig(image_mode=fl.ImageModeConfig(image_topic="/camera/pregrasp")))
    log = fl.LogPanel(title="protocol log", config=fl.LogConfig(topic_to_render="/log"))
    curves = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=2, content=forces), fl.SplitItem(content=gap), fl.SplitItem(content=height),
        fl.SplitItem(content=states)])
    side = fl.SplitContainer(direction="column", items=[fl.SplitItem(content=image), fl.SplitItem(content=log)])
    layout = fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=2, content=curves), fl.SplitItem(content=side)]))
    return str(layout.to_json())


if __name__ == "__main__":
    print(foxglove_layout_json())
