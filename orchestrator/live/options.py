"""The live view's options of ``frictwin run`` (light to import: the parser is built before any run)."""

from __future__ import annotations

import argparse

DEFAULT_HOST, DEFAULT_PORT = "127.0.0.1", 8765


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--live``, ``--live-tune`` and ``--live-origin`` of ``frictwin run``."""
    parser.add_argument(
        "--live",
        nargs="?",
        const=f"{DEFAULT_HOST}:{DEFAULT_PORT}",
        metavar="[HOST:]PORT",
        help=f"serve the run to Foxglove while it goes on (default {DEFAULT_HOST}:{DEFAULT_PORT}), read-only "
        "unless --live-tune; see docs/live-view.md",
    )
    parser.add_argument(
        "--live-tune",
        action="store_true",
        help="let the live view change the run's tunable parameters, through the URL the run prints "
        "(it holds a secret of this run)",
    )
    parser.add_argument(
        "--live-origin",
        action="append",
        metavar="ORIGIN",
        help="a web page origin (https://host[:port]) that may connect besides the Foxglove app's (repeatable)",
    )
