"""The shipped Foxglove layout for watching a closed-loop pendulum run (the paper's instance
names): ``data/foxglove/frictwin-layout.json``, written by the foxglove-sdk's layout builder
(``foxglove.layouts``, the SDK's layout JSON).

The SDK cannot hand a layout to a client over the WebSocket protocol (a server's ``app_url``
only names a layout stored in a Foxglove organisation), so the file is imported in the app.

    .venv/bin/python -m orchestrator.live.layout_file   # rewrites the shipped file
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from orchestrator.logs.layout import EVENTS_TOPIC
from orchestrator.paths import LAYOUT_FILE

LAYOUT = LAYOUT_FILE
WINDOW = 10.0  # seconds of simulated time the plots follow

#: plot title -> (signal path, label) of its series
PLOTS = {
    "tracking: x1 and xd [rad]": [("/plant.x1", "x1"), ("/reference.xd", "xd")],
    "control u [N m]": [("/controller.u", "u")],
    "speed x2 and its estimate [rad/s]": [("/plant.x2", "x2"), ("/observer.x2_hat", "x2_hat")],
    "friction estimates": [("/observer.theta1_hat", "theta1_hat"), ("/observer.theta2_hat", "theta2_hat")],
}


def layout_json() -> str:
    """The layout: four plots following the last ``WINDOW`` seconds, the Parameters panel (every
    tunable parameter, settable) and the parameter changes of ``/frictwin/events``."""
    import foxglove.layouts as fl

    def plot(title: str, series: list[tuple[str, str]]):
        return fl.PlotPanel(
            title=title,
            config=fl.PlotConfig(
                paths=[fl.PlotSeries(value=path, label=label) for path, label in series],
                show_legend=True,
                time_window_mode="sliding",
                following_view_width=WINDOW,
            ),
        )

    plots = fl.SplitContainer(direction="column", items=[fl.SplitItem(content=plot(t, s)) for t, s in PLOTS.items()])
    side = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(proportion=2, content=fl.ParametersPanel(title="parameters (instance.variable)")),
            fl.SplitItem(
                proportion=1,
                content=fl.RawMessagesPanel(
                    title="parameter changes", config=fl.RawMessagesConfig(topic_path=EVENTS_TOPIC, expansion="all")
                ),
            ),
        ],
    )
    layout = fl.Layout(
        content=fl.SplitContainer(
            direction="row", items=[fl.SplitItem(proportion=3, content=plots), fl.SplitItem(proportion=1, content=side)]
        )
    )
    return json.dumps(json.loads(layout.to_json()), indent=1) + "\n"


def write(path: Path = LAYOUT) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(layout_json())
    return path


if __name__ == "__main__":
    print(write(Path(sys.argv[1]) if len(sys.argv) > 1 else LAYOUT))
