"""The shipped Foxglove layout: written by the generator, and plotting signals a T2 log has."""

from __future__ import annotations

import json
from pathlib import Path

from mcap.reader import make_reader

from orchestrator.cli import main
from orchestrator.live import layout_file
from orchestrator.paths import SCENARIO_DIR


def panels(node: dict) -> list[dict]:
    if node.get("type") == "panel":
        return [node]
    return [p for item in node.get("items", []) for p in panels(item["content"])]


def test_the_shipped_layout_is_the_generators() -> None:
    assert layout_file.LAYOUT.read_text() == layout_file.layout_json(), (
        "data/foxglove/frictwin-layout.json is stale: python -m orchestrator.live.layout_file"
    )


def test_every_plotted_signal_is_in_a_t2_log(tmp_path: Path) -> None:
    out = tmp_path / "t2.mcap"
    assert main(["run", str(SCENARIO_DIR / "t2-tracking-ii.toml"), "--stop-time", "0.01", "-o", str(out)]) == 0
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    fields = {
        f"{c.topic}.{name}"
        for c in summary.channels.values()
        for name in json.loads(summary.schemas[c.schema_id].data)["properties"]
    }
    found = panels(json.loads(layout_file.LAYOUT.read_text())["content"])
    assert {p["panelType"] for p in found} == {"Plot", "Parameters", "RawMessages"}
    plotted = [s["value"] for p in found if p["panelType"] == "Plot" for s in p["config"]["paths"]]
    assert plotted and set(plotted) <= fields, set(plotted) - fields
